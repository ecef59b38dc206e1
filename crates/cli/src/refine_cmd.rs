//! `photopose refine`: model-based pose refinement of photographs, and its evaluation on
//! BOP scenes. The work is `photopose_refine`'s; this parses flags and prints.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use photopose_dataset::store::Split;
use photopose_refine::eval::{
    Case, EvalSpec, InstanceResult, Perturbation, basin, bop_cases, dataset_cases, evaluate, plot_basin, table,
    write_report,
};
use photopose_refine::overlay::before_after;
use photopose_refine::{Options, Refined, Refiner, bop};
use photopose_render::camera::load_camera;
use photopose_render::mesh::{LoadOptions, load_mesh};
use photopose_render::output::write_png;
use serde_json::json;

/// Arguments of `photopose refine`.
#[derive(clap::Args)]
#[command(group = clap::ArgGroup::new("eval_source").args(["bop", "data"]))]
#[command(after_help = "\
Each image gets one JSON line: cam_from_model {R (row-major), t (mm)}, converged, reason,
iterations, support (fraction of the contour with an edge within 1 px), residual_px and
sigma (1-sigma per DOF: rotation about the camera axes in degrees, translation in mm).
A result the photograph does not support has converged: false and exit status 0; bad
input exits 1.

With --bop DIR --scene N every annotated instance of the scene (at least --min-visib
visible) is refined from its ground truth perturbed by --perturb-deg about a random axis,
--perturb-mm in a random direction and --perturb-los-mm along the line of sight (random
sign), and ADD(-S) before and after is tabulated per object.

Examples:
  photopose refine --mesh part.stl --camera calib.yml --pose guess.json photo.png --overlay check.png
  photopose refine --bop lmo --scene 2 --out lmo-eval")]
pub struct Args {
    /// The mesh (.stl, .obj, .ply, .gltf, .glb), mm unless the format says otherwise.
    #[arg(long, required_unless_present_any = ["bop", "data"])]
    mesh: Option<PathBuf>,
    /// Calibration file of the photographs (any format `photopose camera info` reads).
    #[arg(long, required_unless_present_any = ["bop", "data"])]
    camera: Option<PathBuf>,
    /// Initial cam_from_model, as `render --pose` takes it (JSON file or inline).
    #[arg(long, required_unless_present_any = ["bop", "data"])]
    pose: Option<String>,
    /// Photographs, each of the calibration's size.
    #[arg(required_unless_present_any = ["bop", "data"])]
    images: Vec<PathBuf>,
    /// Overlay PNG of the contour before (grey) and after (green); a folder with several
    /// images or with --bop.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Print the JSON lines only (no summary on stderr).
    #[arg(long)]
    json: bool,
    /// Refiner options as a JSON file (fields of photopose_refine::Options).
    #[arg(long)]
    options: Option<PathBuf>,
    /// Also try the start flipped 180 degrees about each model axis (near-symmetric parts).
    #[arg(long)]
    flips: bool,
    /// A BOP dataset root (with models/ and SPLIT/SCENE/).
    #[arg(long, conflicts_with_all = ["mesh", "camera", "pose", "images"])]
    bop: Option<PathBuf>,
    /// A photopose dataset: refine its samples from perturbed ground truth (like --bop).
    #[arg(long, conflicts_with_all = ["mesh", "camera", "pose", "images", "bop"])]
    data: Option<PathBuf>,
    /// The BOP scene id.
    #[arg(long, requires = "bop", default_value_t = 1)]
    scene: u32,
    /// The BOP split folder, or with --data the split (train, val, all).
    #[arg(long, requires = "eval_source", default_value = "test")]
    split: String,
    /// Only these BOP object ids (repeatable).
    #[arg(long = "obj", requires = "eval_source")]
    objects: Vec<u32>,
    /// Smallest visible fraction of an instance to refine.
    #[arg(long, requires = "eval_source", default_value_t = 0.5)]
    min_visib: f64,
    /// Start perturbation: rotation about a random axis, degrees.
    #[arg(long, requires = "eval_source", default_value_t = 10.0)]
    perturb_deg: f64,
    /// Start perturbation: translation in a random direction, mm.
    #[arg(long, requires = "eval_source", default_value_t = 10.0)]
    perturb_mm: f64,
    /// Start perturbation: translation along the line of sight, mm.
    #[arg(long, requires = "eval_source", default_value_t = 20.0)]
    perturb_los_mm: f64,
    /// Seed of the start perturbations.
    #[arg(long, requires = "eval_source", default_value_t = 1)]
    seed: u64,
    /// Largest difference of a ground-truth rotation entry from the nearest rotation:
    /// within it the rotation is re-orthonormalised, beyond it the instance is left out
    /// (with a warning naming the field).
    #[arg(long, requires = "bop", default_value_t = bop::ORTHONORMAL_TOLERANCE)]
    max_rotation_error: f64,
    /// Also sweep the start perturbation over 0.5 to 4 times its size and plot the success
    /// rate against it (the basin of convergence) into this PNG (--bop, --data).
    #[arg(long, requires = "eval_source")]
    basin: Option<PathBuf>,
    /// Folder for results.jsonl, table.md and overlays of the failures (--bop, --data).
    #[arg(long, requires = "eval_source")]
    out: Option<PathBuf>,
}

fn options(a: &Args) -> anyhow::Result<Options> {
    let mut o = match &a.options {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            serde_json::from_str::<Options>(&text).with_context(|| format!("{}: refiner options", p.display()))?
        }
        None => Options::default(),
    };
    o.flips |= a.flips;
    Ok(o)
}

fn result_json(image: &Path, r: &Refined) -> serde_json::Value {
    json!({
        "image": image.display().to_string(),
        "cam_from_model": r.cam_from_model,
        "converged": r.converged,
        "reason": r.reason,
        "iterations": r.iterations,
        "support": r.support,
        "edge_support": r.edge_support,
        "residual_px": if r.residual_px.is_finite() { json!(r.residual_px) } else { json!(null) },
        "lines": r.lines,
        "sigma": if r.sigma.rotation_deg.iter().chain(&r.sigma.translation_mm).all(|v| v.is_finite()) { json!(r.sigma) } else { json!(null) },
    })
}

/// Run `photopose refine`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let opts = options(&a)?;
    if !(0.0..=1.0).contains(&a.min_visib) {
        bail!("--min-visib: must be 0 to 1");
    }
    if let Some(root) = &a.bop {
        return run_bop(&a, root, opts);
    }
    if let Some(dir) = &a.data {
        return run_data(&a, dir, opts);
    }
    let (Some(mesh_path), Some(cam_path), Some(pose_arg)) = (&a.mesh, &a.camera, &a.pose) else {
        bail!("--mesh, --camera and --pose are needed without --bop");
    };
    let (mesh, _) = load_mesh(mesh_path, &LoadOptions::default())?;
    let camera = load_camera(cam_path)?;
    let initial = crate::pose_arg::read_pose(pose_arg)?;
    let refiner = Refiner::new(&mesh, camera, opts)
        .with_context(|| format!("{}, {}", mesh_path.display(), cam_path.display()))?;
    if a.images.len() > 1 && a.overlay.as_ref().is_some_and(|o| o.extension().is_some()) {
        bail!("--overlay: with several images give a folder, not a file");
    }
    for path in &a.images {
        let img = image::open(path).with_context(|| format!("{}: cannot read image", path.display()))?.to_rgb8();
        let r = refiner.refine(&img, &initial).with_context(|| path.display().to_string())?;
        println!("{}", serde_json::to_string(&result_json(path, &r))?);
        if !a.json {
            eprintln!(
                "{}: {} after {} iterations, support {:.0} %",
                path.display(),
                if r.converged {
                    "converged".to_string()
                } else {
                    format!("not converged ({})", r.reason.as_deref().unwrap_or(""))
                },
                r.iterations,
                r.support * 100.0
            );
        }
        if let Some(o) = &a.overlay {
            let file = if a.images.len() > 1 || o.extension().is_none() {
                let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                o.join(format!("{stem}_refined.png"))
            } else {
                o.clone()
            };
            let color = if r.converged { [40, 230, 60] } else { [230, 60, 40] };
            let pic = before_after(&img, refiner.mesh(), refiner.camera(), &initial, &r.cam_from_model, color)?;
            write_png(&file, &image::DynamicImage::ImageRgb8(pic))?;
        }
    }
    Ok(())
}

fn run_bop(a: &Args, root: &Path, options: Options) -> anyhow::Result<()> {
    check_perturbation(a)?;
    if !(a.max_rotation_error > 0.0 && a.max_rotation_error < 1.0) {
        bail!("--max-rotation-error: must be between 0 and 1");
    }
    let scene = bop::read_scene(root, &a.split, a.scene, a.max_rotation_error)?;
    if !scene.refused.is_empty() {
        eprintln!("{} instances left out: ground-truth rotation beyond --max-rotation-error", scene.refused.len());
    }
    let cases = bop_cases(root, &scene, a.min_visib, &a.objects)?;
    if cases.is_empty() {
        bail!("{}: no instance is at least {} visible", scene.dir.display(), a.min_visib);
    }
    let results = evaluate(&cases, &eval_spec(a, options))?;
    report(a, &cases, &results, false)
}

fn eval_spec(a: &Args, options: Options) -> EvalSpec {
    EvalSpec {
        perturbation: Perturbation { rotation_deg: a.perturb_deg, offset_mm: a.perturb_mm, los_mm: a.perturb_los_mm },
        seed: a.seed,
        options,
        max_model_points: 2000,
    }
}

fn check_perturbation(a: &Args) -> anyhow::Result<()> {
    for (name, v) in
        [("--perturb-deg", a.perturb_deg), ("--perturb-mm", a.perturb_mm), ("--perturb-los-mm", a.perturb_los_mm)]
    {
        if !(v >= 0.0 && v.is_finite()) {
            bail!("{name}: must be a finite number >= 0");
        }
    }
    Ok(())
}

/// Refine every sample of a photopose dataset (split `--split`: train, val or all).
fn run_data(a: &Args, dir: &Path, options: Options) -> anyhow::Result<()> {
    check_perturbation(a)?;
    let split = match a.split.as_str() {
        "all" => None,
        "train" => Some(Split::Train),
        "val" => Some(Split::Val),
        s => bail!("--split `{s}`: train, val or all with --data"),
    };
    let cases = dataset_cases(dir, split, a.min_visib, &a.objects)?;
    if cases.is_empty() {
        bail!("{}: no sample of split `{}` is at least {} visible", dir.display(), a.split, a.min_visib);
    }
    let results = evaluate(&cases, &eval_spec(a, options))?;
    report(a, &cases, &results, true)
}

/// Print and write the evaluation; `exact_truth` for rendered sets (see [`write_report`]).
fn report(a: &Args, cases: &[Case], results: &[InstanceResult], exact_truth: bool) -> anyhow::Result<()> {
    println!("{}", table(results));
    if let Some(png) = &a.basin {
        let points = basin(cases, &eval_spec(a, options(a)?), &[0.5, 1.0, 1.5, 2.0, 3.0, 4.0])?;
        println!(
            "| start rotation (deg) | offset (mm) | along (mm) | within 1 mm, 0.5 deg | ADD(-S) < 0.1 d | converged |"
        );
        println!("|---|---|---|---|---|---|");
        for p in &points {
            println!(
                "| {:.1} | {:.1} | {:.1} | {:.1} % | {:.1} % | {:.1} % |",
                p.perturbation.rotation_deg,
                p.perturbation.offset_mm,
                p.perturbation.los_mm,
                100.0 * p.within_1mm,
                100.0 * p.add_01d,
                100.0 * p.converged
            );
        }
        plot_basin(png, &points, "Basin of convergence")?;
    }
    match &a.out {
        Some(out) => Ok(write_report(out, cases, results, exact_truth)?),
        None => Ok(()),
    }
}
