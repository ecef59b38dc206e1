//! Half-rate shading's classify pass: each 2 x 2 block's background (the clear value of a
//! colour background, or the image) and, as a depth code, the material at its top-left
//! sample, over the plan's block rectangle.

use super::{FrameRefs, code_att};
use crate::gpu::binding::color_att;
use crate::gpu::scene::Background;

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let Some(h) = &f.targets.half else { return };
    // A colour background, packed as shade.wgsl's `pack_shading` (depth 0, slot 0). Blue is
    // rounded to f16 too, so that the resolve's output of a background block equals the
    // resolve target's clear value outside the blocks.
    let clear = match f.plan.background_half {
        Some(c) => {
            let rg = c[0].to_bits() as u32 | (c[1].to_bits() as u32) << 16;
            wgpu::Color { r: rg as f64, g: c[2].to_f32().to_bits() as f64, b: 0.0, a: 0.0 }
        }
        None => wgpu::Color::TRANSPARENT,
    };
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("classify"),
        color_attachments: &[color_att(&h.shade_view, clear)],
        depth_stencil_attachment: code_att(h, wgpu::LoadOp::Clear(1.0)),
        ..Default::default()
    });
    let image = match (&f.scene.background, &f.bindings.background) {
        (Background::Image(_), Some((_, bg))) => Some(bg),
        _ => None,
    };
    pass.set_pipeline(&f.pipelines.classify[image.is_some() as usize]);
    pass.set_bind_group(0, &f.bindings.frame_bg, &[]);
    pass.set_bind_group(1, &f.targets.shade_bg, &[]);
    pass.set_bind_group(2, image.unwrap_or(&f.bindings.no_background), &[]);
    if let Some([x, y, w, h]) = f.plan.blocks {
        pass.set_scissor_rect(x, y, w, h);
        pass.draw(0..3, 0..1);
    }
}
