//! Render a mesh as Ti-64 under an 8-lamp ring light and save the picture.
//!
//! cargo run --release -p photopose-render --example ring_light -- MESH OUT.png [INTENSITY]
use glam::DVec3;
use photopose_render::Camera;
use photopose_render::gpu::{Background, DrawObject, Light, MaterialDesc, RenderOptions, Renderer, Scene};
use photopose_render::mesh::{LoadOptions, Origin, load_mesh};
use photopose_render::pose::{EulerAngles, Isometry3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (mesh_path, out) = (args.get(1).ok_or("MESH")?, args.get(2).ok_or("OUT.png")?);
    let intensity: f32 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1.2e6);
    let (mut mesh, _) = load_mesh(mesh_path.as_ref(), &LoadOptions::default())?;
    mesh.recentre(Origin::BboxCentre)?;
    let mut r = Renderer::new()?;
    let g = r.upload(&mesh)?;
    let mat = r.upload_material(&MaterialDesc::ti64())?;
    let scene = Scene {
        camera: Camera::pinhole(640, 480, 1400.0, 1400.0, 319.5, 239.5)?,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![DrawObject {
            mesh: &g,
            world_from_model: Isometry3::new(
                EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(),
                DVec3::new(0.0, 0.0, 400.0),
            ),
            material: Some(&mat),
            id: 1,
        }],
        lights: Light::ring(&Isometry3::IDENTITY, 8, 40.0, 0.0, [intensity; 3]),
        ambient: [0.02; 3],
        background: Background::Color([0.0; 3]),
    };
    r.render(&scene, &RenderOptions::default())?.color.save(out)?;
    Ok(())
}
