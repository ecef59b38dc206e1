//! The post pass: the radiance resampled into the distorted output through the lens table
//! (bilinear from blocks, or tent-filtered from per-sample shading; nearest labels) and the
//! sensor model applied, into the output buffers.

use super::FrameRefs;
use crate::gpu::pipelines::PostEntry;

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let pipeline = f.pipelines.post(PostEntry::Post, f.plan.post);
    draw(enc, f, "post", discard(&f.targets.post_target), pipeline, radiance(f));
}

/// The post group that reads the frame's radiance: defocused, or as shaded.
pub(super) fn radiance<'a>(f: &FrameRefs<'a>) -> &'a wgpu::BindGroup {
    if f.plan.defocus { &f.targets.post_dof_bg } else { &f.targets.post_bg }
}

/// The post passes' placeholder target (their outputs are storage buffers).
pub(super) fn discard(view: &wgpu::TextureView) -> Option<wgpu::RenderPassColorAttachment<'_>> {
    Some(wgpu::RenderPassColorAttachment {
        view,
        resolve_target: None,
        depth_slice: None,
        ops: wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Discard },
    })
}

/// One full-screen post-shader draw with `group` and the draw table.
pub(super) fn draw(
    enc: &mut wgpu::CommandEncoder,
    f: &FrameRefs,
    label: &str,
    target: Option<wgpu::RenderPassColorAttachment>,
    pipeline: &wgpu::RenderPipeline,
    group: &wgpu::BindGroup,
) {
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[target],
        ..Default::default()
    });
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, group, &[]);
    pass.set_bind_group(1, &f.bindings.post_draws_bg, &[]);
    pass.draw(0..3, 0..1);
}
