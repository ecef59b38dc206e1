//! The geometry pass: camera-z depth, draw slot and normal (and UVs where a material
//! samples a texture) at every view sample, and the material stencil.

use super::{FrameRefs, draw_objects, keep};
use crate::gpu::binding::{color_att, depth_att};

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let t = f.targets;
    // Depth, ids and slots are cleared (0: nothing); the normals and UVs are only read
    // where an object is, so they keep whatever they held (no clearing cost).
    let atts = [color_att(&t.dis_view, wgpu::Color::TRANSPARENT), keep(&t.uvs_view)];
    let atts = if f.plan.uvs { &atts[..] } else { &atts[..1] };
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("g-buffer"),
        color_attachments: atts,
        depth_stencil_attachment: depth_att(&t.zbuf_view, true),
        ..Default::default()
    });
    pass.set_bind_group(0, &f.bindings.frame_bg, &[]);
    draw_objects(&mut pass, f, None, &f.pipelines.gbuffer[f.plan.uvs as usize]);
}
