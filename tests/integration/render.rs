//! Renderer conventions, checked against `Camera` on lavapipe.

use glam::{DVec2, DVec3};
use photopose_render::Camera;
use photopose_render::camera::load_camera;
use photopose_render::gpu::{
    Background, DrawObject, Frame, GpuMaterial, GpuMesh, Light, MaterialDesc, RenderOptions, Renderer, Scene,
};
use photopose_render::mesh::{Group, LoadOptions, Material, Mesh, Origin, load_mesh};
use photopose_render::pose::{EulerAngles, Isometry3};

use crate::common::data;

pub fn quad(corners: [DVec3; 4]) -> Mesh {
    Mesh {
        positions: corners.iter().map(|c| c.as_vec3()).collect(),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        groups: vec![Group { start: 0, count: 2, material: 0 }],
        materials: vec![Material::default()],
        ..Default::default()
    }
}

/// A scene with the camera at the world origin, one object, an 8-lamp ring light.
pub fn one_object<'a>(
    camera: Camera,
    mesh: &'a GpuMesh,
    mat: &'a GpuMaterial,
    cam_from_model: Isometry3,
    ring: f32,
) -> Scene<'a> {
    Scene {
        camera,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![DrawObject { mesh, world_from_model: cam_from_model, material: Some(mat), id: 1 }],
        lights: Light::ring(&Isometry3::IDENTITY, 8, 40.0, 0.0, [ring; 3]),
        ambient: [0.02; 3],
        background: Background::Color([0.0; 3]),
    }
}

fn nist() -> Mesh {
    let (mut m, _) =
        load_mesh(&data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl"), &LoadOptions::default()).unwrap();
    m.recentre(Origin::BboxCentre).unwrap();
    m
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
    let g = r.upload(&mesh).unwrap();
    let mat = r.upload_material(&MaterialDesc::ti64()).unwrap();
    let mut scene = one_object(cam, &g, &mat, Isometry3::IDENTITY, 4.0e5);
    scene.objects[0].id = 7;
    let f = r.render(&scene, &RenderOptions::default()).unwrap();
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

fn tilted_plane_depth(cam: Camera) {
    let s = 80.0;
    let plane = quad([DVec3::new(-s, -s, 0.0), DVec3::new(s, -s, 0.0), DVec3::new(s, s, 0.0), DVec3::new(-s, s, 0.0)]);
    let cam_from_model =
        Isometry3::new(EulerAngles::from_degrees(25.0, 150.0, 10.0).to_quat(), DVec3::new(5.0, -3.0, 420.0));
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&plane).unwrap();
    let mat = r.upload_material(&MaterialDesc::ti64()).unwrap();
    let f = r.render(&one_object(cam, &g, &mat, cam_from_model, 4.0e5), &RenderOptions::default()).unwrap();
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
            let z = d / n.dot(DVec3::new(ray.x, ray.y, 1.0)); // the ray z * (x, y, 1) meets n.p = d
            assert!((f.depth_mm[i] as f64 - z).abs() < 0.01, "({u}, {v}): {} vs {z}", f.depth_mm[i]);
        }
    }
    assert!(covered > 5000, "{covered}");
}

/// Depth of a tilted plane equals the ray-cast depth at every covered pixel, to 0.01 mm.
#[test]
fn depth_equals_ray_cast_on_a_tilted_plane() {
    tilted_plane_depth(Camera::pinhole(320, 240, 400.0, 410.0, 150.2, 125.7).unwrap());
}

/// The same through the real, strongly distorted calibration.
#[test]
fn depth_equals_ray_cast_through_strong_distortion() {
    let cam = load_camera(&data("calib/left_intrinsics.yml")).unwrap();
    tilted_plane_depth(cam);
}

/// The silhouette agrees with `Camera::project` of the mesh vertices (distortion included):
/// the vertices on the projected convex hull lie within 0.5 px of the mask's boundary (each
/// has both a mask and a background pixel centre within 0.5 + sqrt(1/2) px; a point exactly
/// on the boundary has both within sqrt(1/2)), and (almost) every vertex projects onto the
/// mask. "Almost" (95% of hull vertices, 99.5% of all): sub-pixel features such as thin
/// pins seen edge-on legitimately cover no pixel centre.
fn silhouette_matches_projection(cam: Camera, cam_from_model: Isometry3) -> Frame {
    let mesh = nist();
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&mesh).unwrap();
    let mat = r.upload_material(&MaterialDesc::ti64()).unwrap();
    let f = r.render(&one_object(cam, &g, &mat, cam_from_model, 1.2e6), &RenderOptions::default()).unwrap();
    let (w, h) = (cam.width as i64, cam.height as i64);
    let at = |u: i64, v: i64| if u < 0 || v < 0 || u >= w || v >= h { false } else { f.ids[(v * w + u) as usize] == 1 };
    let pts: Vec<DVec2> =
        mesh.positions.iter().map(|p| cam.project(cam_from_model.transform_point(p.as_dvec3())).unwrap()).collect();
    const RADIUS: f64 = 0.5 + std::f64::consts::FRAC_1_SQRT_2;
    let near = |p: DVec2, want: bool| {
        let (u0, v0) = (p.x.floor() as i64, p.y.floor() as i64);
        (-1..=2).any(|du| {
            (-1..=2).any(|dv| {
                (DVec2::new((u0 + du) as f64, (v0 + dv) as f64) - p).length() <= RADIUS && at(u0 + du, v0 + dv) == want
            })
        })
    };
    let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
    let mut off = 0;
    for p in &pts {
        lo = lo.min(*p);
        hi = hi.max(*p);
        off += !near(*p, true) as usize;
    }
    assert!(off * 1000 <= pts.len() * 5, "{off} of {} vertices off the mask", pts.len());
    let hull = convex_hull(&pts);
    let on_boundary = hull.iter().filter(|p| near(**p, true) && near(**p, false)).count();
    assert!(on_boundary * 100 >= hull.len() * 95, "{on_boundary} of {} hull vertices on the boundary", hull.len());
    assert!(hull.len() >= 4);
    f
}

fn convex_hull(pts: &[DVec2]) -> Vec<DVec2> {
    let mut p: Vec<DVec2> = pts.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<DVec2> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &DVec2>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

#[test]
fn nist_silhouette_pinhole_at_several_poses() {
    let cam = Camera::pinhole(640, 480, 1400.0, 1380.0, 331.7, 228.2).unwrap();
    for (p, r, y, t) in [
        (0.0, -140.0, 20.0, DVec3::new(0.0, 0.0, 400.0)),
        (20.0, 170.0, -35.0, DVec3::new(15.0, -10.0, 450.0)),
        (-30.0, -120.0, 95.0, DVec3::new(-20.0, 12.0, 500.0)),
    ] {
        silhouette_matches_projection(cam, Isometry3::new(EulerAngles::from_degrees(p, r, y).to_quat(), t));
    }
}

#[test]
fn nist_silhouette_through_strong_distortion() {
    // The real calibration's strong barrel distortion, part near the image corner where it is
    // largest.
    let cam = load_camera(&data("calib/left_intrinsics.yml")).unwrap();
    for t in [DVec3::new(0.0, 0.0, 420.0), DVec3::new(-150.0, -100.0, 420.0)] {
        silhouette_matches_projection(cam, Isometry3::new(EulerAngles::from_degrees(10.0, -150.0, 30.0).to_quat(), t));
    }
}

/// The NIST artefact under a ring light looks like a metal part: dark and bright facets,
/// black background. The picture is kept in docs/ (see crates/render/examples/ring_light.rs).
#[test]
fn nist_artefact_under_a_ring_light() {
    let cam = Camera::pinhole(640, 480, 1400.0, 1400.0, 319.5, 239.5).unwrap();
    let f = silhouette_matches_projection(
        cam,
        Isometry3::new(EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 400.0)),
    );
    let img = f.color.to_rgb8();
    let lum: Vec<u8> = img.pixels().map(|p| p[1]).collect();
    let part: Vec<u8> = lum.iter().zip(&f.ids).filter(|(_, id)| **id == 1).map(|(l, _)| *l).collect();
    let (min, max) = (part.iter().min().unwrap(), part.iter().max().unwrap());
    assert!(*max > 150 && *min < 90, "part luminance range {min}..{max}");
    // Background: black, except where MSAA blends the part's edge into it.
    let (w, h) = (f.width as i64, f.height as i64);
    let part_near = |u: i64, v: i64| {
        (-1..=1).any(|dv| {
            (-1..=1).any(|du| {
                let (x, y) = (u + du, v + dv);
                x >= 0 && y >= 0 && x < w && y < h && f.ids[(y * w + x) as usize] == 1
            })
        })
    };
    for v in 0..h {
        for u in 0..w {
            if !part_near(u, v) {
                assert_eq!(lum[(v * w + u) as usize], 0, "background at ({u}, {v})");
            }
        }
    }
}
