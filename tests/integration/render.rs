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

/// A renderer with `mesh` uploaded and the Ti-64 material.
pub fn ti64_part(mesh: &Mesh) -> (Renderer, GpuMesh, GpuMaterial) {
    let r = Renderer::new().unwrap();
    let g = r.upload(mesh).unwrap();
    let mat = r.upload_material(&MaterialDesc::ti64()).unwrap();
    (r, g, mat)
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

/// One object lit by `ambient` alone, on black: its colour is its coverage times `ambient`
/// (times the albedo).
fn ambient_only<'a>(camera: Camera, mesh: &'a GpuMesh, mat: &'a GpuMaterial, ambient: f32) -> Scene<'a> {
    Scene {
        camera,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![DrawObject { mesh, world_from_model: Isometry3::IDENTITY, material: Some(mat), id: 1 }],
        lights: vec![],
        ambient: [ambient; 3],
        background: Background::Color([0.0; 3]),
    }
}

/// A fronto-parallel plane at depth `z` covering the image of pinhole `cam` beyond u = `at`
/// (axis 0: a vertical edge) or beyond v = `at` (axis 1: a horizontal edge).
fn half_plane(cam: &Camera, axis: usize, at: f64, z: f64) -> Mesh {
    let e = if axis == 0 { (at - cam.cx) * z / cam.fx } else { (at - cam.cy) * z / cam.fy };
    let c = |a: f64, b: f64| if axis == 0 { DVec3::new(a, b, z) } else { DVec3::new(b, a, z) };
    // An open mesh: drawn double-sided, so the winding does not matter.
    quad([c(e, -1e3), c(1e3, -1e3), c(1e3, 1e3), c(e, 1e3)])
}

pub fn nist() -> Mesh {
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
    let (mut r, g, mat) = ti64_part(&mesh);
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
    let (mut r, g, mat) = ti64_part(&plane);
    let opts = RenderOptions { normals: true, ..RenderOptions::default() };
    let f = r.render(&one_object(cam, &g, &mat, cam_from_model, 4.0e5), &opts).unwrap();
    let n = cam_from_model.transform_vector(DVec3::Z);
    let d = n.dot(cam_from_model.translation);
    // The normal read back is the plane's, turned towards the camera.
    let towards = if d > 0.0 { -n } else { n };
    let normals = f.normals.as_ref().expect("normals asked for");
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
            let m = DVec3::from(normals[i].map(|x| x as f64));
            assert!((m - towards).length() < 3e-3, "({u}, {v}): normal {m} vs {towards}");
        }
    }
    assert!(normals.iter().zip(&f.ids).all(|(m, &id)| id != 0 || *m == [0.0; 3]), "no normal off the plane");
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
    let (mut r, g, mat) = ti64_part(&mesh);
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

/// Nearest hit of a ray from the origin along `dir` with the mesh placed by `cam_from_model`:
/// (distance along dir, triangle, barycentrics u, v). Möller-Trumbore.
fn ray_cast(mesh: &Mesh, cam_from_model: &Isometry3, dir: DVec3) -> Option<(f64, usize, f64, f64)> {
    let mut best: Option<(f64, usize, f64, f64)> = None;
    for (k, t) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = t.map(|i| cam_from_model.transform_point(mesh.positions[i as usize].as_dvec3()));
        let (e1, e2) = (b - a, c - a);
        let p = dir.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-12 {
            continue;
        }
        let s = -a;
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = dir.dot(q) / det;
        let d = e2.dot(q) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && d > 0.0 && best.is_none_or(|b| d < b.0) {
            best = Some((d, k, u, v));
        }
    }
    best
}

/// BoxTextured's Cesium logo shows the right way round: with ambient light only, every
/// rendered pixel of the box equals its texture at the UV an independent ray cast finds
/// (glTF convention, v = 0 at the top row); sampling with v flipped would not match.
#[test]
fn box_textured_shows_its_texture_the_right_way_round() {
    let (mesh, _) = load_mesh(&data("gltf/BoxTextured/glTF/BoxTextured.gltf"), &LoadOptions::default()).unwrap();
    let tex = mesh.materials[0].base_color_texture.clone().unwrap();
    let uvs = mesh.uvs.clone().unwrap();
    let cam = Camera::pinhole(320, 240, 300.0, 300.0, 160.0, 120.0).unwrap();
    let cam_from_model =
        Isometry3::new(EulerAngles::from_degrees(25.0, 20.0, 10.0).to_quat(), DVec3::new(0.0, 0.0, 3000.0));
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&mesh).unwrap();
    let scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![DrawObject { mesh: &g, world_from_model: cam_from_model, material: None, id: 1 }],
        lights: vec![],
        ambient: [1.0; 3],
        background: Background::Color([0.0; 3]),
    };
    let f = r.render(&scene, &RenderOptions { msaa: 1, ..RenderOptions::default() }).unwrap();
    let img = f.color.to_rgb8();
    // glTF's default sampler repeats: BoxTextured's UVs run from 0 to 2.
    let sample = |u: f64, v: f64| {
        let (u, v) = (u.rem_euclid(1.0), v.rem_euclid(1.0));
        let (x, y) = ((u * tex.width() as f64 - 0.5).round(), (v * tex.height() as f64 - 0.5).round());
        let p = tex
            .get_pixel(x.clamp(0.0, tex.width() as f64 - 1.0) as u32, y.clamp(0.0, tex.height() as f64 - 1.0) as u32);
        [p[0] as f64, p[1] as f64, p[2] as f64]
    };
    let (mut right, mut flipped, mut n) = (0.0, 0.0, 0);
    for y in (0..240).step_by(2) {
        for x in (0..320).step_by(2) {
            if f.ids[(y * 320 + x) as usize] != 1 {
                continue;
            }
            let ray = DVec3::new((x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0);
            let Some((_, k, bu, bv)) = ray_cast(&mesh, &cam_from_model, ray) else { continue };
            let t = mesh.triangles[k];
            let uv = uvs[t[0] as usize].as_dvec2() * (1.0 - bu - bv)
                + uvs[t[1] as usize].as_dvec2() * bu
                + uvs[t[2] as usize].as_dvec2() * bv;
            let px = img.get_pixel(x, y);
            let got = [px[0] as f64, px[1] as f64, px[2] as f64];
            let diff = |e: [f64; 3]| (0..3).map(|c| (e[c] - got[c]).abs()).sum::<f64>() / 3.0;
            right += diff(sample(uv.x, uv.y));
            flipped += diff(sample(uv.x, 1.0 - uv.y));
            n += 1;
        }
    }
    let (right, flipped) = (right / n as f64, flipped / n as f64);
    assert!(n > 1000, "{n} pixels of the box");
    assert!(right < 12.0 && flipped > 3.0 * right, "mean |diff|: as mapped {right:.1}, v flipped {flipped:.1}");
}

/// Noise statistics of a flat field match the sensor model; the seed makes it repeatable.
#[test]
fn sensor_noise_statistics_and_seed() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(256, 192, 300.0, 300.0, 127.5, 95.5).unwrap();
    let mut r = Renderer::new().unwrap();
    let sensor = SensorModel {
        noise: true,
        srgb: false,
        bit_depth: 16,
        full_well: 10_000.0,
        read_noise: 5.0,
        seed: 7,
        ..SensorModel::default()
    };
    let scene = empty_scene(cam, 0.25);
    let opts = RenderOptions { msaa: 1, shadows: false, sensor, ..RenderOptions::default() };
    let a = r.render(&scene, &opts).unwrap().color.to_rgb16();
    let vals: Vec<f64> = a.as_raw().iter().map(|&v| v as f64).collect();
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt();
    // 2500 e- of signal; sd = sqrt(2500 + 5^2) e-; 65535 / 10000 DN per e-.
    let (want_mean, want_sd) = (0.25 * 65535.0, (2525.0f64).sqrt() * 6.5535);
    assert!((mean - want_mean).abs() < 0.002 * want_mean, "mean {mean} vs {want_mean}");
    assert!((sd - want_sd).abs() < 0.03 * want_sd, "sd {sd} vs {want_sd}");
    // Channels are independent.
    let ch = |c: usize| a.pixels().map(move |p| p[c] as f64 - mean);
    let cov: f64 = ch(0).zip(ch(1)).map(|(x, y)| x * y).sum::<f64>() / (vals.len() / 3) as f64;
    assert!(cov.abs() / (sd * sd) < 0.03, "R/G correlation {}", cov / (sd * sd));
    let b = r.render(&scene, &opts).unwrap().color.to_rgb16();
    assert_eq!(a, b, "same seed, same image");
    let c = r
        .render(&scene, &RenderOptions { sensor: SensorModel { seed: 8, ..sensor }, ..opts })
        .unwrap()
        .color
        .to_rgb16();
    assert_ne!(a, c);
    // Vignetting: the corner ray is theta off-axis; linear DN falls by cos^4(theta).
    let v = RenderOptions { sensor: SensorModel { noise: false, vignetting: 1.0, ..sensor }, ..opts };
    let img = r.render(&scene, &v).unwrap().color.to_rgb16();
    let corner = img.get_pixel(0, 0)[1] as f64;
    let centre = 0.25 * 65535.0;
    let n2 = (127.5f64 / 300.0).powi(2) + (95.5f64 / 300.0).powi(2);
    let want = 1.0 / (1.0 + n2).powi(2);
    assert!((corner / centre - want).abs() < 2e-3, "corner ratio {} vs {want}", corner / centre);
}

/// A scene of nothing but a uniform grey background of radiance `level`.
fn empty_scene(camera: Camera, level: f32) -> Scene<'static> {
    Scene {
        camera,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![],
        lights: vec![],
        ambient: [0.0; 3],
        background: Background::Color([level; 3]),
    }
}

/// The tone curve: `gamma` maps each linear value v to v^(1 / gamma) before the sRGB
/// encoding, over a ramp of radiances.
#[test]
fn the_sensor_gamma_bends_the_tone_curve() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5).unwrap();
    let mut r = Renderer::new().unwrap();
    let mut values = Vec::new();
    for level in [0.02f32, 0.05, 0.1, 0.2, 0.4, 0.7] {
        let scene = empty_scene(cam, level);
        let mut render = |gamma: f32| {
            let sensor = SensorModel { srgb: false, bit_depth: 16, gamma, ..SensorModel::default() };
            let opts = RenderOptions { msaa: 1, shadows: false, sensor, ..RenderOptions::default() };
            r.render(&scene, &opts).unwrap().color.to_rgb16().get_pixel(32, 24)[1] as f64 / 65535.0
        };
        let (linear, bent) = (render(1.0), render(2.2));
        assert!((linear - level as f64).abs() < 1e-3, "{level}: {linear}");
        assert!((bent - linear.powf(1.0 / 2.2)).abs() < 2e-4, "{level}: {bent} against {}", linear.powf(1.0 / 2.2));
        values.push(bent);
    }
    assert!(values.windows(2).all(|w| w[1] > w[0]), "{values:?}");
    let bad = SensorModel { gamma: 0.0, ..SensorModel::default() };
    let e = r
        .render(&empty_scene(cam, 0.1), &RenderOptions { sensor: bad, ..RenderOptions::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("sensor.gamma"), "{e}");
}

/// Visible masks come from the id image; full masks ignore occlusion.
#[test]
fn visible_and_full_masks_of_overlapping_objects() {
    let cam = Camera::pinhole(320, 240, 400.0, 400.0, 159.5, 119.5).unwrap();
    let s = 40.0;
    let sq = quad([DVec3::new(-s, -s, 0.0), DVec3::new(s, -s, 0.0), DVec3::new(s, s, 0.0), DVec3::new(-s, s, 0.0)]);
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&sq).unwrap();
    let mat = r.upload_material(&MaterialDesc::matte([0.5; 3], 0.5)).unwrap();
    let scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![
            DrawObject {
                mesh: &g,
                world_from_model: Isometry3::from_translation(DVec3::new(0.0, 0.0, 500.0)),
                material: Some(&mat),
                id: 1,
            },
            DrawObject {
                mesh: &g,
                world_from_model: Isometry3::from_translation(DVec3::new(30.0, 10.0, 400.0)),
                material: Some(&mat),
                id: 2,
            },
        ],
        lights: vec![],
        ambient: [0.5; 3],
        background: Background::Color([0.0; 3]),
    };
    let f = r.render(&scene, &RenderOptions { instance_masks: true, ..RenderOptions::default() }).unwrap();
    let vis1 = f.visible_mask(1);
    let full1 = &f.instance_masks.iter().find(|(id, _)| *id == 1).unwrap().1;
    let full2 = &f.instance_masks.iter().find(|(id, _)| *id == 2).unwrap().1;
    let count = |m: &[bool]| m.iter().filter(|&&b| b).count();
    assert!(vis1.iter().zip(full1.iter()).all(|(v, f)| !v || *f), "visible within full");
    assert!(count(full1) > count(&vis1) + 1000, "the front square hides part of the back one");
    assert_eq!(&f.visible_mask(2), full2, "nothing hides the front square");
    // The back square's full mask is the exact projection: 80 mm at 500 mm, f = 400 -> 64 px.
    assert_eq!(count(full1), 64 * 64);
}

/// Light 0 casts shadows: a block on a plate darkens the plate on the far side.
#[test]
fn shadow_map_darkens_the_plate_behind_a_block() {
    let (block, _) = load_mesh(&data("meshes/trimesh/20mm-xyz-cube.stl"), &LoadOptions::default()).unwrap();
    let mut block = block;
    block.recentre(Origin::BboxCentre).unwrap();
    let mut r = Renderer::new().unwrap();
    let gb = r.upload(&block).unwrap();
    let (shadow, plate_px) = plate_shadow(&mut r, &gb, 10.0);
    let darker = shadow.iter().filter(|&&x| x).count();
    // The shadow of a 20 mm cube lit from 40 degrees above the plate spans a few hundred px.
    assert!(darker > 200 && darker < plate_px / 4, "{darker} of {plate_px} plate pixels in shadow");
}

/// With `point_shadows` every point light casts a shadow too, whatever the lights' order:
/// two point lights on either side of a block (a directional light from straight above,
/// light 0, and a weak one between them) darken the plate on both far sides; without it
/// only light 0's shadow exists, hidden under the block. More point lights than the shadow
/// maps hold are refused naming the option.
#[test]
fn point_shadows_let_every_point_light_cast_one() {
    use photopose_render::MAX_SHADOW_MAPS;
    let (mut block, _) = load_mesh(&data("meshes/trimesh/20mm-xyz-cube.stl"), &LoadOptions::default()).unwrap();
    block.recentre(Origin::BboxCentre).unwrap();
    let mut r = Renderer::new().unwrap();
    let gb = r.upload(&block).unwrap();
    let (cam, cam_from_world, gp, mat) = plate_view(&mut r);
    let point = |x: f64| Light::Point { position: DVec3::new(x, 0.0, 120.0), intensity: [1.5e4; 3] };
    let mut scene = Scene {
        camera: cam,
        cam_from_world,
        objects: vec![
            DrawObject { mesh: &gp, world_from_model: Isometry3::IDENTITY, material: Some(&mat), id: 1 },
            DrawObject {
                mesh: &gb,
                world_from_model: Isometry3::from_translation(DVec3::new(0.0, 0.0, 10.0)),
                material: Some(&mat),
                id: 2,
            },
        ],
        lights: vec![
            Light::Directional { direction: -DVec3::Z, irradiance: [0.05; 3] },
            point(-150.0),
            Light::Directional { direction: DVec3::new(0.0, 0.3, -1.0), irradiance: [0.01; 3] },
            point(150.0),
        ],
        ambient: [0.01; 3],
        background: Background::Color([0.0; 3]),
    };
    let render = |r: &mut Renderer, scene: &Scene, point_shadows| {
        r.render(scene, &RenderOptions { point_shadows, ..RenderOptions::default() })
            .map(|f| (f.color.to_rgb8(), f.ids))
    };
    let (on, ids) = render(&mut r, &scene, true).unwrap();
    let (off, _) = render(&mut r, &scene, false).unwrap();
    let unlit =
        r.render(&scene, &RenderOptions { shadows: false, ..RenderOptions::default() }).unwrap().color.to_rgb8();
    // Plate pixels under 0.9 of their (sRGB) value without point shadows, left and right of
    // the block (one point light of two blocked: about 0.85); and pixels that light 0's
    // shadow darkens without them.
    let (mut left, mut right, mut light0) = (0, 0, 0);
    for (i, id) in ids.iter().enumerate() {
        let (x, y) = ((i % 320) as u32, (i / 320) as u32);
        let (a, b, c) = (on.get_pixel(x, y)[1] as f64, off.get_pixel(x, y)[1] as f64, unlit.get_pixel(x, y)[1] as f64);
        if *id == 1 && a < 0.9 * b {
            if x < 160 { left += 1 } else { right += 1 }
        }
        light0 += (*id == 1 && b < 0.9 * c) as usize;
    }
    assert!(left > 200 && right > 200, "shadowed plate pixels: {left} left, {right} right of the block");
    assert_eq!(light0, 0, "light 0's shadow lies under the block");
    // The two point lights swapped in the list: the same image (each has its own map).
    scene.lights.swap(1, 3);
    let (swapped, _) = render(&mut r, &scene, true).unwrap();
    let differ = (0..240u32)
        .flat_map(|y| (0..320u32).map(move |x| (x, y)))
        .filter(|&(x, y)| (swapped.get_pixel(x, y)[1] as i32 - on.get_pixel(x, y)[1] as i32).abs() > 2);
    assert_eq!(differ.count(), 0, "the lights' order changes the image");
    scene.lights = (0..=MAX_SHADOW_MAPS).map(|k| point(-150.0 + k as f64)).collect();
    let e = render(&mut r, &scene, true).unwrap_err().to_string();
    assert!(e.contains("point_shadows"), "{e}");
    scene.lights.pop();
    render(&mut r, &scene, true).unwrap();
}

/// A 320 x 240 camera 300 mm above a 120 mm square plate in z = 0, looking down (OpenCV z
/// forward = world -z): the camera, cam_from_world, the plate and a matte material.
fn plate_view(r: &mut Renderer) -> (Camera, Isometry3, GpuMesh, GpuMaterial) {
    let cam = Camera::pinhole(320, 240, 350.0, 350.0, 159.5, 119.5).unwrap();
    let s = 60.0;
    let plate = quad([DVec3::new(-s, -s, 0.0), DVec3::new(-s, s, 0.0), DVec3::new(s, s, 0.0), DVec3::new(s, -s, 0.0)]);
    let gp = r.upload(&plate).unwrap();
    let mat = r.upload_material(&MaterialDesc::matte([0.6; 3], 0.7)).unwrap();
    let cam_from_world =
        Isometry3::new(EulerAngles::from_degrees(0.0, 180.0, 0.0).to_quat(), DVec3::new(0.0, 0.0, 300.0));
    (cam, cam_from_world, gp, mat)
}

/// A 120 mm square plate in z = 0 seen from 300 mm above, `caster` centred `height` mm above
/// it, lit by a point light from the side: the plate pixels the shadow map darkens to under
/// half their unshadowed value, and the number of plate pixels.
fn plate_shadow(r: &mut Renderer, caster: &GpuMesh, height: f64) -> (Vec<bool>, usize) {
    let (cam, cam_from_world, gp, mat) = plate_view(r);
    let scene = Scene {
        camera: cam,
        cam_from_world,
        objects: vec![
            DrawObject { mesh: &gp, world_from_model: Isometry3::IDENTITY, material: Some(&mat), id: 1 },
            DrawObject {
                mesh: caster,
                world_from_model: Isometry3::from_translation(DVec3::new(0.0, 0.0, height)),
                material: Some(&mat),
                id: 2,
            },
        ],
        lights: vec![Light::Point { position: DVec3::new(-150.0, 0.0, 120.0), intensity: [1.5e4; 3] }],
        ambient: [0.01; 3],
        background: Background::Color([0.0; 3]),
    };
    let on = r.render(&scene, &RenderOptions::default()).unwrap();
    let off = r.render(&scene, &RenderOptions { shadows: false, ..RenderOptions::default() }).unwrap();
    let (a, b) = (on.color.to_rgb8(), off.color.to_rgb8());
    let shadow = (0..320 * 240)
        .map(|i| {
            let (x, y) = ((i % 320) as u32, (i / 320) as u32);
            on.ids[i] == 1 && (a.get_pixel(x, y)[1] as f64) < 0.5 * b.get_pixel(x, y)[1] as f64
        })
        .collect();
    (shadow, on.ids.iter().filter(|&&i| i == 1).count())
}

/// Triplanar maps land at their physical size: a checkerboard of 8-texel squares at
/// 0.1 mm per texel has a period of 1.6 mm, i.e. 8 px at 5 px/mm.
#[test]
fn triplanar_maps_at_physical_scale() {
    use photopose_render::gpu::{SurfaceLayer, SurfaceMaps};
    let n = 64u32;
    let albedo = image::RgbaImage::from_fn(n, n, |x, y| {
        if ((x / 8) + (y / 8)) % 2 == 0 { image::Rgba([255; 4]) } else { image::Rgba([40, 40, 40, 255]) }
    });
    let layer = SurfaceLayer {
        albedo,
        roughness: image::GrayImage::from_pixel(n, n, image::Luma([255])),
        normal: image::RgbaImage::from_pixel(n, n, image::Rgba([128, 128, 255, 255])),
    };
    let maps = SurfaceMaps { layers: vec![layer], mm_per_texel: 0.1, normal_strength: 1.0 };
    let cam = Camera::pinhole(256, 64, 1000.0, 1000.0, 127.5, 31.5).unwrap();
    let s = 30.0;
    let plane = quad([DVec3::new(-s, -s, 0.0), DVec3::new(s, -s, 0.0), DVec3::new(s, s, 0.0), DVec3::new(-s, s, 0.0)]);
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&plane).unwrap();
    let mat = r.upload_material(&MaterialDesc { maps: Some(maps), ..MaterialDesc::matte([1.0; 3], 0.5) }).unwrap();
    let scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![DrawObject {
            mesh: &g,
            world_from_model: Isometry3::from_translation(DVec3::new(0.0, 0.0, 200.0)),
            material: Some(&mat),
            id: 1,
        }],
        lights: vec![],
        ambient: [1.0; 3],
        background: Background::Color([0.0; 3]),
    };
    let f = r.render(&scene, &RenderOptions { msaa: 1, ..RenderOptions::default() }).unwrap();
    let img = f.color.to_luma8();
    let row: Vec<bool> = (0..256).map(|x| img.get_pixel(x, 32)[0] > 128).collect();
    let edges: Vec<usize> = (1..256).filter(|&x| row[x] != row[x - 1]).collect();
    let period = 2.0 * (edges.last().unwrap() - edges[0]) as f64 / (edges.len() - 1) as f64;
    assert!((period - 8.0).abs() < 0.2, "period {period} px ({} edges)", edges.len());
}

/// A fixed scene matches the committed golden images, shaded per block and per sample: mean
/// |diff| below 0.5 DN and 99.9% of pixels within 4 DN (lavapipe's rasterisation is
/// deterministic; the slack covers other LLVM versions). Set PHOTOPOSE_BLESS=1 to rewrite
/// the golden images after a deliberate change, and look at them before committing.
#[test]
fn golden_image_of_a_fixed_scene() {
    let cam = Camera::pinhole(320, 240, 700.0, 700.0, 159.5, 119.5).unwrap();
    let mesh = nist();
    let (mut r, g, mat) = ti64_part(&mesh);
    let cam_from_model =
        Isometry3::new(EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 400.0));
    let mut scene = one_object(cam, &g, &mat, cam_from_model, 1.2e6);
    scene.lights.push(Light::Directional { direction: DVec3::new(1.0, 1.0, 1.0), irradiance: [0.3; 3] });
    for (sample_shading, name) in [(false, "nist_ring_light_320x240"), (true, "nist_ring_light_320x240_sample_shading")]
    {
        let f = r.render(&scene, &RenderOptions { sample_shading, ..RenderOptions::default() }).unwrap();
        let img = f.color.to_rgb8();
        let path = crate::common::repo_root().join(format!("tests/golden/{name}.png"));
        if std::env::var_os("PHOTOPOSE_BLESS").is_some() {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            img.save(&path).unwrap();
        }
        let golden = image::open(&path).expect("golden image (run once with PHOTOPOSE_BLESS=1)").to_rgb8();
        assert_eq!(golden.dimensions(), img.dimensions());
        let diffs: Vec<i32> =
            img.as_raw().iter().zip(golden.as_raw()).map(|(a, b)| (*a as i32 - *b as i32).abs()).collect();
        let mean = diffs.iter().sum::<i32>() as f64 / diffs.len() as f64;
        let over = diffs.iter().filter(|&&d| d > 4).count();
        assert!(mean < 0.5 && over * 1000 <= diffs.len(), "{name}: mean |diff| {mean:.3}, {over} values over 4 DN");
    }
}

/// An image background is stretched over the frame (sRGB in, sRGB out).
#[test]
fn image_background() {
    let img = image::RgbaImage::from_fn(2, 2, |x, y| match (x, y) {
        (0, 0) => image::Rgba([200, 30, 30, 255]),
        (1, 0) => image::Rgba([30, 200, 30, 255]),
        (0, 1) => image::Rgba([30, 30, 200, 255]),
        _ => image::Rgba([120, 120, 120, 255]),
    });
    let cam = Camera::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5).unwrap();
    let mut r = Renderer::new().unwrap();
    let scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![],
        lights: vec![],
        ambient: [0.0; 3],
        background: Background::Image(std::sync::Arc::new(img)),
    };
    let f = r.render(&scene, &RenderOptions::default()).unwrap();
    let out = f.color.to_rgb8();
    for ((x, y), want) in
        [((0, 0), [200, 30, 30]), ((63, 0), [30, 200, 30]), ((0, 47), [30, 30, 200]), ((63, 47), [120, 120, 120])]
    {
        let p = out.get_pixel(x, y).0;
        assert!(p.iter().zip(want).all(|(a, b)| (*a as i32 - b).abs() <= 2), "({x}, {y}): {p:?} vs {want:?}");
    }
    assert!(f.ids.iter().all(|&i| i == 0) && f.depth_mm.iter().all(|&d| d == 0.0));
}

/// Optical blur: a sharp vertical edge spreads into an erf whose 10-90% width is
/// 2.563 sigma (pixel sampling adds a little); without blur it spans under two pixels.
#[test]
fn optical_blur_spreads_an_edge_by_sigma() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(160, 40, 200.0, 200.0, 79.5, 19.5).unwrap();
    // The edge at u = 80.0 exactly (between pixel centres 79 and 80 would be 79.5).
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&half_plane(&cam, 0, 80.0, 300.0)).unwrap();
    let mat = r.upload_material(&MaterialDesc::matte([1.0; 3], 0.5)).unwrap();
    let scene = ambient_only(cam, &g, &mat, 0.5);
    let mut width = |sigma: f32| {
        let sensor = SensorModel { srgb: false, bit_depth: 16, blur_sigma: sigma, ..SensorModel::default() };
        let f = r.render(&scene, &RenderOptions { sensor, ..RenderOptions::default() }).unwrap();
        let img = f.color.to_luma16();
        let row: Vec<f64> = (0..160).map(|x| img.get_pixel(x, 20)[0] as f64).collect();
        let top = row[150];
        // Linear interpolation of the 10% and 90% crossings.
        let cross = |level: f64| {
            let k = (1..160).find(|&x| row[x] >= level * top).unwrap();
            (k - 1) as f64 + (level * top - row[k - 1]) / (row[k] - row[k - 1])
        };
        cross(0.9) - cross(0.1)
    };
    let sharp = width(0.0);
    let blurred = width(2.0);
    assert!(sharp < 2.0, "sharp edge width {sharp}");
    assert!((blurred - 2.563 * 2.0).abs() < 0.1 * 2.563 * 2.0, "blurred width {blurred} vs {}", 2.563 * 2.0);
}

/// A flat metal face under one directional light reflects the radiance of the GGX
/// microfacet model with the exact Smith masking-shadowing term (the separable form path
/// tracers such as Cycles use) and Schlick's Fresnel, at several roughnesses and angles:
/// `F D G1(l) G1(v) / (4 (n.l) (n.v)) E (n.l)`, computed here independently of the shader.
#[test]
fn metal_reflects_the_ggx_smith_radiance() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(64, 48, 60.0, 60.0, 32.0, 24.0).unwrap();
    let s = 20.0;
    let plane = quad([DVec3::new(-s, -s, 0.0), DVec3::new(-s, s, 0.0), DVec3::new(s, s, 0.0), DVec3::new(s, -s, 0.0)]);
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&plane).unwrap();
    let f0 = 0.5f64;
    let irradiance = 2.0f64;
    // (roughness, tilt of the face about y, angle of the light from the view axis), degrees.
    for (rough, tilt, light) in
        [(0.75, 20.0, 50.0), (0.75, 55.0, 80.0), (0.4, 30.0, 25.0), (0.4, 0.0, 40.0), (0.9, 65.0, 10.0)]
    {
        let desc = MaterialDesc { base_color: [f0 as f32; 3], roughness: rough as f32, ..MaterialDesc::ti64() };
        let mat = r.upload_material(&desc).unwrap();
        let (t, a) = (f64::to_radians(tilt), f64::to_radians(light));
        let rot = glam::DQuat::from_rotation_y(t);
        let mut scene = one_object(cam, &g, &mat, Isometry3::new(rot, DVec3::new(0.0, 0.0, 200.0)), 0.0);
        // The light arrives from `l` (towards the light), in the x-z plane, on the side the
        // face turns to.
        let l = DVec3::new(-a.sin(), 0.0, -a.cos());
        scene.lights = vec![Light::Directional { direction: -l, irradiance: [irradiance as f32; 3] }];
        scene.ambient = [0.0; 3];
        let sensor = SensorModel { srgb: false, bit_depth: 16, ..SensorModel::default() };
        let opts = RenderOptions { msaa: 1, shadows: false, sensor, ..RenderOptions::default() };
        let got = r.render(&scene, &opts).unwrap().color.to_rgb16().get_pixel(32, 24)[1] as f64 / 65535.0;
        // The reference: the face's normal, the view towards the camera at the centre ray.
        let n = rot * DVec3::new(0.0, 0.0, -1.0);
        let v = DVec3::new(0.0, 0.0, -1.0);
        let h = (l + v).normalize();
        let (nl, nv, nh, vh) = (n.dot(l), n.dot(v), n.dot(h), v.dot(h));
        let alpha2 = (rough * rough) * (rough * rough);
        let d = alpha2 / (std::f64::consts::PI * (nh * nh * (alpha2 - 1.0) + 1.0).powi(2));
        let g1 = |x: f64| 2.0 * x / (x + (alpha2 + (1.0 - alpha2) * x * x).sqrt());
        let fresnel = f0 + (1.0 - f0) * (1.0 - vh).powi(5);
        let want = fresnel * d * g1(nl) * g1(nv) / (4.0 * nl * nv) * irradiance * nl;
        assert!(want > 0.02 && want < 0.9, "the case must not clip: {want}");
        assert!(
            (got - want).abs() < 0.01 * want + 2e-4,
            "roughness {rough}, tilt {tilt}, light {light}: rendered {got:.5}, GGX-Smith {want:.5}"
        );
    }
}

/// Normal maps from the texture crate light up the side of each ridge that faces the light,
/// along both map axes (a sign error in x or y, or a swapped axis, flips or kills the
/// correlation): a plane facing the camera carries ridges h = A sin(2 pi x / P) (then along
/// y); a directional light from +x (then +y) must make the image brightest where dh/dx < 0.
#[test]
fn texture_normal_maps_shade_the_side_facing_the_light() {
    use photopose_render::gpu::SurfaceMaps;
    use photopose_texture::maps::{MapParams, maps_from_height};
    use photopose_texture::pbf::Skin;
    let (n, texel, cycles) = (64usize, 0.1, 4.0);
    let period = n as f64 * texel / cycles; // 1.6 mm = 8 px at 5 px/mm
    let amp_um = 0.3 * period / std::f64::consts::TAU * 1000.0; // slope amplitude 0.3
    let cam = Camera::pinhole(320, 320, 1000.0, 1000.0, 159.5, 159.5).unwrap();
    let s = 20.0;
    // Counter-clockwise seen from the camera: the face looks at it (normal -z).
    let plane = quad([DVec3::new(-s, -s, 0.0), DVec3::new(-s, s, 0.0), DVec3::new(s, s, 0.0), DVec3::new(s, -s, 0.0)]);
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&plane).unwrap();
    for axis in 0..2 {
        let h = photopose_texture::Surface::from_fn(n, n, texel, texel, |x, y| {
            amp_um * (std::f64::consts::TAU * if axis == 0 { x } else { y } / period).sin()
        })
        .unwrap();
        let mp = MapParams { texel_mm: texel, cavity_darkening: 0.0, ..Default::default() };
        let set = maps_from_height(&h, Skin::Up, &mp).unwrap();
        let maps = SurfaceMaps::from_texture(std::slice::from_ref(&set)).unwrap();
        let mat = r.upload_material(&MaterialDesc { maps: Some(maps), ..MaterialDesc::matte([1.0; 3], 1.0) }).unwrap();
        // Towards the light (the light travels the other way).
        let dir = if axis == 0 { DVec3::new(1.0, 0.0, -1.0) } else { DVec3::new(0.0, 1.0, -1.0) };
        let mut scene = one_object(cam, &g, &mat, Isometry3::from_translation(DVec3::new(0.0, 0.0, 200.0)), 0.0);
        scene.lights = vec![Light::Directional { direction: -dir.normalize(), irradiance: [3.0; 3] }];
        let f = r.render(&scene, &RenderOptions { msaa: 1, shadows: false, ..RenderOptions::default() }).unwrap();
        let img = f.color.to_luma8();
        // Along the ridge axis through the centre: brightness against -cos(k (x - texel/2)).
        let (mut sb, mut se, mut sbb, mut see, mut sbe, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 70..250u32 {
            let (u, v) = if axis == 0 { (i, 160) } else { (160, i) };
            let b = img.get_pixel(u, v)[0] as f64;
            let x = (i as f64 - 159.5) * 200.0 / 1000.0; // model mm along the axis
            let e = -(std::f64::consts::TAU * (x - texel / 2.0) / period).cos();
            (sb, se, sbb, see, sbe, m) = (sb + b, se + e, sbb + b * b, see + e * e, sbe + b * e, m + 1.0);
        }
        let corr =
            (sbe / m - sb / m * se / m) / ((sbb / m - (sb / m).powi(2)).sqrt() * (see / m - (se / m).powi(2)).sqrt());
        assert!(corr > 0.8, "axis {axis}: brightness vs expected shading correlation {corr}");
    }
}

/// The parametric PBF maps (three skins) render on the NIST artefact: the part is lit, its
/// faces show texture (more local variation than the untextured material), and the picture
/// is kept in docs/nist_pbf_maps.png (PHOTOPOSE_BLESS=1 rewrites it).
#[test]
fn pbf_maps_on_the_nist_artefact() {
    use photopose_render::gpu::SurfaceMaps;
    use photopose_texture::maps::{MapParams, maps_from_height};
    use photopose_texture::pbf::{PbfParams, Skin, synthesize_pbf};
    let sets: Vec<_> = Skin::ALL
        .iter()
        .map(|&skin| {
            let h = synthesize_pbf(&PbfParams::preset(skin), 1024, 0.004);
            maps_from_height(&h, skin, &MapParams { texel_mm: 0.016, ..Default::default() }).unwrap()
        })
        .collect();
    let maps = SurfaceMaps::from_texture(&sets).unwrap();
    let cam = Camera::pinhole(640, 480, 1400.0, 1400.0, 319.5, 239.5).unwrap();
    let pose = Isometry3::new(EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 400.0));
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&nist()).unwrap();
    let textured = r.upload_material(&MaterialDesc::textured_metal(maps)).unwrap();
    let plain = r.upload_material(&MaterialDesc::ti64()).unwrap();
    let opts = RenderOptions::default();
    let ft = r.render(&one_object(cam, &g, &textured, pose, 1.2e6), &opts).unwrap();
    let fp = r.render(&one_object(cam, &g, &plain, pose, 1.2e6), &opts).unwrap();
    // Local variation: mean absolute difference of horizontal neighbours inside the part.
    let texture = |f: &Frame| {
        let img = f.color.to_luma8();
        let (mut s, mut k) = (0.0, 0.0);
        for v in 0..f.height {
            for u in 1..f.width - 1 {
                let i = (v * f.width + u) as usize;
                if f.ids[i] == 1 && f.ids[i - 1] == 1 && f.ids[i + 1] == 1 {
                    s += (img.get_pixel(u, v)[0] as f64 - img.get_pixel(u - 1, v)[0] as f64).abs();
                    k += 1.0;
                }
            }
        }
        s / k
    };
    let (tt, tp) = (texture(&ft), texture(&fp));
    assert!(tt > 1.5 * tp, "textured {tt} vs plain {tp}");
    let part: Vec<u8> =
        ft.color.to_luma8().pixels().zip(&ft.ids).filter(|(_, id)| **id == 1).map(|(p, _)| p[0]).collect();
    let mean = part.iter().map(|&v| v as f64).sum::<f64>() / part.len() as f64;
    assert!(mean > 30.0 && mean < 200.0, "mean part luminance {mean}");
    if std::env::var_os("PHOTOPOSE_BLESS").is_some() {
        photopose_render::output::write_png(&crate::common::repo_root().join("docs/nist_pbf_maps.png"), &ft.color)
            .unwrap();
    }
}

/// Frames in flight are independent: submitting four frames before collecting any gives the
/// same images and labels as rendering each alone, and dropping a ticket unread is harmless.
#[test]
fn frames_in_flight_match_frames_rendered_one_at_a_time() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(160, 120, 350.0, 350.0, 79.5, 59.5).unwrap();
    let (mut r, g, mat) = ti64_part(&nist());
    let scenes: Vec<Scene> = (0..4)
        .map(|k| {
            let pose = Isometry3::new(
                EulerAngles::from_degrees(10.0 * k as f64, -140.0 + 15.0 * k as f64, 20.0).to_quat(),
                DVec3::new(0.0, 0.0, 400.0 + 20.0 * k as f64),
            );
            one_object(cam, &g, &mat, pose, 1.2e6)
        })
        .collect();
    let opts = |k: u32| RenderOptions {
        instance_masks: true,
        sensor: SensorModel { noise: true, seed: k, ..SensorModel::default() },
        ..RenderOptions::default()
    };
    let alone: Vec<Frame> = scenes.iter().zip(0..).map(|(s, k)| r.render(s, &opts(k)).unwrap()).collect();
    let mut tickets: Vec<_> = scenes.iter().zip(0..).map(|(s, k)| Some(r.submit(s, &opts(k)).unwrap())).collect();
    drop(tickets[1].take());
    for (k, t) in tickets.into_iter().enumerate() {
        let Some(t) = t else { continue };
        let f = r.collect(t).unwrap();
        let a = &alone[k];
        assert_eq!(f.color.as_bytes(), a.color.as_bytes(), "frame {k}: colour");
        assert_eq!(f.depth_mm, a.depth_mm, "frame {k}: depth");
        assert_eq!(f.ids, a.ids, "frame {k}: ids");
        assert_eq!(f.instance_masks, a.instance_masks, "frame {k}: instance masks");
        assert!(f.ids.iter().filter(|&&i| i == 1).count() > 1000, "frame {k} shows the part");
    }
    // Different poses and seeds give different frames (the comparison above can fail).
    assert_ne!(alone[0].color.as_bytes(), alone[2].color.as_bytes());
}

/// Pass timing names every stage, the stages together take no longer than the call, and
/// the frame is the one rendered without timing.
#[test]
fn pass_timing_names_every_stage_and_changes_nothing() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(160, 120, 350.0, 350.0, 79.5, 59.5).unwrap();
    let (mut r, g, mat) = ti64_part(&nist());
    let pose = Isometry3::new(EulerAngles::from_degrees(30.0, -95.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 460.0));
    let scene = one_object(cam, &g, &mat, pose, 1.2e6);
    let opts = RenderOptions {
        instance_masks: true,
        sensor: SensorModel { noise: true, seed: 3, ..SensorModel::default() },
        ..RenderOptions::default()
    };
    let plain = r.render(&scene, &opts).unwrap();
    r.set_pass_timing(true);
    let t0 = std::time::Instant::now();
    let timed = r.render(&scene, &opts).unwrap();
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3;
    r.set_pass_timing(false);
    let names: Vec<&str> = r.last_pass_ms().iter().map(|p| p.0).collect();
    let stages = [
        "prepare",
        "shadow",
        "background",
        "g-buffer",
        "classify",
        "shade",
        "resolve",
        "defocus",
        "blur",
        "post",
        "copies",
    ];
    assert_eq!(names, stages);
    // The stages that ran took time, and together no more than the whole call.
    let ms: std::collections::HashMap<&str, f64> = r.last_pass_ms().iter().copied().collect();
    assert!(ms["g-buffer"] > 0.0 && ms["post"] > 0.0 && ms["prepare"] > 0.0, "{ms:?}");
    let total: f64 = ms.values().sum();
    assert!(total <= wall_ms + 0.5, "stages {total:.2} ms within a {wall_ms:.2} ms call: {ms:?}");
    assert_eq!(timed.color.as_bytes(), plain.color.as_bytes());
    assert_eq!(timed.instance_masks, plain.instance_masks);
}

/// A ticket is collected by the renderer that submitted it, and nobody else.
#[test]
fn a_ticket_is_collected_only_by_its_renderer() {
    let cam = Camera::pinhole(160, 120, 350.0, 350.0, 79.5, 59.5).unwrap();
    let (mut r, g, mat) = ti64_part(&nist());
    let pose = Isometry3::new(EulerAngles::from_degrees(30.0, -95.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 460.0));
    let scene = one_object(cam, &g, &mat, pose, 1.2e6);
    let mut other = Renderer::new().unwrap();
    let t = r.submit(&scene, &RenderOptions::default()).unwrap();
    let e = other.collect(t).err().expect("another renderer's ticket is refused").to_string();
    assert!(e.contains("another renderer"), "{e}");
    let t = r.submit(&scene, &RenderOptions::default()).unwrap();
    assert!(r.collect(t).is_ok());
}

/// Thin-lens defocus: an edge between a dark and a bright plane at depth z spreads into the
/// edge profile of a disc whose radius is the circle of confusion predicted from the focal
/// length, f-number and focused distance; in focus it stays sharp; the labels never blur.
#[test]
fn thin_lens_defocus_spreads_an_edge_by_the_circle_of_confusion() {
    use photopose_render::sensor::SensorModel;
    let (fx, pitch_um, n) = (2000.0, 3.45, 1.4);
    let cam = Camera::pinhole(160, 40, fx, fx, 79.5, 19.5).unwrap();
    let z = 400.0;
    let x0 = (80.0 - cam.cx) * z / cam.fx;
    let plane = |a: f64, b: f64| {
        quad([DVec3::new(a, -100.0, z), DVec3::new(b, -100.0, z), DVec3::new(b, 100.0, z), DVec3::new(a, 100.0, z)])
    };
    let mut r = Renderer::new().unwrap();
    let (dark, bright) = (r.upload(&plane(-100.0, x0)).unwrap(), r.upload(&plane(x0, 100.0)).unwrap());
    let dark_mat = r.upload_material(&MaterialDesc::matte([0.1; 3], 0.5)).unwrap();
    let bright_mat = r.upload_material(&MaterialDesc::matte([1.0; 3], 0.5)).unwrap();
    let scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![
            DrawObject { mesh: &dark, world_from_model: Isometry3::IDENTITY, material: Some(&dark_mat), id: 1 },
            DrawObject { mesh: &bright, world_from_model: Isometry3::IDENTITY, material: Some(&bright_mat), id: 2 },
        ],
        lights: vec![],
        ambient: [0.5; 3],
        background: Background::Color([0.0; 3]),
    };
    // The edge profile along the middle row, 0 (dark) to 1 (bright).
    let mut profile = |f_number: f32, focus_mm: f32| {
        let sensor = SensorModel {
            srgb: false,
            bit_depth: 16,
            f_number,
            focus_mm,
            pixel_pitch_um: pitch_um as f32,
            ..SensorModel::default()
        };
        let f = r.render(&scene, &RenderOptions { sensor, ..RenderOptions::default() }).unwrap();
        assert!(f.depth_mm.iter().all(|&d| (d - z as f32).abs() < 1e-3), "depth stays exact");
        assert!((0..160).all(|x| f.ids[20 * 160 + x] == if x < 80 { 1 } else { 2 }), "ids stay exact");
        let img = f.color.to_luma16();
        let row: Vec<f64> = (0..160).map(|x| img.get_pixel(x, 20)[0] as f64).collect();
        let (lo, hi) = (row[5], row[154]);
        row.iter().map(|v| (v - lo) / (hi - lo)).collect::<Vec<f64>>()
    };
    // A disc of radius rho over an edge at u = 79.5: the bright fraction at pixel u.
    let disc_edge = |u: f64, rho: f64| {
        let x = ((u - 79.5) / rho).clamp(-1.0, 1.0);
        0.5 + (x * (1.0 - x * x).sqrt() + x.asin()) / std::f64::consts::PI
    };
    let fit = |row: &[f64]| {
        let err = |rho: f64| (60..100).map(|u| (row[u] - disc_edge(u as f64, rho)).powi(2)).sum::<f64>();
        (1..=160).map(|k| k as f64 * 0.05).min_by(|a, b| err(*a).total_cmp(&err(*b))).unwrap()
    };
    let f_mm = fx * pitch_um * 1e-3;
    let focus = 300.0;
    let expected = 0.5 * f_mm * f_mm / (n * (focus - f_mm)) * (z - focus).abs() / z / (pitch_um * 1e-3);
    assert!((3.5..5.0).contains(&expected), "test set-up: CoC radius {expected}");
    let defocused = fit(&profile(n as f32, focus as f32));
    let in_focus = fit(&profile(n as f32, z as f32));
    let sharp = fit(&profile(0.0, 0.0));
    assert!((defocused - expected).abs() < 0.15 * expected, "CoC radius {defocused} px, expected {expected}");
    assert!(in_focus < 1.0 && sharp < 1.0, "in focus {in_focus} px, pinhole {sharp} px");
}

/// A large mesh casts its shadow from a simplified copy: the shadow of a 120,000-triangle
/// sphere (drawn from its proxy) covers the same plate pixels as that of a 7,200-triangle
/// sphere drawn as it is, to within the pixels along the shadow's edge.
#[test]
fn large_meshes_cast_shadows_from_a_simplified_copy() {
    let mut r = Renderer::new().unwrap();
    let fine = r.upload(&Mesh::uv_sphere(12.0, 300, 201)).unwrap();
    let coarse = r.upload(&Mesh::uv_sphere(12.0, 60, 61)).unwrap();
    assert_eq!(fine.triangles(), 120_000);
    assert!(fine.shadow_triangles() < 20_000, "proxy of {} triangles", fine.shadow_triangles());
    assert_eq!(coarse.shadow_triangles(), coarse.triangles(), "small meshes cast their own shadow");
    let (f, _) = plate_shadow(&mut r, &fine, 20.0);
    let (c, _) = plate_shadow(&mut r, &coarse, 20.0);
    let in_f = f.iter().filter(|&&x| x).count();
    let differ = f.iter().zip(&c).filter(|(a, b)| a != b).count();
    assert!(in_f > 300, "{in_f} plate pixels in the sphere's shadow");
    assert!(differ * 20 < in_f, "{differ} of {in_f} shadow pixels differ");
}

/// Scenes with more objects than the renderer first made room for (its object and draw
/// tables grow): 24 tiles, each shaded and labelled with its own id, also on the next frame.
#[test]
fn many_objects_each_get_their_own_pixels() {
    let cam = Camera::pinhole(240, 160, 300.0, 300.0, 119.5, 79.5).unwrap();
    let mut r = Renderer::new().unwrap();
    let tile = r
        .upload(&quad([
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(10.0, 10.0, 0.0),
            DVec3::new(0.0, 10.0, 0.0),
        ]))
        .unwrap();
    let mats: Vec<GpuMaterial> =
        (0..3).map(|k| r.upload_material(&MaterialDesc::matte([0.2 + 0.3 * k as f32; 3], 0.5)).unwrap()).collect();
    let objects: Vec<DrawObject> = (0..24)
        .map(|k| DrawObject {
            mesh: &tile,
            world_from_model: Isometry3::from_translation(DVec3::new(
                -72.0 + 12.0 * (k % 12) as f64,
                -12.0 + 12.0 * (k / 12) as f64,
                300.0,
            )),
            material: Some(&mats[k % 3]),
            id: 1 + k as u32,
        })
        .collect();
    let scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects,
        lights: vec![],
        ambient: [1.0; 3],
        background: Background::Color([0.0; 3]),
    };
    for _ in 0..2 {
        let f = r.render(&scene, &RenderOptions::default()).unwrap();
        let img = f.color.to_luma8();
        for k in 0..24u32 {
            let px: Vec<usize> = (0..f.ids.len()).filter(|&i| f.ids[i] == k + 1).collect();
            assert!(px.len() > 50, "object {} has {} pixels", k + 1, px.len());
            // The tile's brightness follows its material (darkest, middle, brightest).
            let i = px[px.len() / 2];
            let v = img.get_pixel((i % 240) as u32, (i / 240) as u32)[0];
            let expect = [0.2f32, 0.5, 0.8][(k % 3) as usize];
            let dn = (expect.powf(1.0 / 2.2) * 255.0) as i32;
            assert!((v as i32 - dn).abs() < 25, "object {}: {v} DN, about {dn} expected", k + 1);
        }
    }
}

/// MSAA colour is the pixel's area coverage at both shading rates: a white square tilted in
/// its plane, lit by ambient light only, on black. Summed over the image the linear colour
/// is the square's area, and its centroid is the square's centre to 0.02 px: a half-rate
/// resolve that shifted edges by a quarter view pixel, or dropped coverage, fails.
#[test]
fn msaa_colour_is_area_coverage_at_both_shading_rates() {
    use photopose_render::sensor::SensorModel;
    let cam = Camera::pinhole(200, 160, 500.0, 520.0, 99.5, 79.5).unwrap();
    let (u0, v0, half_side, tilt) = (97.3f64, 81.6f64, 40.0f64, 0.35f64);
    let z = 500.0;
    let back = |u: f64, v: f64| DVec3::new((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z);
    let corner = |k: f64| {
        let a = tilt + k * std::f64::consts::FRAC_PI_2;
        back(u0 + half_side * a.cos() * std::f64::consts::SQRT_2, v0 + half_side * a.sin() * std::f64::consts::SQRT_2)
    };
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&quad([corner(0.0), corner(1.0), corner(2.0), corner(3.0)])).unwrap();
    let mat = r.upload_material(&MaterialDesc::matte([1.0; 3], 1.0)).unwrap();
    let scene = ambient_only(cam, &g, &mat, 0.8);
    let sensor = SensorModel { srgb: false, bit_depth: 16, ..SensorModel::default() };
    for sample_shading in [false, true] {
        let opts = RenderOptions { sample_shading, shadows: false, sensor, ..RenderOptions::default() };
        let f = r.render(&scene, &opts).unwrap();
        let img = f.color.to_rgb16();
        let (mut area, mut su, mut sv, mut partial) = (0.0, 0.0, 0.0, 0);
        for (x, y, p) in img.enumerate_pixels() {
            let c = p[0] as f64 / 65535.0 / 0.8;
            area += c;
            su += c * x as f64;
            sv += c * y as f64;
            partial += (c > 0.05 && c < 0.95) as usize;
        }
        let expect = 4.0 * half_side * half_side;
        let what = if sample_shading { "sample shading" } else { "block shading" };
        assert!((area - expect).abs() < 0.003 * expect, "{what}: area {area:.1} px, {expect:.1} expected");
        let (cu, cv) = (su / area, sv / area);
        assert!((cu - u0).abs() < 0.02 && (cv - v0).abs() < 0.02, "{what}: centroid ({cu:.3}, {cv:.3})");
        // Anti-aliased: the edges (4 x 80 px long) have partly covered pixels.
        assert!(partial > 300, "{what}: {partial} partly covered pixels");
    }
}

/// A colour background is the same at both shading rates (block rate writes it as the
/// packed clear value of its shading samples), and a part in front of it keeps its edges.
#[test]
fn colour_background_at_both_shading_rates() {
    let cam = Camera::pinhole(160, 120, 300.0, 300.0, 79.5, 59.5).unwrap();
    let (mut r, g, mat) = ti64_part(&nist());
    let pose = Isometry3::new(EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 500.0));
    let mut scene = one_object(cam, &g, &mat, pose, 1.2e6);
    scene.background = Background::Color([0.2, 0.5, 0.8]);
    let frames: Vec<Frame> = [false, true]
        .map(|sample_shading| r.render(&scene, &RenderOptions { sample_shading, ..RenderOptions::default() }).unwrap())
        .into();
    let (a, b) = (frames[0].color.to_rgb8(), frames[1].color.to_rgb8());
    // sRGB of linear 0.2, 0.5, 0.8.
    let want = [124, 188, 231];
    let bg: Vec<usize> = (0..frames[0].ids.len()).filter(|&i| frames[0].ids[i] == 0).collect();
    assert!(bg.len() > 5000 && bg.len() < 160 * 120 - 1000, "{} background pixels", bg.len());
    let far = |i: usize| {
        let (x, y) = ((i % 160) as i64, (i / 160) as i64);
        (-2..=2).all(|dy| {
            (-2..=2).all(|dx| {
                let (u, v) = (x + dx, y + dy);
                !(0..160).contains(&u) || !(0..120).contains(&v) || frames[0].ids[(v * 160 + u) as usize] == 0
            })
        })
    };
    for &i in bg.iter().filter(|&&i| far(i)) {
        let (x, y) = ((i % 160) as u32, (i / 160) as u32);
        for (img, what) in [(&a, "block"), (&b, "sample")] {
            let p = img.get_pixel(x, y).0;
            assert!(p.iter().zip(want).all(|(v, w)| (*v as i32 - w).abs() <= 1), "{what} shading ({x}, {y}): {p:?}");
        }
    }
}

/// The optical blur adds sigma^2 to the variance of a sharp edge's line spread, along x and
/// along y (one runs as a pass, the other in the post pass), also below a pixel (where a
/// Gaussian sampled at integer pixels would add much less) and through a distorting lens
/// (the blur runs in output pixels).
#[test]
fn optical_blur_adds_its_variance_to_the_line_spread() {
    use photopose_render::camera::Distortion;
    use photopose_render::sensor::SensorModel;
    let pinhole = Camera::pinhole(120, 120, 200.0, 200.0, 59.5, 59.5).unwrap();
    let distorted = Camera { distortion: Distortion::brown_conrady(-0.2, 0.05, 0.0, 0.0, 0.0), ..pinhole };
    // The half-planes u > 60.3 (a vertical edge) and v > 60.3 (a horizontal one).
    let mut r = Renderer::new().unwrap();
    let meshes = [0, 1].map(|axis| r.upload(&half_plane(&pinhole, axis, 60.3, 300.0)).unwrap());
    let mat = r.upload_material(&MaterialDesc::matte([1.0; 3], 0.5)).unwrap();
    for cam in [pinhole, distorted] {
        for (axis, g) in meshes.iter().enumerate() {
            let scene = ambient_only(cam, g, &mat, 0.5);
            // Variance (px^2) of the derivative of the profile across the edge.
            let mut spread = |sigma: f32| {
                let sensor = SensorModel { srgb: false, bit_depth: 16, blur_sigma: sigma, ..SensorModel::default() };
                let f = r.render(&scene, &RenderOptions { sensor, ..RenderOptions::default() }).unwrap();
                let img = f.color.to_luma16();
                let at = |i: u32| if axis == 0 { img.get_pixel(i, 60)[0] } else { img.get_pixel(60, i)[0] };
                let profile: Vec<f64> = (40..80).map(|i| at(i) as f64).collect();
                let d: Vec<f64> = profile.windows(2).map(|w| w[1] - w[0]).collect();
                let m0: f64 = d.iter().sum();
                let m1 = d.iter().enumerate().map(|(i, v)| i as f64 * v).sum::<f64>() / m0;
                d.iter().enumerate().map(|(i, v)| (i as f64 - m1).powi(2) * v).sum::<f64>() / m0
            };
            let sharp = spread(0.0);
            for sigma in [0.4f32, 1.5] {
                let added = spread(sigma) - sharp;
                let want = (sigma * sigma) as f64;
                assert!(
                    (added - want).abs() < 0.08 * want + 0.01,
                    "distortion {:?}, axis {axis}: sigma {sigma}: variance added {added:.3} px^2, {want:.3} expected",
                    cam.distortion.coeffs()
                );
            }
        }
    }
}

/// With a colour background the block passes (classify, shade, resolve) run only over the
/// rectangle of the view the objects can reach. The rectangle changes nothing: the NIST
/// artefact cut by the image edge, through the real strongly distorting lens, renders the
/// same alone as with two small tiles in opposite corners that stretch the rectangle over
/// the whole view (everything but the tiles' own neighbourhood is identical), and again alone
/// after that. A rectangle that missed part of the artefact would leave its blocks unshaded
/// (background) alone.
#[test]
fn block_passes_over_the_objects_rectangle_change_nothing() {
    let cam = load_camera(&data("calib/left_intrinsics.yml")).unwrap().scaled(320, 240).unwrap();
    let mut r = Renderer::new().unwrap();
    let g = r.upload(&nist()).unwrap();
    let tile = r
        .upload(&quad([DVec3::ZERO, DVec3::new(8.0, 0.0, 0.0), DVec3::new(8.0, 8.0, 0.0), DVec3::new(0.0, 8.0, 0.0)]))
        .unwrap();
    let mat = r.upload_material(&MaterialDesc::ti64()).unwrap();
    let pose = Isometry3::new(EulerAngles::from_degrees(10.0, -150.0, 30.0).to_quat(), DVec3::new(240.0, 20.0, 420.0));
    let mut alone = one_object(cam, &g, &mat, pose, 1.2e6);
    alone.background = Background::Color([0.1, 0.2, 0.3]);
    let mut tiles = alone.clone();
    // Inside the image near two opposite corners (the view reaches beyond them).
    for (k, uv) in [DVec2::new(12.0, 10.0), DVec2::new(300.0, 226.0)].into_iter().enumerate() {
        let n = cam.undistort(uv).unwrap();
        let p = DVec3::new(n.x, n.y, 1.0) * 400.0;
        tiles.objects.push(DrawObject {
            mesh: &tile,
            world_from_model: Isometry3::from_translation(p),
            material: Some(&mat),
            id: 2 + k as u32,
        });
    }
    let opts = RenderOptions { shadows: false, ..RenderOptions::default() };
    let (a, b) = (r.render(&alone, &opts).unwrap(), r.render(&tiles, &opts).unwrap());
    // Nothing of the larger rectangle's frame stays behind in the targets.
    let again = r.render(&alone, &opts).unwrap();
    assert!(again.color.as_bytes() == a.color.as_bytes() && again.ids == a.ids, "the same frame again");
    let (w, h) = (cam.width as i64, cam.height as i64);
    let part: Vec<usize> = (0..a.ids.len()).filter(|&i| a.ids[i] == 1).collect();
    assert!(part.len() > 1500, "{} artefact pixels", part.len());
    assert!(part.iter().any(|&i| i as i64 % w == w - 1), "the artefact reaches the image edge");
    for k in [2, 3] {
        assert!(b.ids.iter().filter(|&&id| id == k).count() > 10, "tile {k} is drawn");
    }
    let near_tile = |i: usize| {
        let (x, y) = (i as i64 % w, i as i64 / w);
        (-4..=4).any(|dy| {
            (-4..=4).any(|dx| {
                let (u, v) = (x + dx, y + dy);
                (0..w).contains(&u) && (0..h).contains(&v) && b.ids[(v * w + u) as usize] >= 2
            })
        })
    };
    let (ca, cb) = (a.color.to_rgb8(), b.color.to_rgb8());
    let mut compared = 0;
    for i in (0..a.ids.len()).filter(|&i| !near_tile(i)) {
        let (x, y) = ((i as i64 % w) as u32, (i as i64 / w) as u32);
        assert_eq!(ca.get_pixel(x, y), cb.get_pixel(x, y), "colour at ({x}, {y})");
        assert_eq!(a.ids[i], b.ids[i], "id at ({x}, {y})");
        assert_eq!(a.depth_mm[i].to_bits(), b.depth_mm[i].to_bits(), "depth at ({x}, {y})");
        compared += 1;
    }
    assert!(compared > 320 * 240 - 800, "{compared} pixels compared");
}

/// Depth on a real CAD part through the real strongly distorting lens: at the NIST
/// artefact's pixels away from its silhouette, the depth read back equals the ray-cast depth
/// of the mesh along each pixel's ray to 0.01 mm (median error under 0.001 mm), but where the
/// pixel's ray and its nearest view sample see different faces across an edge or step (5%
/// of the pixels here: the depth comes from the nearest sample's tangent plane).
#[test]
fn nist_depth_equals_ray_cast_through_strong_distortion() {
    let cam = load_camera(&data("calib/left_intrinsics.yml")).unwrap().scaled(320, 240).unwrap();
    let mesh = nist();
    let (mut r, g, mat) = ti64_part(&mesh);
    let pose = Isometry3::new(EulerAngles::from_degrees(10.0, -150.0, 30.0).to_quat(), DVec3::new(-30.0, 20.0, 250.0));
    let f = r.render(&one_object(cam, &g, &mat, pose, 1.2e6), &RenderOptions::default()).unwrap();
    let w = cam.width as usize;
    let interior = |i: usize| {
        let (x, y) = (i % w, i / w);
        x > 0
            && y > 0
            && x + 1 < w
            && y + 1 < cam.height as usize
            && (0..9).all(|k| f.ids[(y + k / 3 - 1) * w + x + k % 3 - 1] == 1)
    };
    let (mut n, mut within, mut errors) = (0, 0, Vec::new());
    for i in (0..f.ids.len()).filter(|&i| i % 2 == 0 && interior(i)) {
        let ray = cam.undistort(DVec2::new((i % w) as f64, (i / w) as f64)).unwrap();
        let dir = DVec3::new(ray.x, ray.y, 1.0);
        let Some((t, ..)) = ray_cast(&mesh, &pose, dir) else { continue };
        let err = (f.depth_mm[i] as f64 - t * dir.z).abs();
        n += 1;
        within += (err < 0.01) as usize;
        errors.push(err);
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!("{within} of {n} within 0.01 mm, median {median:.2e}, p99 {:.3}", errors[errors.len() * 99 / 100]);
    assert!(n > 2000, "{n} interior pixels");
    assert!(within * 100 >= n * 94, "{within} of {n} within 0.01 mm");
    assert!(median < 1e-3, "median error {median} mm");
}

/// The G-buffer keeps 10 bits of draw slot: 1,023 objects in one frame each keep their own
/// id (slots that spilled into the packed normal bits would mix ids up), and a 1,024th is
/// refused with an error that says the limit.
#[test]
fn a_thousand_objects_keep_their_ids_and_more_are_refused() {
    let cam = Camera::pinhole(330, 310, 300.0, 300.0, 164.5, 154.5).unwrap();
    let mut r = Renderer::new().unwrap();
    // 8 x 8 px at 300 mm; one tile per 10 x 10 px cell of a 33 x 31 grid.
    let s = 8.0;
    let tile = r
        .upload(&quad([DVec3::ZERO, DVec3::new(s, 0.0, 0.0), DVec3::new(s, s, 0.0), DVec3::new(0.0, s, 0.0)]))
        .unwrap();
    let mat = r.upload_material(&MaterialDesc::matte([0.5; 3], 0.5)).unwrap();
    let cell = |k: usize| (k % 33, k / 33);
    let mut objects: Vec<DrawObject> = (0..1023)
        .map(|k| {
            let (i, j) = cell(k);
            DrawObject {
                mesh: &tile,
                world_from_model: Isometry3::from_translation(DVec3::new(
                    (i as f64 * 10.0 + 1.0 - 165.0) + 0.5,
                    (j as f64 * 10.0 + 1.0 - 155.0) + 0.5,
                    300.0,
                )),
                material: Some(&mat),
                id: 1 + k as u32,
            }
        })
        .collect();
    let mut scene = Scene {
        camera: cam,
        cam_from_world: Isometry3::IDENTITY,
        objects: objects.clone(),
        lights: vec![],
        ambient: [1.0; 3],
        background: Background::Color([0.0; 3]),
    };
    let f = r.render(&scene, &RenderOptions::default()).unwrap();
    for k in 0..1023usize {
        let (i, j) = cell(k);
        // The cell's centre pixel is the tile's.
        let (u, v) = (i * 10 + 5, j * 10 + 5);
        assert_eq!(f.ids[v * 330 + u], 1 + k as u32, "object {} at ({u}, {v})", 1 + k);
    }
    objects.push(DrawObject { id: 1024, ..objects[0] });
    scene.objects = objects;
    let Err(err) = r.render(&scene, &RenderOptions::default()) else { panic!("1,024 draws rendered") };
    let err = err.to_string();
    assert!(err.contains("1024 draws") && err.contains("at most 1023"), "{err}");
}

/// How far (px, the largest of three places in the view where the sphere's image has a
/// radius of about 60 px) an 8 mm sphere's rendered silhouette puts its centroid from the
/// area centroid of its exact silhouette (the rim circle projected through `cam`'s lens
/// model). `.mask`: the centroid of the object-id mask; `.colour`: that of the linear
/// colour (a white sphere lit by ambient light only, on black), the anti-aliased silhouette
/// the refiner reads; `.point`: that of the exact point-sampled mask (each pixel labelled
/// by whether the ray through its centre meets the sphere), the best a mask can do; and
/// `.mask_from_point`: the mask's centroid from the exact point-sampled mask's.
struct CentroidErrors {
    mask: f64,
    colour: f64,
    point: f64,
    mask_from_point: f64,
    /// The colour silhouette's area over the exact silhouette's, minus 1 (largest magnitude).
    colour_area: f64,
}

fn sphere_centroid_errors(cam: Camera) -> CentroidErrors {
    use photopose_render::sensor::SensorModel;
    let r = 4.0;
    let mesh = Mesh::uv_sphere(r as f32, 256, 128);
    let mut renderer = Renderer::new().unwrap();
    let g = renderer.upload(&mesh).unwrap();
    let mat = renderer.upload_material(&MaterialDesc::matte([1.0; 3], 1.0)).unwrap();
    let ambient = 0.8;
    let sensor = SensorModel { srgb: false, bit_depth: 16, ..SensorModel::default() };
    let opts = RenderOptions { shadows: false, sensor, ..RenderOptions::default() };
    let d = r * cam.fx / 60.0;
    let mut worst = CentroidErrors { mask: 0.0, colour: 0.0, point: 0.0, mask_from_point: 0.0, colour_area: 0.0 };
    // Off the principal point by fractions of the half-width and half-height.
    for (fx, fy) in [(0.0, 0.0), (0.55, -0.45), (-0.7, 0.6)] {
        let (nx, ny) = (fx * cam.cx / cam.fx, fy * cam.cy / cam.fy);
        let c = DVec3::new(nx * d, ny * d, d);
        let mut scene = ambient_only_at(cam, &g, &mat, c);
        scene.ambient = [ambient; 3];
        let f = renderer.render(&scene, &opts).unwrap();
        let w = cam.width as usize;
        let img = f.color.to_rgb16();
        // The rim: where the tangent cone from the camera touches the sphere.
        let dist = c.length();
        let axis = c / dist;
        let centre = c - axis * (r * r / dist);
        let rho = r * (1.0 - r * r / (dist * dist)).sqrt();
        let u = axis.cross(DVec3::X).normalize();
        let v = axis.cross(u);
        let pts: Vec<DVec2> = (0..8192)
            .map(|k| {
                let a = k as f64 / 8192.0 * std::f64::consts::TAU;
                cam.project(centre + (u * a.cos() + v * a.sin()) * rho).unwrap()
            })
            .collect();
        let (mut area, mut cx) = (0.0, DVec2::ZERO);
        for k in 0..pts.len() {
            let (p, q) = (pts[k], pts[(k + 1) % pts.len()]);
            let cr = p.perp_dot(q);
            area += cr;
            cx += (p + q) * cr;
        }
        let exact = cx / (3.0 * area);
        // The rim's box, with a margin: the mask, the colour and the point-sampled mask are
        // zero outside it (the point-sampled one need not undistort the whole image).
        let lo = pts.iter().fold(DVec2::splat(f64::INFINITY), |a, p| a.min(*p)).floor() - DVec2::splat(3.0);
        let hi = pts.iter().fold(DVec2::splat(f64::NEG_INFINITY), |a, p| a.max(*p)).ceil() + DVec2::splat(3.0);
        let (mut mask, mut n) = (DVec2::ZERO, 0.0);
        let (mut point, mut np) = (DVec2::ZERO, 0.0);
        let (mut colour, mut coverage) = (DVec2::ZERO, 0.0);
        for (k, id) in f.ids.iter().enumerate() {
            let px = DVec2::new((k % w) as f64, (k / w) as f64);
            if *id == 1 {
                mask += px;
                n += 1.0;
            }
            let a = img.get_pixel(px.x as u32, px.y as u32)[0] as f64 / 65535.0 / ambient as f64;
            colour += px * a;
            coverage += a;
            let inside_box = px.cmpge(lo).all() && px.cmple(hi).all();
            if let Some(ray) = inside_box.then(|| cam.pixel_ray(px).ok()).flatten()
                && (c - ray * c.dot(ray)).length_squared() < r * r
            {
                point += px;
                np += 1.0;
            }
        }
        assert!(n > 100.0, "the sphere at {c} is not in the view");
        let (mask, point, colour) = (mask / n, point / np, colour / coverage);
        let rel = coverage / (0.5 * area) - 1.0;
        if rel.abs() > worst.colour_area.abs() {
            worst.colour_area = rel;
        }
        worst.mask = worst.mask.max((mask - exact).length());
        worst.colour = worst.colour.max((colour - exact).length());
        worst.point = worst.point.max((point - exact).length());
        worst.mask_from_point = worst.mask_from_point.max((mask - point).length());
    }
    worst
}

fn ambient_only_at<'a>(camera: Camera, mesh: &'a GpuMesh, mat: &'a GpuMaterial, at: DVec3) -> Scene<'a> {
    Scene {
        objects: vec![DrawObject {
            mesh,
            world_from_model: Isometry3::from_translation(at),
            material: Some(mat),
            id: 1,
        }],
        ..ambient_only(camera, mesh, mat, 1.0)
    }
}

/// Silhouettes through a distorting lens are as sub-pixel exact as pinhole ones, through
/// the rig's 5 MP 16 mm lens, a rational 8-coefficient lens and the strongly distorting VGA
/// calibration, and through the same cameras without distortion. The anti-aliased colour
/// silhouette's centroid is within 0.03 px of the exact silhouette's, and its area within
/// 0.2 % (shifting the resolve's lookup by a twentieth of a block fails it). A mask, one label per
/// pixel, cannot be: even the exact point-sampled mask is up to about 0.04 px off the area
/// centroid, so the mask is held to 0.06 px of it and 0.06 px of the point-sampled mask's
/// (rounding the label lookup to the nearest view texel put it 0.31, 0.10 and 0.10 px off).
#[test]
fn silhouette_centroids_are_sub_pixel_exact_through_distortion() {
    use photopose_render::{Distortion, DistortionModel};
    let rig = Camera::new(
        2592,
        1944,
        7272.7,
        7272.7,
        1295.5,
        971.5,
        Distortion::new(DistortionModel::BrownConrady, &[-0.08, 0.12, 0.0002, -0.0001, 0.0]).unwrap(),
    )
    .unwrap();
    let rational = Camera::new(
        1280,
        960,
        900.0,
        905.0,
        645.2,
        478.9,
        Distortion::new(DistortionModel::Rational, &[0.35, -0.12, 0.0008, -0.0005, 0.02, 0.45, -0.06, 0.01]).unwrap(),
    )
    .unwrap();
    let vga = load_camera(&data("calib/left_intrinsics.yml")).unwrap();
    for (name, cam) in [("rig 5 MP", rig), ("rational", rational), ("VGA strong", vga)] {
        let pinhole = Camera { distortion: Default::default(), ..cam };
        for (what, cam) in [(name.to_string(), cam), (format!("{name}, pinhole"), pinhole)] {
            let e = sphere_centroid_errors(cam);
            eprintln!(
                "{what}: centroid error: colour {:.4} px, mask {:.4} px (exact point-sampled mask {:.4} px; mask from it {:.4} px); colour area {:+.5}",
                e.colour, e.mask, e.point, e.mask_from_point, e.colour_area
            );
            assert!(e.colour < 0.03, "{what}: the colour silhouette's centroid is {:.4} px off", e.colour);
            // An area 0.2 % off is the rim grown or shrunk by 0.06 px on this 60 px sphere.
            assert!(e.colour_area.abs() < 0.002, "{what}: the colour silhouette's area is {:+.5} off", e.colour_area);
            assert!(e.mask < 0.06 && e.mask_from_point < 0.06, "{what}: the mask's centroid is {:.4} px off", e.mask);
        }
    }
}
