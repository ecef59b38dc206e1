//! The shadow passes: depth from each shadow-casting light into its layer of the shadow
//! maps (large meshes draw their simplified proxies). The layer's index reaches the vertex
//! shader as the instance index, which picks its frustum from the frame uniforms.

use super::FrameRefs;

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    let b = f.bindings;
    for (layer, _) in f.plan.shadows.iter().enumerate().filter(|(_, s)| s.is_some()) {
        let layer_range = layer as u32..layer as u32 + 1;
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("shadow"),
            color_attachments: &[],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &f.shadow.layers[layer],
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                stencil_ops: None,
            }),
            ..Default::default()
        });
        pass.set_bind_group(0, &b.frame_bg_shadow, &[]);
        for (i, o) in f.scene.objects.iter().enumerate() {
            pass.set_pipeline(&f.pipelines.shadow[o.mesh.closed as usize]);
            pass.set_bind_group(1, &b.object_bg, &[(i as u64 * b.object_stride) as u32]);
            match &o.mesh.shadow_proxy {
                Some((v, idx, n)) => {
                    pass.set_vertex_buffer(0, v.slice(..));
                    pass.set_index_buffer(idx.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..*n, 0, layer_range.clone());
                }
                None => {
                    pass.set_vertex_buffer(0, o.mesh.vertices.slice(..));
                    pass.set_index_buffer(o.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..o.mesh.triangles as u32 * 3, 0, layer_range.clone());
                }
            }
        }
    }
}
