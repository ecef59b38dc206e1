//! Time the stages of a distorted render (a development probe).
use glam::DVec3;
use photopose_render::camera::load_camera;
use photopose_render::gpu::{Background, DrawObject, Light, MaterialDesc, RenderOptions, Renderer, Scene};
use photopose_render::lens::UndistortedView;
use photopose_render::mesh::{LoadOptions, Origin, load_mesh};
use photopose_render::pose::{EulerAngles, Isometry3};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let cam = if args[2] == "pinhole" {
        photopose_render::Camera::pinhole(640, 480, 1400.0, 1380.0, 331.7, 228.2)?
    } else {
        load_camera(args[2].as_ref())?
    };
    let e: Vec<f64> = args[3..9].iter().map(|s| s.parse().unwrap()).collect();
    let t = Instant::now();
    let v = UndistortedView::plan(&cam, 2.0, 8192)?;
    println!("plan {:?} {}x{}", t.elapsed(), v.camera.width, v.camera.height);
    let t = Instant::now();
    let tab = v.remap_table(&cam);
    println!("table {:?} {}", t.elapsed(), tab.len());
    let (mut mesh, _) = load_mesh(args[1].as_ref(), &LoadOptions::default())?;
    mesh.recentre(Origin::BboxCentre)?;
    let mut r = Renderer::new()?;
    let g = r.upload(&mesh)?;
    let mat = r.upload_material(&MaterialDesc::ti64())?;
    for shadows in [false, true] {
        for i in 0..3 {
            let scene = Scene {
                camera: cam,
                cam_from_world: Isometry3::IDENTITY,
                objects: if std::env::var("EMPTY").is_ok() {
                    vec![]
                } else {
                    vec![DrawObject {
                        mesh: &g,
                        world_from_model: Isometry3::new(
                            EulerAngles::from_degrees(e[0], e[1], e[2]).to_quat(),
                            DVec3::new(e[3], e[4], e[5]),
                        ),
                        material: Some(&mat),
                        id: 1,
                    }]
                },
                lights: Light::ring(
                    &Isometry3::IDENTITY,
                    std::env::var("LIGHTS").map(|s| s.parse().unwrap()).unwrap_or(8),
                    40.0,
                    0.0,
                    [1.2e6; 3],
                ),
                ambient: [0.02; 3],
                background: Background::Color([0.0; 3]),
            };
            let t = Instant::now();
            let msaa: u32 = std::env::var("MSAA").map(|s| s.parse().unwrap()).unwrap_or(4);
            let f = r.render(&scene, &RenderOptions { shadows, msaa, ..Default::default() })?;
            println!("render shadows={shadows} {i}: {:?}", t.elapsed());
            if i == 2 {
                f.color.save(format!("/tmp/probe_{shadows}.png"))?;
            }
        }
    }
    Ok(())
}
