//! The passes of a frame, one module each, in the order [`super::Renderer::submit`]
//! records them. Each has one `encode` that records its work (or nothing, when the frame's
//! plan leaves it out) from a [`FrameRefs`].

pub(super) mod background;
pub(super) mod blur;
pub(super) mod classify;
pub(super) mod defocus;
pub(super) mod gbuffer;
pub(super) mod instance;
pub(super) mod post;
pub(super) mod resolve;
pub(super) mod shade;
pub(super) mod shadow;

use super::frame::{FrameBindings, FramePlan};
use super::pipelines::{Pipelines, SidedPipelines};
use super::scene::Scene;
use super::targets::{HalfRate, Shadow, Targets};

/// Everything a pass reads: the scene, the frame's plan, and the renderer's pipelines,
/// bindings and targets.
pub(super) struct FrameRefs<'a> {
    pub(super) scene: &'a Scene<'a>,
    pub(super) plan: &'a FramePlan<'a>,
    pub(super) pipelines: &'a Pipelines,
    pub(super) bindings: &'a FrameBindings,
    pub(super) targets: &'a Targets,
    pub(super) shadow: &'a Shadow,
}

/// A pass's recording function.
pub(super) type Encode = fn(&mut wgpu::CommandEncoder, &FrameRefs);

/// The passes before the output copies, in order, with the names pass timing reports.
pub(super) const ORDER: [(&str, Encode); 9] = [
    ("shadow", shadow::encode),
    ("background", background::encode),
    ("g-buffer", gbuffer::encode),
    ("classify", classify::encode),
    ("shade", shade::encode),
    ("resolve", resolve::encode),
    ("defocus", defocus::encode),
    ("blur", blur::encode),
    ("post", post::encode),
];

/// Draw the objects with `pipelines`; `only`: one object. Each group is instance `slot`
/// (1 + its index in the draw table), with the stencil reference 1 + its material.
fn draw_objects(pass: &mut wgpu::RenderPass, f: &FrameRefs, only: Option<usize>, pipelines: &SidedPipelines) {
    let b = f.bindings;
    let mut slot = 1u32;
    for (i, o) in f.scene.objects.iter().enumerate() {
        let groups = o.mesh.groups.len() as u32;
        if only.is_some_and(|k| k != i) {
            slot += groups;
            continue;
        }
        pass.set_pipeline(&pipelines[o.mesh.closed as usize]);
        pass.set_bind_group(1, &b.object_bg, &[(i as u64 * b.object_stride) as u32]);
        pass.set_vertex_buffer(0, o.mesh.vertices.slice(..));
        pass.set_index_buffer(o.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
        for (range, _) in &o.mesh.groups {
            pass.set_stencil_reference(f.plan.table.draws[slot as usize - 1].material + 1);
            pass.draw_indexed(range.clone(), 0, slot..slot + 1);
            slot += 1;
        }
    }
}

/// A colour attachment that keeps what the target holds.
fn keep(view: &wgpu::TextureView) -> Option<wgpu::RenderPassColorAttachment<'_>> {
    Some(wgpu::RenderPassColorAttachment {
        view,
        resolve_target: None,
        depth_slice: None,
        ops: wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Store },
    })
}

/// The material codes of half-rate shading, as a depth attachment.
fn code_att(h: &HalfRate, load: wgpu::LoadOp<f32>) -> Option<wgpu::RenderPassDepthStencilAttachment<'_>> {
    Some(wgpu::RenderPassDepthStencilAttachment {
        view: &h.class_view,
        depth_ops: Some(wgpu::Operations { load, store: wgpu::StoreOp::Store }),
        stencil_ops: None,
    })
}

/// A full-screen pass over `target`, cleared to transparent, with one bind group.
fn full_screen(
    enc: &mut wgpu::CommandEncoder,
    label: &str,
    target: &wgpu::TextureView,
    pipeline: &wgpu::RenderPipeline,
    group: &wgpu::BindGroup,
) {
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[super::binding::color_att(target, wgpu::Color::TRANSPARENT)],
        ..Default::default()
    });
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, group, &[]);
    pass.draw(0..3, 0..1);
}
