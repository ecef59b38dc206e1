//! Full-silhouette (occlusion-free) masks: per object an id-only pass and the post
//! shader's id resampling, each copied into the frame's staging buffer.

use super::{FrameRefs, draw_objects, post};
use crate::gpu::binding::{color_att, depth_att};
use crate::gpu::pipelines::PostEntry;
use crate::gpu::readback::StagingLayout;

pub(in crate::gpu) fn encode(
    enc: &mut wgpu::CommandEncoder,
    f: &FrameRefs,
    staging: &wgpu::Buffer,
    layout: &StagingLayout,
) {
    let t = f.targets;
    let plane = f.scene.camera.width as u64 * f.scene.camera.height as u64 * 4;
    let pipeline = f.pipelines.post(PostEntry::Ids, f.plan.ids);
    for k in 0..f.plan.instance_ids.len() {
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("instance"),
                color_attachments: &[color_att(&t.inst_view, wgpu::Color::TRANSPARENT)],
                depth_stencil_attachment: depth_att(&t.zbuf_view, false),
                ..Default::default()
            });
            pass.set_bind_group(0, &f.bindings.frame_bg, &[]);
            draw_objects(&mut pass, f, Some(k), &f.pipelines.id);
        }
        post::draw(enc, f, "instance ids", post::discard(&t.post_target), pipeline, &t.post_inst_bg);
        enc.copy_buffer_to_buffer(&t.out.instance, 0, staging, layout.instances + k as u64 * plane, plane);
    }
}
