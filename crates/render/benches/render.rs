//! Frame time of the renderer on this machine's adapter (lavapipe here), full and bare
//! (see `support/scene.rs`) at 640 x 480 and 2448 x 2048, in the same run, and the full
//! frame's throughput with the next frame submitted before this one is read back.
//! Run: cargo bench -p photopose-render --bench render
#[path = "support/scene.rs"]
mod scene;

use criterion::{Criterion, criterion_group, criterion_main};
use photopose_render::gpu::{MaterialDesc, RenderOptions, Renderer};

fn bench(c: &mut Criterion) {
    let mut r = Renderer::new().expect("a Vulkan adapter");
    let mesh = scene::bumpy_sphere(250, 201);
    assert_eq!(mesh.triangles.len(), 100_000);
    let g = r.upload(&mesh).unwrap();
    let ti = r.upload_material(&MaterialDesc { maps: Some(scene::maps()), ..MaterialDesc::ti64() }).unwrap();
    let mut group = c.benchmark_group("frame");
    group.sample_size(10);
    for (w, h) in [(640u32, 480u32), (2448, 2048)] {
        let s = scene::Scenes::new(w, h, &g, &ti);
        // Warm up: JIT of every pipeline variant, the lens table, targets.
        r.render(&s.full, &s.full_opts).unwrap();
        r.render(&s.bare, &RenderOptions::bare()).unwrap();
        group.bench_function(format!("full_{w}x{h}"), |b| b.iter(|| r.render(&s.full, &s.full_opts).unwrap()));
        group
            .bench_function(format!("bare_{w}x{h}"), |b| b.iter(|| r.render(&s.bare, &RenderOptions::bare()).unwrap()));
        // Throughput with one frame in flight: frame i + 1 draws while frame i is read back.
        group.bench_function(format!("full_{w}x{h}_pipelined"), |b| {
            let mut prev = Some(r.submit(&s.full, &s.full_opts).unwrap());
            b.iter(|| {
                let next = r.submit(&s.full, &s.full_opts).unwrap();
                r.collect(prev.replace(next).unwrap()).unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
