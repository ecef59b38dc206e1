//! Synthesis speed: a 4096 x 4096 tileable height map from the analysis of the real X3P
//! measurement (goal: at most 1 s), and the PBF model at 2048 x 2048.

use criterion::{Criterion, criterion_group, criterion_main};
use photopose_texture::Surface;
use photopose_texture::pbf::{PbfParams, Skin, synthesize_pbf};
use photopose_texture::spectrum::{SynthParams, analyse, synthesize};

fn bench(c: &mut Criterion) {
    let data = std::env::var("PHOTOPOSE_TEST_DATA").unwrap_or_else(|_| "../../../shared/data".into());
    let path = std::path::Path::new(&data).join("surface/x3ptools/sample-land.x3p");
    let s = Surface::load(&path).expect("the X3P test surface (set PHOTOPOSE_TEST_DATA)");
    let a = analyse(&s, 2, 8, 6.0);
    let mut g = c.benchmark_group("synthesis");
    g.sample_size(10);
    g.bench_function("spectral 4096x4096", |b| {
        b.iter(|| synthesize(&a, &SynthParams { size: 4096, pitch_mm: s.dx_mm, seed: 1 }))
    });
    g.bench_function("pbf wall 2048x2048", |b| b.iter(|| synthesize_pbf(&PbfParams::preset(Skin::Wall), 2048, 0.004)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
