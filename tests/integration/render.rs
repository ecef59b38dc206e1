//! Renderer conventions, checked against `Camera` on lavapipe.

use glam::{DVec2, DVec3};
use photopose_render::Camera;
use photopose_render::gpu::{DrawObject, Lighting, PbrMaterial, PointLight, Renderer};
use photopose_render::mesh::{Group, LoadOptions, Material, Mesh, load_mesh};
use photopose_render::pose::{EulerAngles, Isometry3};

use crate::common::data;

fn quad(corners: [DVec3; 4]) -> Mesh {
    Mesh {
        positions: corners.iter().map(|c| c.as_vec3()).collect(),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        groups: vec![Group { start: 0, count: 2, material: 0 }],
        materials: vec![Material::default()],
        ..Default::default()
    }
}

fn lighting() -> Lighting {
    Lighting { lights: PointLight::ring(8, 40.0, 0.0, [4.0e5; 3]), ambient: [0.02; 3], background: [0.0; 3] }
}

/// A fronto-parallel rectangle whose edges project to u = 100.25 / 300.75 and
/// v = 50.25 / 200.75 must cover exactly the pixel centres 101..=300 and 51..=200. Half a
/// pixel of error in the principal-point convention, either way, changes the set.
#[test]
fn coverage_is_pixel_exact_off_centre_and_anisotropic() {
    let cam = Camera::pinhole(400, 300, 610.0, 655.0, 207.3, 139.9).unwrap();
    let z = 500.0;
    let back = |u: f64, v: f64| DVec3::new((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z);
    let mesh = quad([back(100.25, 50.25), back(300.75, 50.25), back(300.75, 200.75), back(100.25, 200.75)]);
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&mesh);
    let f = r
        .render(&cam, &[DrawObject { mesh: &g, cam_from_model: Isometry3::IDENTITY, material: PbrMaterial::TI64, id: 7 }], &lighting())
        .unwrap();
    for v in 0..cam.height {
        for u in 0..cam.width {
            let inside = (101..=300).contains(&u) && (51..=200).contains(&v);
            let i = (v * cam.width + u) as usize;
            assert_eq!(f.ids[i], if inside { 7 } else { 0 }, "pixel ({u}, {v})");
            if inside {
                assert!((f.depth_mm[i] - 500.0).abs() < 0.01, "depth {} at ({u}, {v})", f.depth_mm[i]);
            } else {
                assert_eq!(f.depth_mm[i], 0.0);
            }
        }
    }
}

/// Depth of a tilted plane equals the ray-cast depth at every covered pixel, to 0.01 mm.
#[test]
fn depth_equals_ray_cast_on_a_tilted_plane() {
    let cam = Camera::pinhole(320, 240, 400.0, 410.0, 150.2, 125.7).unwrap();
    let s = 80.0;
    let plane = quad([
        DVec3::new(-s, -s, 0.0),
        DVec3::new(s, -s, 0.0),
        DVec3::new(s, s, 0.0),
        DVec3::new(-s, s, 0.0),
    ]);
    let cam_from_model = Isometry3::new(EulerAngles::from_degrees(25.0, 150.0, 10.0).to_quat(), DVec3::new(5.0, -3.0, 420.0));
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&plane);
    let f = r.render(&cam, &[DrawObject { mesh: &g, cam_from_model, material: PbrMaterial::TI64, id: 1 }], &lighting()).unwrap();
    let n = cam_from_model.transform_vector(DVec3::Z);
    let d = n.dot(cam_from_model.translation);
    let mut covered = 0;
    for v in 0..cam.height {
        for u in 0..cam.width {
            let i = (v * cam.width + u) as usize;
            if f.ids[i] == 0 {
                continue;
            }
            covered += 1;
            let ray = cam.undistort(DVec2::new(u as f64, v as f64)).unwrap();
            let r3 = DVec3::new(ray.x, ray.y, 1.0);
            let z = d / n.dot(r3); // the ray p = z * r3 meets n.p = d
            assert!((f.depth_mm[i] as f64 - z).abs() < 0.01, "({u}, {v}): {} vs {z}", f.depth_mm[i]);
        }
    }
    assert!(covered > 5000, "{covered}");
}

/// The NIST artefact under a ring light: its silhouette matches the projected vertices, and
/// the metal shows specular structure (not a flat fill).
#[test]
fn nist_artefact_under_a_ring_light() {
    let (mut mesh, _) = load_mesh(&data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl"), &LoadOptions::default()).unwrap();
    mesh.recentre(photopose_render::mesh::Origin::BboxCentre).unwrap();
    let cam = Camera::pinhole(640, 480, 1400.0, 1400.0, 319.5, 239.5).unwrap();
    let cam_from_model = Isometry3::new(EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 400.0));
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&mesh);
    let light = Lighting { lights: PointLight::ring(8, 40.0, 0.0, [1.2e6; 3]), ..lighting() };
    let f = r.render(&cam, &[DrawObject { mesh: &g, cam_from_model, material: PbrMaterial::TI64, id: 1 }], &light).unwrap();
    // Every vertex projects into the mask or within one pixel of it; the extreme vertices
    // touch the mask's bounding box.
    let inside = |u: i64, v: i64| u >= 0 && v >= 0 && u < 640 && v < 480 && f.ids[(v * 640 + u) as usize] == 1;
    let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
    for p in &mesh.positions {
        let px = cam.project(cam_from_model.transform_point(p.as_dvec3())).unwrap();
        lo = lo.min(px);
        hi = hi.max(px);
        let (u, v) = (px.x.round() as i64, px.y.round() as i64);
        let near = (-1..=1).any(|du| (-1..=1).any(|dv| inside(u + du, v + dv)));
        assert!(near, "vertex at {px:?} is not on the silhouette");
    }
    let (mut mlo, mut mhi) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
    for v in 0..480i64 {
        for u in 0..640i64 {
            if inside(u, v) {
                mlo = (mlo.0.min(u), mlo.1.min(v));
                mhi = (mhi.0.max(u), mhi.1.max(v));
            }
        }
    }
    // Covered pixel centres lie within [lo, hi] and reach to within a pixel of it.
    assert!(mlo.0 as f64 >= lo.x && (mlo.0 as f64) < lo.x + 1.0, "{mlo:?} {lo:?}");
    assert!(mhi.0 as f64 <= hi.x && (mhi.0 as f64) > hi.x - 1.0, "{mhi:?} {hi:?}");
    assert!(mlo.1 as f64 >= lo.y && (mlo.1 as f64) < lo.y + 1.0, "{mlo:?} {lo:?}");
    assert!(mhi.1 as f64 <= hi.y && (mhi.1 as f64) > hi.y - 1.0, "{mhi:?} {hi:?}");
    // Shading: the part has dark and bright regions (faces at different angles to the ring
    // light), the background stays black.
    let lum: Vec<u8> = f.color.chunks_exact(4).map(|c| c[1]).collect();
    let part: Vec<u8> = lum.iter().zip(&f.ids).filter(|(_, id)| **id == 1).map(|(l, _)| *l).collect();
    let (min, max) = (part.iter().min().unwrap(), part.iter().max().unwrap());
    assert!(*max > 150 && *min < 90, "part luminance range {min}..{max}");
    assert!(lum.iter().zip(&f.ids).filter(|(_, id)| **id == 0).all(|(l, _)| *l == 0));
}
