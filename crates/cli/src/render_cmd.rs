//! `photopose render`: one frame of a mesh seen by a calibrated camera.

use std::path::PathBuf;

use anyhow::{Context, bail};
use photopose_render::camera::load_camera;
use photopose_render::gpu::{Background, DrawObject, Light, MaterialDesc, RenderOptions, Renderer, Scene, SurfaceMaps};
use photopose_render::mesh::{LoadOptions, Origin, Units, load_mesh};
use photopose_render::output;
use photopose_render::pose::Isometry3;
use photopose_render::sensor::SensorModel;

/// Arguments of `photopose render`.
#[derive(clap::Args)]
#[command(after_help = "\
The pose is cam_from_model (model millimetres to the OpenCV camera frame: x right, y down,
z forward), as a JSON file or inline JSON: {\"R\": [9 values, row-major], \"t\": [x, y, z]}
or OpenCV's {\"rvec\": [rx, ry, rz], \"tvec\": [x, y, z]} (Rodrigues vector in radians, mm).

Example:
  photopose render --mesh part.stl --camera calib.yml \\
    --pose '{\"rvec\": [2.6, 0, 0], \"tvec\": [0, 0, 400]}' \\
    --out img.png --depth depth.exr --mask mask.png")]
pub struct Args {
    /// The mesh (.stl, .obj, .ply, .gltf, .glb).
    #[arg(long)]
    mesh: PathBuf,
    /// The unit the mesh is drawn in (mm, cm, m, in); default mm, or m for glTF.
    #[arg(long)]
    units: Option<Units>,
    /// Move the model origin before posing: as drawn, the bounding-box centre, or the centre
    /// of mass.
    #[arg(long, value_enum, default_value_t = OriginArg::File)]
    origin: OriginArg,
    /// Calibration file (any format `photopose camera info` reads).
    #[arg(long)]
    camera: PathBuf,
    /// cam_from_model: JSON file or inline JSON (see below).
    #[arg(long)]
    pose: String,
    /// Colour image (PNG).
    #[arg(long)]
    out: PathBuf,
    /// Depth in mm: .exr (f32) or .png (BOP 16-bit, with --depth-scale).
    #[arg(long)]
    depth: Option<PathBuf>,
    /// BOP depth scale for a .png depth: mm per unit.
    #[arg(long, default_value_t = 0.1)]
    depth_scale: f64,
    /// Visible mask (PNG, 255 inside).
    #[arg(long)]
    mask: Option<PathBuf>,
    /// Full-silhouette mask ignoring occlusion (PNG), as BOP's `mask`.
    #[arg(long)]
    mask_full: Option<PathBuf>,
    /// Camera-frame normals (EXR).
    #[arg(long)]
    normals: Option<PathBuf>,
    /// Material: as-built Ti-6Al-4V, or matte grey plastic.
    #[arg(long, value_enum, default_value_t = MaterialArg::Ti64)]
    material: MaterialArg,
    /// Surface maps folder (from `photopose texture synth`), applied by triplanar
    /// projection at their physical size; replaces --material with a textured metal.
    #[arg(long)]
    maps: Option<PathBuf>,
    /// Lamps of the ring light around the lens (1 to 32).
    #[arg(long, default_value_t = 8, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=photopose_io::limits::MAX_LIGHTS))]
    ring: usize,
    /// Ring-light radius, mm.
    #[arg(long, default_value_t = 40.0)]
    ring_radius: f64,
    /// Total ring-light intensity (default: scaled to the part's distance).
    #[arg(long)]
    intensity: Option<f32>,
    /// Anti-aliasing samples per pixel for colour (1 or 4: 2 x 2 samples, shaded once per
    /// pixel and surface unless --sample-shading).
    #[arg(long, default_value_t = 4)]
    msaa: u32,
    /// With --msaa 4, shade every sample (supersampling: keeps sub-pixel grooves and creases,
    /// about 1.3x the frame time).
    #[arg(long)]
    sample_shading: bool,
    /// Turn off the shadow map.
    #[arg(long)]
    no_shadows: bool,
    /// Every ring lamp casts a shadow too, as a path tracer draws them (a shadow pass per
    /// lamp).
    #[arg(long)]
    ring_shadows: bool,
    /// Add shot and read noise.
    #[arg(long)]
    noise: bool,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// Natural vignetting strength 0..1.
    #[arg(long, default_value_t = 0.0)]
    vignetting: f32,
    /// Optical blur: Gaussian sigma in pixels (0: sharp).
    #[arg(long, default_value_t = 0.0)]
    blur: f32,
    /// Thin-lens defocus: the lens's f-number (0: everything sharp).
    #[arg(long, default_value_t = 0.0)]
    f_number: f32,
    /// Distance in focus, mm along the optical axis (default: the part's distance).
    #[arg(long)]
    focus: Option<f32>,
    /// Pixel pitch of the sensor, µm (gives the focal length in mm for the defocus).
    #[arg(long, default_value_t = 3.45)]
    pixel_pitch: f32,
    /// Bits per channel of the colour image (8 or 16).
    #[arg(long, default_value_t = 8)]
    bit_depth: u8,
    /// Monochrome sensor.
    #[arg(long)]
    grey: bool,
    /// Background colour, linear RGB "r,g,b".
    #[arg(long, default_value = "0.01,0.01,0.012")]
    background: String,
}

/// `--origin`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OriginArg {
    /// As drawn in the file.
    File,
    /// The bounding-box centre.
    Bbox,
    /// The centre of mass (closed meshes).
    Com,
}

/// `--material`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MaterialArg {
    /// As-built Ti-6Al-4V.
    Ti64,
    /// Matte grey plastic.
    Grey,
}

fn parse_rgb(s: &str) -> anyhow::Result<[f32; 3]> {
    let v: Vec<f32> =
        s.split(',').map(|x| x.trim().parse()).collect::<Result<_, _>>().context("--background: expected r,g,b")?;
    match v.as_slice() {
        [r, g, b] if v.iter().all(|c| c.is_finite() && *c >= 0.0) => Ok([*r, *g, *b]),
        [_, _, _] => bail!("--background {s}: the colour must be finite and not negative"),
        _ => bail!("--background: expected three numbers r,g,b"),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (mut mesh, report) = load_mesh(&a.mesh, &LoadOptions { units: a.units, ..Default::default() })?;
    match a.origin {
        OriginArg::File => {}
        OriginArg::Bbox => {
            mesh.recentre(Origin::BboxCentre)?;
        }
        OriginArg::Com => {
            mesh.recentre(Origin::CentreOfMass).map_err(|e| anyhow::anyhow!("{}: {e}", a.mesh.display()))?;
        }
    }
    tracing::debug!("{}: {} triangles ({:?})", a.mesh.display(), mesh.num_triangles(), report.units);
    let camera = load_camera(&a.camera)?;
    let cam_from_model: Isometry3 = crate::pose_arg::read_pose(&a.pose)?;
    if cam_from_model.translation.z <= 0.0 {
        bail!("--pose: the model origin is behind the camera (t.z = {} mm)", cam_from_model.translation.z);
    }
    let material = match (a.material, &a.maps) {
        (_, Some(dir)) => {
            let (_, sets) = photopose_texture::maps::load_maps(dir)?;
            MaterialDesc::textured_metal(SurfaceMaps::from_texture(&sets)?)
        }
        (MaterialArg::Ti64, None) => MaterialDesc::ti64(),
        (MaterialArg::Grey, None) => MaterialDesc::matte([0.5, 0.5, 0.5], 0.6),
    };
    let z = cam_from_model.translation.length();
    let intensity = a.intensity.unwrap_or((7.5 * z * z) as f32);
    let sensor = SensorModel {
        noise: a.noise,
        seed: a.seed,
        vignetting: a.vignetting,
        blur_sigma: a.blur,
        f_number: a.f_number,
        focus_mm: a.focus.unwrap_or(cam_from_model.translation.z as f32),
        pixel_pitch_um: a.pixel_pitch,
        bit_depth: a.bit_depth,
        grey: a.grey,
        ..SensorModel::default()
    };
    sensor.validate()?;
    let most = photopose_render::MAX_POINT_SHADOWS;
    anyhow::ensure!(
        !a.ring_shadows || a.ring <= most,
        "--ring-shadows: at most {most} ring lamps cast shadows, --ring is {}",
        a.ring
    );
    let opts = RenderOptions {
        msaa: a.msaa,
        sample_shading: a.sample_shading,
        shadows: !a.no_shadows,
        point_shadows: a.ring_shadows,
        instance_masks: a.mask_full.is_some(),
        normals: a.normals.is_some(),
        sensor,
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new()?;
    let gmesh = renderer.upload(&mesh)?;
    let gmat = renderer.upload_material(&material)?;
    let scene = Scene {
        camera,
        cam_from_world: Isometry3::IDENTITY,
        objects: vec![DrawObject { mesh: &gmesh, world_from_model: cam_from_model, material: Some(&gmat), id: 1 }],
        lights: Light::ring(&Isometry3::IDENTITY, a.ring, a.ring_radius, 0.0, [intensity; 3]),
        ambient: [0.02; 3],
        background: Background::Color(parse_rgb(&a.background)?),
    };
    let f = renderer.render(&scene, &opts)?;
    let visible = f.ids.iter().filter(|&&i| i == 1).count();
    if visible == 0 {
        tracing::warn!("the part is not in view at this pose");
    }
    output::write_png(&a.out, &f.color)?;
    if let Some(p) = &a.depth {
        match p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("exr") => output::write_depth_exr(p, f.width, f.height, &f.depth_mm)?,
            Some("png") => output::write_depth_png_bop(p, f.width, f.height, &f.depth_mm, a.depth_scale)?,
            _ => bail!("--depth: {} must end in .exr or .png", p.display()),
        }
    }
    if let Some(p) = &a.mask {
        output::write_mask_png(p, f.width, f.height, &f.visible_mask(1))?;
    }
    if let (Some(p), Some((_, m))) = (&a.mask_full, f.instance_masks.first()) {
        output::write_mask_png(p, f.width, f.height, m)?;
    }
    if let (Some(p), Some(n)) = (&a.normals, &f.normals) {
        output::write_normals_exr(p, f.width, f.height, n)?;
    }
    tracing::info!("wrote {} ({} x {}, {visible} part pixels)", a.out.display(), f.width, f.height);
    Ok(())
}
