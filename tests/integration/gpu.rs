//! wgpu smoke test on the machine's adapter (lavapipe here).

use photopose_render::gpu::{GpuContext, Readback, padded_bytes_per_row};

/// Clear a target whose rows need padding (300 px * 4 B = 1200 B, padded to 1280) and read
/// it back: every byte must be the clear colour.
#[test]
fn clear_and_read_back_exact_bytes() {
    let ctx = GpuContext::new().expect("a Vulkan adapter");
    let report = ctx.report();
    assert_eq!(report.backend, "Vulkan");
    for (w, h, padded) in [(300u32, 7u32, 1280u32), (64, 3, 256)] {
        assert_eq!(padded_bytes_per_row(w, 4), padded);
        let tex = ctx.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("smoke"),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Unorm,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = tex.create_view(&Default::default());
        let readback = Readback::new(&ctx, w, h, 4);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let _pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("clear"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    resolve_target: None,
                    depth_slice: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r: 0.2, g: 0.4, b: 0.6, a: 1.0 }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                ..Default::default()
            });
        }
        readback.record(&mut enc, &tex, wgpu::TextureAspect::All);
        ctx.queue.submit([enc.finish()]);
        let bytes = readback.read(&ctx).unwrap();
        assert_eq!(bytes.len(), (w * h * 4) as usize);
        for (i, px) in bytes.chunks_exact(4).enumerate() {
            assert_eq!(px, [51, 102, 153, 255], "pixel {i} of {w}x{h}");
        }
    }
}
