//! Building the lens table of a distorting camera (CPU, once per camera, and once per sample
//! for calibration-jittered rigs): `remap_table` against the same table from the fully
//! checked `Camera::undistort` per pixel, in the same run, for the rig's camera at
//! 640 x 480. Run: cargo bench -p photopose-render --bench lens
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec2;
use photopose_render::lens::UndistortedView;
use photopose_render::{Camera, Distortion, DistortionModel};

fn bench(c: &mut Criterion) {
    let lens = Distortion::new(DistortionModel::BrownConrady, &[-0.08, 0.12, 0.0002, -0.0001, 0.0]).unwrap();
    let cam = Camera::new(640, 480, 1795.73, 1795.73, 319.5, 239.5, lens).unwrap();
    let view = UndistortedView::plan(&cam, 2.0, 16384).unwrap();
    let mut group = c.benchmark_group("lens_table");
    group.sample_size(10);
    group.bench_function("remap_table_640x480", |b| b.iter(|| view.remap_table(&cam)));
    group.bench_function("checked_undistort_per_pixel_640x480", |b| {
        use rayon::prelude::*;
        let v = view.camera;
        b.iter(|| {
            (0..cam.height)
                .into_par_iter()
                .flat_map_iter(|y| {
                    (0..cam.width).map(move |x| {
                        let n = cam.undistort(DVec2::new(x as f64, y as f64)).ok()?;
                        Some(DVec2::new(v.fx * n.x + v.cx, v.fy * n.y + v.cy))
                    })
                })
                .collect::<Vec<_>>()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
