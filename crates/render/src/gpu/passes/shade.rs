//! Deferred shading, one full-screen draw per material: at half rate over the blocks whose
//! material code is its own, at full rate over every sample its stencil (1 + the material)
//! keeps.

use super::{FrameRefs, code_att, keep};

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let (t, plan) = (f.targets, f.plan);
    if plan.table.materials.is_empty() {
        return;
    }
    let (target, depth) = match &t.half {
        Some(h) => (&h.shade_view, code_att(h, wgpu::LoadOp::Load)),
        None => (
            &t.hdr_view,
            Some(wgpu::RenderPassDepthStencilAttachment {
                view: &t.zbuf_view,
                depth_ops: None,
                stencil_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Discard }),
            }),
        ),
    };
    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("shade"),
        color_attachments: &[keep(target)],
        depth_stencil_attachment: depth,
        ..Default::default()
    });
    pass.set_bind_group(0, &f.bindings.frame_bg, &[]);
    pass.set_bind_group(1, &t.shade_bg, &[]);
    if let Some([x, y, w, h]) = plan.blocks {
        pass.set_scissor_rect(x, y, w, h);
    }
    if t.half.is_some() && plan.blocks.is_none() {
        return; // no block to shade
    }
    for (k, (m, key)) in plan.table.materials.iter().zip(&plan.shade).enumerate() {
        pass.set_pipeline(f.pipelines.shade(*key));
        pass.set_bind_group(2, &m.bind_group, &[]);
        // The stencil reference (full rate), or the instance that vs_material turns into
        // the material's depth code (half rate).
        let k = k as u32;
        pass.set_stencil_reference(k + 1);
        pass.draw(0..3, k..k + 1);
    }
}
