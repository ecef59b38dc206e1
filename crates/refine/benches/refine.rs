//! Refinement speed: one refinement from a start 5 degrees, 5 mm and 10 mm along the line of
//! sight off, on images painted from the part's exact silhouette (grey part with noise on a
//! dark, noisy background), at 640 x 480 and 2592 x 1944, for the NIST artefact and a
//! 100k-triangle sphere, also with the rescue's extra starts forced; and one full-resolution
//! silhouette with its contour (the bulk of an iteration) at a raster of 1.5 px per pixel
//! of half the image width.

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DQuat, DVec3};
use photopose_refine::eval::Perturbation;
use photopose_refine::overlay::silhouette_mask;
use photopose_refine::silhouette::{PreparedMesh, Silhouette};
use photopose_refine::{Options, Refiner};
use photopose_render::Camera;
use photopose_render::mesh::{LoadOptions, Mesh, Origin, load_mesh};
use photopose_render::pose::Isometry3;
use rand::{RngExt, SeedableRng};

fn data(rel: &str) -> std::path::PathBuf {
    let dir = std::env::var_os("PHOTOPOSE_TEST_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    dir.join(rel)
}

/// A synthetic photograph of `mesh` at `pose`.
pub fn paint(mesh: &Mesh, camera: &Camera, pose: &Isometry3, seed: u64) -> image::RgbImage {
    let prep = PreparedMesh::new(mesh).unwrap();
    let mask = silhouette_mask(&prep, camera, pose).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut img = image::RgbImage::new(camera.width, camera.height);
    for (p, m) in img.pixels_mut().zip(&mask) {
        let base = if *m { 150.0 } else { 25.0 };
        let v = (base + rng.random_range(-20.0..20.0f64)).clamp(0.0, 255.0) as u8;
        *p = image::Rgb([v, v, v]);
    }
    img
}

fn bench(c: &mut Criterion) {
    let (mut nist, _) =
        load_mesh(&data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl"), &LoadOptions::default()).unwrap();
    nist.recentre(Origin::BboxCentre).unwrap();
    let sphere = Mesh::uv_sphere(25.0, 317, 158);
    let mut group = c.benchmark_group("refine");
    group.sample_size(10);
    for (name, mesh, dist) in [("nist", &nist, 420.0), ("sphere100k", &sphere, 250.0)] {
        for (w, h, f) in [(640u32, 480u32, 1400.0), (2592, 1944, 5600.0)] {
            let cam = Camera::pinhole(w, h, f, f, f64::from(w) / 2.0 - 0.5, f64::from(h) / 2.0 - 0.5).unwrap();
            let gt = Isometry3::new(DQuat::from_euler(glam::EulerRot::XYZ, 2.5, 0.3, 0.4), DVec3::new(5.0, -3.0, dist));
            let img = paint(mesh, &cam, &gt, 1);
            let refiner = Refiner::new(mesh, cam, Options::default()).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
            let start =
                Perturbation { rotation_deg: 5.0, offset_mm: 5.0, los_mm: 10.0 }.apply(&gt, DVec3::ZERO, &mut rng);
            let r = refiner.refine(&img, &start).unwrap();
            eprintln!("{name} {w}x{h}: {} iterations, converged {} {:?}", r.iterations, r.converged, r.reason);
            group.bench_function(format!("{name}_{}k_tri_{w}x{h}", mesh.num_triangles() / 1000), |b| {
                b.iter(|| refiner.refine(&img, &start).unwrap())
            });
            // The same with the rescue's four extra starts forced (edge support is below 1; the
            // fallback off),
            // the cost of a result that explains few edges, as on cluttered photographs.
            let rescued = Refiner::new(
                mesh,
                cam,
                Options { confirmed_edge_support: 1.0, region_fallback: false, ..Options::default() },
            )
            .unwrap();
            let r = rescued.refine(&img, &start).unwrap();
            eprintln!("{name} {w}x{h} rescued: {} iterations, edge support {:.3}", r.iterations, r.edge_support);
            group.bench_function(format!("{name}_{}k_tri_{w}x{h}_rescued", mesh.num_triangles() / 1000), |b| {
                b.iter(|| rescued.refine(&img, &start).unwrap())
            });
            // One full-resolution silhouette with its contour, as each iteration draws it.
            let prep = PreparedMesh::new(mesh).unwrap();
            let extent = (f64::from(w) * 0.5) as u32;
            group.bench_function(format!("{name}_silhouette_{w}x{h}"), |b| {
                b.iter(|| {
                    let s = Silhouette::render(&prep, &gt, (1.5 * f64::from(extent)).min(1600.0) as u32, None).unwrap();
                    s.contour(&gt, 200).len()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
