//! The bench scene, shared by `benches/render.rs` and `examples/frame_profile.rs`: a closed,
//! bumpy 100,000-triangle part at 400 mm, drawn "full" (Ti-64 PBR with triplanar surface
//! maps, 8-lamp ring light plus a shadow-casting key light, MSAA 4x, strong Brown-Conrady
//! distortion, sensor noise and vignetting) and "bare" (the same mesh UV-textured, one
//! light, pinhole, no MSAA, no shadow, ideal sensor).
#![allow(dead_code)]
use std::sync::Arc;

use glam::DVec3;
use photopose_render::camera::{Camera, Distortion};
use photopose_render::gpu::{
    Background, DrawObject, GpuMaterial, GpuMesh, Light, RenderOptions, Scene, SurfaceLayer, SurfaceMaps,
};
use photopose_render::mesh::{Material, Mesh};
use photopose_render::pose::{EulerAngles, Isometry3};
use photopose_render::sensor::SensorModel;

/// A closed bumpy sphere of radius ~50 mm with exactly `2 * slices * (stacks - 1)` triangles,
/// UV-textured.
pub fn bumpy_sphere(slices: u32, stacks: u32) -> Mesh {
    let mut m = Mesh::uv_sphere(1.0, slices, stacks);
    for p in &mut m.positions {
        let (th, ph) = (p.z.clamp(-1.0, 1.0).acos(), p.y.atan2(p.x));
        *p *= 50.0 + 1.5 * (7.0 * th).sin() * (9.0 * ph).cos();
    }
    let tex = image::RgbaImage::from_fn(256, 256, |x, y| image::Rgba([(x ^ y) as u8, 128, 200, 255]));
    m.materials = vec![Material { base_color_texture: Some(Arc::new(tex)), ..Material::default() }];
    m
}

pub fn maps() -> SurfaceMaps {
    let n = 256;
    let h = |x: u32, y: u32| ((x as f32 * 0.31).sin() * (y as f32 * 0.17).cos() * 0.5 + 0.5) * 255.0;
    let layer = SurfaceLayer {
        albedo: image::RgbaImage::from_fn(n, n, |x, y| {
            let v = (200.0 + h(x, y) * 0.2) as u8;
            image::Rgba([v, v, v, 255])
        }),
        roughness: image::GrayImage::from_fn(n, n, |x, y| image::Luma([(150.0 + h(y, x) * 0.4) as u8])),
        normal: image::RgbaImage::from_fn(n, n, |x, y| {
            image::Rgba([(128.0 + (h(x, y) - 128.0) * 0.2) as u8, 128, 250, 255])
        }),
    };
    SurfaceMaps { layers: vec![layer.clone(), layer.clone(), layer], mm_per_texel: 0.02, normal_strength: 1.0 }
}

/// The full and bare scenes at one resolution (focal length scaled with the width).
pub struct Scenes<'a> {
    pub full: Scene<'a>,
    pub full_opts: RenderOptions,
    pub bare: Scene<'a>,
}

impl<'a> Scenes<'a> {
    pub fn new(w: u32, h: u32, mesh: &'a GpuMesh, material: &'a GpuMaterial) -> Self {
        let pose = Isometry3::new(EulerAngles::from_degrees(20.0, -130.0, 10.0).to_quat(), DVec3::new(0.0, 0.0, 400.0));
        let f = 1400.0 * w as f64 / 640.0;
        let pinhole = Camera::pinhole(w, h, f, f, (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0).unwrap();
        let distorted =
            Camera { distortion: Distortion::brown_conrady(-0.266, -0.0386, 0.00178, -0.00028, 0.238), ..pinhole };
        let mut lights = vec![Light::Point { position: DVec3::new(-200.0, -150.0, 100.0), intensity: [3.0e5; 3] }];
        lights.extend(Light::ring(&Isometry3::IDENTITY, 8, 40.0, 0.0, [1.2e6; 3]));
        let full = Scene {
            camera: distorted,
            cam_from_world: Isometry3::IDENTITY,
            objects: vec![DrawObject { mesh, world_from_model: pose, material: Some(material), id: 1 }],
            lights,
            ambient: [0.02; 3],
            background: Background::Color([0.01; 3]),
        };
        let full_opts = RenderOptions {
            sensor: SensorModel { noise: true, vignetting: 0.5, seed: 1, ..SensorModel::default() },
            ..RenderOptions::default()
        };
        let bare = Scene {
            camera: pinhole,
            objects: vec![DrawObject { mesh, world_from_model: pose, material: None, id: 1 }],
            lights: vec![Light::Point { position: DVec3::ZERO, intensity: [1.2e6; 3] }],
            ..full.clone()
        };
        Self { full, full_opts, bare }
    }
}
