//! Dataset throughput: samples of the bundled pyramid on the default rig at 640 x 480
//! (render + PNG encode + atomic writes + label), and the render alone, in one run.
//! The goal: 10,000 images in 5 minutes, i.e. 30 ms per image.

use criterion::{Criterion, criterion_group, criterion_main};
use photopose_dataset::generate::{GenerateSpec, bundled_sources, generate};
use photopose_dataset::rig::Rig;
use photopose_dataset::sample::draw;
use photopose_dataset::scene::RigRenderer;
use photopose_dataset::store::Outputs;

fn bench(c: &mut Criterion) {
    let rig = Rig::default_rig();
    let camera = rig.validate(std::path::Path::new("default.toml")).expect("bundled rig");
    let mut g = c.benchmark_group("dataset 640x480");
    g.sample_size(10);
    let src = bundled_sources(&["pyramid"]).unwrap();
    let mut rr = RigRenderer::new(&rig, camera, &[src[0].mesh.clone()], std::path::Path::new("."), false).unwrap();
    let mut i = 0;
    rr.render(0, &draw(&rig, 1, 0), &Default::default()).unwrap();
    g.bench_function("render one sample", |b| {
        b.iter(|| {
            i += 1;
            rr.render(0, &draw(&rig, 1, i), &Default::default()).unwrap()
        })
    });
    drop(rr);
    g.bench_function("generate 8 samples (render, encode, write)", |b| {
        b.iter_with_setup(
            || tempfile::tempdir().unwrap(),
            |dir| {
                let spec = GenerateSpec {
                    rig: rig.clone(),
                    rig_dir: ".".into(),
                    camera,
                    artefacts: bundled_sources(&["pyramid"]).unwrap(),
                    count: 8,
                    seed: 1,
                    outputs: Outputs { depth: false, masks: false },
                    val_percent: 10,
                    out: dir.path().join("d"),
                    shard: (0, 1),
                    limit: None,
                };
                generate(&spec, &|_, _| {}).unwrap()
            },
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
