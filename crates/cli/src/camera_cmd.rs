//! `photopose camera ...`: calibration inspection, conversion and projection checks.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use glam::DVec3;
use photopose_render::camera::{CameraFile, CameraFormat, load_camera, save_camera};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Print a calibration: size, intrinsics, distortion model and coefficients.
    ///
    /// Example: photopose camera info left_intrinsics.yml --json
    Info {
        /// Calibration file: OpenCV .yml/.xml, ROS camera_info .yaml, COLMAP cameras.txt,
        /// BOP camera.json, photopose .toml/.json.
        file: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Convert a calibration between formats (chosen by the output extension, or --to).
    ///
    /// Example: photopose camera convert cameras.txt camera.yml
    Convert {
        /// Input calibration.
        input: PathBuf,
        /// Output file.
        output: PathBuf,
        /// Output format: opencv-yaml, opencv-xml, ros, colmap, bop, toml, json (default:
        /// from the extension; .yml is OpenCV, camera.json is BOP).
        #[arg(long)]
        to: Option<CameraFormat>,
    },
    /// Project 3D points (model frame, mm) to pixels, distortion included; prints JSON.
    ///
    /// The pose is `cam_from_model`, as a JSON file or inline JSON: either
    /// {"R": [9 values, row-major], "t": [x, y, z]} or OpenCV's {"rvec": [..], "tvec": [..]}
    /// (radians, mm). Points: a JSON list of [x, y, z], or one "x y z" (or x,y,z) per line.
    ///
    /// Example: photopose camera project --camera c.yml --pose '{"rvec":[0,0,0],"tvec":[0,0,500]}' --points pts.txt
    Project {
        /// Calibration file.
        #[arg(long)]
        camera: PathBuf,
        /// Pose file or inline JSON (see above).
        #[arg(long)]
        pose: String,
        /// Points file.
        #[arg(long)]
        points: PathBuf,
    },
}

#[derive(Serialize)]
struct CameraInfo {
    file: String,
    /// Size, intrinsics, model and coefficients, as photopose's camera file has them.
    #[serde(flatten)]
    camera: CameraFile,
    /// The coefficients with their names from the model table.
    parameters: Vec<(&'static str, f64)>,
    /// Horizontal and vertical field of view through the pixel edges, degrees.
    fov_deg: Option<[f64; 2]>,
}

#[derive(Serialize)]
struct Projected {
    point: [f64; 3],
    /// (u, v) in OpenCV pixel coordinates, or null when the point is behind the camera.
    pixel: Option<[f64; 2]>,
    /// Whether the pixel lies inside the image.
    inside: bool,
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Info { file, json } => {
            let c = load_camera(&file)?;
            let def = c.distortion.model().def();
            let fov = c
                .undistorted_bounds()
                .ok()
                .map(|(lo, hi)| [(hi.x.atan() - lo.x.atan()).to_degrees(), (hi.y.atan() - lo.y.atan()).to_degrees()]);
            let info = CameraInfo {
                file: file.display().to_string(),
                camera: CameraFile::from(&c),
                parameters: def.params.iter().copied().zip(c.distortion.params().iter().copied()).collect(),
                fov_deg: fov,
            };
            if json {
                return crate::print_json(&info);
            }
            println!("file      : {}", info.file);
            println!("image     : {} x {} px", c.width, c.height);
            println!("focal     : fx {} fy {} px", c.fx, c.fy);
            println!("principal : cx {} cy {} px (OpenCV: top-left pixel centre at 0,0)", c.cx, c.cy);
            println!("model     : {}", def.name);
            for (n, v) in &info.parameters {
                println!("  {n:<7} : {v}");
            }
            if let Some([h, v]) = info.fov_deg {
                println!("fov       : {h:.2} x {v:.2} deg");
            }
            Ok(())
        }
        Command::Convert { input, output, to } => {
            let c = load_camera(&input)?;
            save_camera(&c, &output, to)?;
            tracing::info!("wrote {}", output.display());
            Ok(())
        }
        Command::Project { camera, pose, points } => {
            let cam = load_camera(&camera)?;
            let cam_from_model = crate::pose_arg::read_pose(&pose)?;
            let pts = read_points(&points)?;
            // Beyond the lens model's one-to-one radius a point would fold back over the image.
            let max_radius = cam.max_valid_radius();
            let out: Vec<Projected> = pts
                .iter()
                .map(|p| {
                    let pc = cam_from_model.transform_point(*p);
                    let px = cam.project_within(pc, max_radius).ok();
                    let inside = px.is_some_and(|q| {
                        q.x >= -0.5 && q.y >= -0.5 && q.x < cam.width as f64 - 0.5 && q.y < cam.height as f64 - 0.5
                    });
                    Projected { point: p.to_array(), pixel: px.map(|q| q.to_array()), inside }
                })
                .collect();
            crate::print_json(&out)
        }
    }
}

fn read_points(path: &Path) -> anyhow::Result<Vec<DVec3>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read points", path.display()))?;
    if text.trim_start().starts_with('[') {
        let v: Vec<[f64; 3]> = serde_json::from_str(&text)
            .with_context(|| format!("{}: expected a JSON list of [x, y, z]", path.display()))?;
        return Ok(v.into_iter().map(DVec3::from_array).collect());
    }
    let mut pts = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let vals: Vec<f64> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}: line {}: not numbers", path.display(), i + 1))?;
        if vals.len() != 3 {
            bail!("{}: line {}: expected 3 coordinates, got {}", path.display(), i + 1, vals.len());
        }
        pts.push(DVec3::new(vals[0], vals[1], vals[2]));
    }
    Ok(pts)
}
