//! Render a mesh as Ti-64 under an 8-lamp ring light and save the picture.
//!
//! cargo run -p photopose-render --example ring_light -- MESH OUT.png [INTENSITY]
use glam::DVec3;
use photopose_render::Camera;
use photopose_render::gpu::{DrawObject, Lighting, PbrMaterial, PointLight, Renderer};
use photopose_render::mesh::{LoadOptions, Origin, load_mesh};
use photopose_render::pose::{EulerAngles, Isometry3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (mesh_path, out) = (args.get(1).ok_or("MESH")?, args.get(2).ok_or("OUT.png")?);
    let intensity: f32 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(4.0e5);
    let (mut mesh, _) = load_mesh(mesh_path.as_ref(), &LoadOptions::default())?;
    mesh.recentre(Origin::BboxCentre)?;
    let cam = Camera::pinhole(640, 480, 1400.0, 1400.0, 319.5, 239.5)?;
    let cam_from_model = Isometry3::new(EulerAngles::from_degrees(0.0, -140.0, 20.0).to_quat(), DVec3::new(0.0, 0.0, 400.0));
    let mut r = Renderer::new()?;
    let g = r.upload(&mesh);
    let lighting = Lighting { lights: PointLight::ring(8, 40.0, 0.0, [intensity; 3]), ambient: [0.02; 3], background: [0.0; 3] };
    let f = r.render(&cam, &[DrawObject { mesh: &g, cam_from_model, material: PbrMaterial::TI64, id: 1 }], &lighting)?;
    image::RgbaImage::from_raw(f.width, f.height, f.color).ok_or("size")?.save(out)?;
    Ok(())
}
