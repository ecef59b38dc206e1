//! The background at full rate: the radiance target cleared to the colour, or the image
//! drawn over it. At half rate the classify pass writes the background instead.

use super::FrameRefs;
use crate::gpu::binding::color_att;
use crate::gpu::scene::Background;

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let t = f.targets;
    if t.half.is_some() {
        return;
    }
    let bg_color = match &f.scene.background {
        // Alpha 0: no surface (the radiance's alpha is camera depth, for the defocus).
        Background::Color(c) => wgpu::Color { r: c[0] as f64, g: c[1] as f64, b: c[2] as f64, a: 0.0 },
        Background::Image(_) => wgpu::Color::TRANSPARENT,
    };
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("background"),
        color_attachments: &[color_att(&t.hdr_view, bg_color)],
        ..Default::default()
    });
    if let (Background::Image(_), Some((_, bg))) = (&f.scene.background, &f.bindings.background) {
        pass.set_pipeline(&f.pipelines.background);
        pass.set_bind_group(0, bg, &[]);
        pass.draw(0..3, 0..1);
    }
}
