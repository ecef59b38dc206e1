//! Half-rate shading's resolve: every view sample takes the shading of the nearest block
//! that sees its surface, and each 2 x 2 block is averaged into the radiance target.

use super::FrameRefs;
use crate::gpu::binding::color_att;

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let Some(h) = &f.targets.half else { return };
    // Background blocks resolve to the background (alpha 0: no surface), which is what the
    // target holds outside the plan's blocks.
    let clear = f.plan.background_half.map_or(wgpu::Color::TRANSPARENT, |c| wgpu::Color {
        r: c[0].to_f64(),
        g: c[1].to_f64(),
        b: c[2].to_f64(),
        a: 0.0,
    });
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("resolve"),
        color_attachments: &[color_att(&f.targets.hdr_view, clear)],
        ..Default::default()
    });
    if let Some([x, y, bw, bh]) = f.plan.blocks {
        pass.set_pipeline(&f.pipelines.resolve);
        pass.set_bind_group(0, &h.resolve_bg, &[]);
        pass.set_scissor_rect(x, y, bw, bh);
        pass.draw(0..3, 0..1);
    }
}
