//! Pose errors, seeded start perturbations, and the refinement evaluation on a BOP scene.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};
use photopose_render::Camera;
use photopose_render::mesh::{LoadOptions, load_mesh};
use photopose_render::pose::{Isometry3, rotation_distance_deg};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use photopose_dataset::store::{Split, Store};

use photopose_render::output::{write_atomic, write_png};

use crate::bop::{BopScene, model_path, read_models_info};
use crate::overlay::{before_after, contour_pixels, draw_points, zoom};
use crate::silhouette::PreparedMesh;
use crate::{Options, RefineError, Refiner};

/// Mean distance between the model points under two poses (ADD), mm.
pub fn add(points: &[DVec3], est: &Isometry3, gt: &Isometry3) -> f64 {
    points.iter().map(|p| (est.transform_point(*p) - gt.transform_point(*p)).length()).sum::<f64>()
        / points.len().max(1) as f64
}

/// Mean distance from each ground-truth point to the nearest estimated point (ADD-S), mm.
pub fn add_s(points: &[DVec3], est: &Isometry3, gt: &Isometry3) -> f64 {
    let e: Vec<DVec3> = points.iter().map(|p| est.transform_point(*p)).collect();
    points
        .par_iter()
        .map(|p| {
            let g = gt.transform_point(*p);
            e.iter().map(|q| (*q - g).length_squared()).fold(f64::MAX, f64::min).sqrt()
        })
        .sum::<f64>()
        / points.len().max(1) as f64
}

/// Errors of an estimate against the ground truth.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PoseDiff {
    /// Rotation angle between them, degrees.
    pub rotation_deg: f64,
    /// Translation error across the line of sight, mm.
    pub across_mm: f64,
    /// Translation error along the line of sight (the ground truth's viewing ray), mm;
    /// positive: farther than the ground truth.
    pub along_mm: f64,
}

impl PoseDiff {
    /// Whether the estimate is within 1 mm and 0.5 degrees of the ground truth.
    pub fn within_1mm_05deg(&self) -> bool {
        self.rotation_deg <= 0.5 && self.across_mm.hypot(self.along_mm) <= 1.0
    }
}

/// Rotation and translation errors of `est` against `gt`.
pub fn pose_diff(est: &Isometry3, gt: &Isometry3) -> PoseDiff {
    let d = est.translation - gt.translation;
    let ray = gt.translation.normalize_or_zero();
    let along = d.dot(ray);
    PoseDiff {
        rotation_deg: rotation_distance_deg(est.rotation, gt.rotation),
        across_mm: (d - ray * along).length(),
        along_mm: along,
    }
}

/// A start perturbation: a rotation of `rotation_deg` about a random axis through `pivot`
/// (model frame), a translation of `offset_mm` in a random direction and `los_mm` along the
/// line of sight with a random sign.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Perturbation {
    /// Rotation angle, degrees.
    pub rotation_deg: f64,
    /// Translation in a random direction, mm.
    pub offset_mm: f64,
    /// Extra translation along the line of sight, mm.
    pub los_mm: f64,
}

impl Perturbation {
    /// Apply to `pose` with `rng`.
    pub fn apply<R: RngExt>(&self, pose: &Isometry3, pivot: DVec3, rng: &mut R) -> Isometry3 {
        let unit = |rng: &mut R| loop {
            let v = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                break v / l;
            }
        };
        let axis = unit(rng);
        let dir = unit(rng);
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let q = DQuat::from_axis_angle(axis, self.rotation_deg.to_radians());
        let c = pose.transform_point(pivot);
        let rotation = (q * pose.rotation).normalize();
        let translation = q * (pose.translation - c)
            + c
            + dir * self.offset_mm
            + pose.translation.normalize_or_zero() * (sign * self.los_mm);
        Isometry3::new(rotation, translation)
    }
}

/// One instance to refine: a photograph, its camera, the part's mesh and ground truth.
#[derive(Debug, Clone)]
pub struct Case {
    /// The photograph.
    pub image: PathBuf,
    /// Its calibration.
    pub camera: Camera,
    /// The part's mesh (mm).
    pub mesh: PathBuf,
    /// Ground-truth `cam_from_model`.
    pub gt: Isometry3,
    /// Image id (BOP `im_id`, or a photopose sample id).
    pub im_id: u64,
    /// Object id (BOP `obj_id`, or a photopose artefact index).
    pub obj_id: u32,
    /// Visible fraction.
    pub visib_fract: f64,
    /// Object diameter, mm.
    pub diameter: f64,
    /// Evaluate with ADD-S (symmetric object) rather than ADD.
    pub symmetric: bool,
    /// The start (for example a network's prediction); `None`: the ground truth perturbed
    /// as [`EvalSpec::perturbation`] says.
    pub start: Option<Isometry3>,
}

/// The instances of a BOP scene at least `min_visib` visible (only `objects`, unless empty).
pub fn bop_cases(root: &Path, scene: &BopScene, min_visib: f64, objects: &[u32]) -> Result<Vec<Case>, RefineError> {
    let infos = read_models_info(root)?;
    let mut out = Vec::new();
    for img in &scene.images {
        let (w, h) = image::image_dimensions(&img.rgb)
            .map_err(|e| RefineError::Bop { path: img.rgb.clone(), message: format!("cannot read image: {e}") })?;
        let camera = img.camera(w, h)?;
        for g in &img.gt {
            if g.visib_fract.unwrap_or(1.0) < min_visib || !(objects.is_empty() || objects.contains(&g.obj_id)) {
                continue;
            }
            let info = infos.get(&g.obj_id).copied().ok_or_else(|| RefineError::Bop {
                path: root.join("models/models_info.json"),
                message: format!("no entry for object {}", g.obj_id),
            })?;
            out.push(Case {
                image: img.rgb.clone(),
                camera,
                mesh: model_path(root, g.obj_id),
                gt: g.cam_from_model,
                im_id: u64::from(img.im_id),
                obj_id: g.obj_id,
                visib_fract: g.visib_fract.unwrap_or(1.0),
                diameter: info.diameter,
                symmetric: info.symmetric,
                start: None,
            });
        }
    }
    Ok(out)
}

/// The samples of a photopose dataset (`split`: `None` for all) at least `min_visib`
/// visible, objects numbered by artefact from 1 (only `objects`, unless empty).
pub fn dataset_cases(
    dir: &Path,
    split: Option<Split>,
    min_visib: f64,
    objects: &[u32],
) -> Result<Vec<Case>, RefineError> {
    let store = Store::new(dir);
    let manifest = store.manifest().map_err(|e| RefineError::invalid(dir.display().to_string(), e.to_string()))?;
    let camera = manifest
        .camera
        .clone()
        .into_camera()
        .map_err(|e| RefineError::invalid(format!("{}: camera", store.manifest_path().display()), e.to_string()))?;
    let labels = store.labels().map_err(|e| RefineError::invalid(dir.display().to_string(), e.to_string()))?;
    let mut out = Vec::new();
    for l in labels {
        if split.is_some_and(|s| s != l.split) || l.visib_fract < min_visib {
            continue;
        }
        let (k, entry) =
            manifest.artefacts.iter().enumerate().find(|(_, e)| e.info.name == l.artefact).ok_or_else(|| {
                RefineError::invalid(
                    format!("{}: label {}", dir.display(), l.id),
                    format!("unknown artefact `{}`", l.artefact),
                )
            })?;
        let obj_id = k as u32 + 1;
        if !objects.is_empty() && !objects.contains(&obj_id) {
            continue;
        }
        out.push(Case {
            image: dir.join(&l.image),
            camera,
            mesh: dir.join(&entry.file),
            gt: l.cam_from_model,
            im_id: l.id,
            obj_id,
            visib_fract: l.visib_fract,
            diameter: entry.diameter_mm,
            symmetric: false,
            start: None,
        });
    }
    Ok(out)
}

/// One refined instance.
#[derive(Debug, Clone, Serialize)]
pub struct InstanceResult {
    /// Image id.
    pub im_id: u64,
    /// Object id.
    pub obj_id: u32,
    /// Visible fraction.
    pub visib_fract: f64,
    /// Object diameter, mm.
    pub diameter: f64,
    /// Whether ADD-S (symmetric object) rather than ADD was used.
    pub symmetric: bool,
    /// ADD(-S) of the start, mm.
    pub add_before: f64,
    /// ADD(-S) of the result, mm.
    pub add_after: f64,
    /// Errors of the start.
    pub before: PoseDiff,
    /// Errors of the result.
    pub after: PoseDiff,
    /// The refiner's own verdict.
    pub converged: bool,
    /// Why it is not converged (the refiner's reason), if not.
    pub reason: Option<String>,
    /// Support fraction of the result.
    pub support: f64,
    /// Edge support of the result.
    pub edge_support: f64,
    /// The refiner's 1-sigma uncertainty of the result.
    pub sigma: crate::Sigma,
    /// Iterations.
    pub iterations: u32,
    /// Refinement time, ms.
    pub millis: f64,
    /// The start.
    pub start: Isometry3,
    /// The refined pose.
    pub result: Isometry3,
}

impl InstanceResult {
    /// Whether the result is within 1 mm and 0.5 degrees of the ground truth.
    pub fn within_1mm(&self) -> bool {
        self.after.within_1mm_05deg()
    }

    /// Whether the result's ADD(-S) is below a tenth of the diameter.
    pub fn add_ok(&self) -> bool {
        self.add_after < 0.1 * self.diameter
    }
}

/// The refined errors of a set of results.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Instances refined.
    pub n: usize,
    /// Share of results within 1 mm and 0.5 degrees of the truth.
    pub within_1mm_05deg: f64,
    /// Share of results with ADD(-S) below a tenth of the diameter.
    pub add_01d: f64,
    /// Median rotation error, degrees.
    pub median_rotation_deg: f64,
    /// Median translation error across the line of sight, mm.
    pub median_across_mm: f64,
    /// Median absolute translation error along the line of sight, mm.
    pub median_along_mm: f64,
    /// Share of results the refiner called converged.
    pub converged: f64,
}

impl Summary {
    /// Summarise refinement results (shares 0 and medians NaN for none).
    pub fn of(results: &[InstanceResult]) -> Self {
        let n = results.len();
        let share =
            |f: &dyn Fn(&InstanceResult) -> bool| results.iter().filter(|r| f(r)).count() as f64 / n.max(1) as f64;
        let med = |f: &dyn Fn(&InstanceResult) -> f64| median(results.iter().map(f).collect());
        Self {
            n,
            within_1mm_05deg: share(&InstanceResult::within_1mm),
            add_01d: share(&InstanceResult::add_ok),
            median_rotation_deg: med(&|r| r.after.rotation_deg),
            median_across_mm: med(&|r| r.after.across_mm),
            median_along_mm: med(&|r| r.after.along_mm.abs()),
            converged: share(&|r| r.converged),
        }
    }
}

/// How to evaluate.
#[derive(Debug, Clone)]
pub struct EvalSpec {
    /// The start perturbation of the ground truth.
    pub perturbation: Perturbation,
    /// Seed of the perturbations (per instance: seed, image id and object id).
    pub seed: u64,
    /// Refiner options.
    pub options: Options,
    /// Model points used for ADD (subsampled evenly to at most this many).
    pub max_model_points: usize,
}

/// Refine every case from its perturbed ground truth (images in parallel).
pub fn evaluate(cases: &[Case], spec: &EvalSpec) -> Result<Vec<InstanceResult>, RefineError> {
    // One refiner per (mesh, camera).
    let mut keys: Vec<(PathBuf, Camera)> = Vec::new();
    let mut case_key = Vec::with_capacity(cases.len());
    for c in cases {
        let k = match keys.iter().position(|(m, cam)| *m == c.mesh && *cam == c.camera) {
            Some(k) => k,
            None => {
                keys.push((c.mesh.clone(), c.camera));
                keys.len() - 1
            }
        };
        case_key.push(k);
    }
    let mut meshes: BTreeMap<PathBuf, photopose_render::Mesh> = BTreeMap::new();
    let mut refiners = Vec::with_capacity(keys.len());
    for (path, camera) in &keys {
        if !meshes.contains_key(path) {
            let (mesh, _) = load_mesh(path, &LoadOptions::default())
                .map_err(|e| RefineError::Bop { path: path.clone(), message: e.to_string() })?;
            meshes.insert(path.clone(), mesh);
        }
        let mesh = &meshes[path];
        let step = (mesh.positions.len() / spec.max_model_points.max(1)).max(1);
        let pts: Vec<DVec3> = mesh.positions.iter().step_by(step).map(|p| p.as_dvec3()).collect();
        refiners.push((Refiner::new(mesh, *camera, spec.options.clone())?, pts));
    }
    let mut by_image: BTreeMap<&Path, Vec<usize>> = BTreeMap::new();
    for (i, c) in cases.iter().enumerate() {
        by_image.entry(c.image.as_path()).or_default().push(i);
    }
    let groups: Vec<(&Path, Vec<usize>)> = by_image.into_iter().collect();
    let done: Vec<Result<Vec<(usize, InstanceResult)>, RefineError>> = groups
        .par_iter()
        .map(|(path, idx)| {
            let picture = image::open(path)
                .map_err(|e| RefineError::Bop { path: path.to_path_buf(), message: format!("cannot read image: {e}") })?
                .to_rgb8();
            let mut out = Vec::with_capacity(idx.len());
            for &i in idx {
                let c = &cases[i];
                let (refiner, pts) = &refiners[case_key[i]];
                let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ (c.im_id << 24) ^ (u64::from(c.obj_id) << 8));
                let start =
                    c.start.unwrap_or_else(|| spec.perturbation.apply(&c.gt, refiner.mesh().centre(), &mut rng));
                let t0 = std::time::Instant::now();
                let r = refiner.refine(&picture, &start)?;
                let millis = t0.elapsed().as_secs_f64() * 1e3;
                let metric = |p: &Isometry3| if c.symmetric { add_s(pts, p, &c.gt) } else { add(pts, p, &c.gt) };
                out.push((
                    i,
                    InstanceResult {
                        im_id: c.im_id,
                        obj_id: c.obj_id,
                        visib_fract: c.visib_fract,
                        diameter: c.diameter,
                        symmetric: c.symmetric,
                        add_before: metric(&start),
                        add_after: metric(&r.cam_from_model),
                        before: pose_diff(&start, &c.gt),
                        after: pose_diff(&r.cam_from_model, &c.gt),
                        converged: r.converged,
                        reason: r.reason.clone(),
                        support: r.support,
                        edge_support: r.edge_support,
                        sigma: r.sigma,
                        iterations: r.iterations,
                        millis,
                        start,
                        result: r.cam_from_model,
                    },
                ));
            }
            Ok(out)
        })
        .collect();
    let mut all = Vec::with_capacity(cases.len());
    for d in done {
        all.extend(d?);
    }
    all.sort_by_key(|(i, _)| *i);
    Ok(all.into_iter().map(|(_, r)| r).collect())
}

/// The median (NaN for none).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// A Markdown table per object and overall: ADD(-S) < 0.1 d before and after, median
/// ADD(-S)/d, median rotation and translation errors (across and along the line of sight,
/// the latter also signed: positive is farther than the truth), the median 1-sigma along
/// the line of sight over the diameter, the share within 1 mm and 0.5 degrees, converged
/// share, median time.
pub fn table(results: &[InstanceResult]) -> String {
    let mut by: BTreeMap<u32, Vec<&InstanceResult>> = BTreeMap::new();
    for r in results {
        by.entry(r.obj_id).or_default().push(r);
    }
    let mut s = String::from(
        "| object | n | ADD(-S) < 0.1 d start | refined | median ADD(-S)/d start | refined | median deg | median mm across | median mm along | signed | median sigma along / d | within 1 mm, 0.5 deg | converged | median ms |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut row = |name: String, rs: &[&InstanceResult]| {
        let n = rs.len() as f64;
        let share = |f: &dyn Fn(&InstanceResult) -> bool| 100.0 * rs.iter().filter(|r| f(r)).count() as f64 / n;
        let med = |f: &dyn Fn(&InstanceResult) -> f64| median(rs.iter().map(|r| f(r)).collect());
        s += &format!(
            "| {name} | {} | {:.1} % | {:.1} % | {:.3} | {:.4} | {:.3} | {:.3} | {:.3} | {:+.3} | {:.4} | {:.1} % | {:.1} % | {:.0} |\n",
            rs.len(),
            share(&|r| r.add_before < 0.1 * r.diameter),
            share(&InstanceResult::add_ok),
            med(&|r| r.add_before / r.diameter),
            med(&|r| r.add_after / r.diameter),
            med(&|r| r.after.rotation_deg),
            med(&|r| r.after.across_mm),
            med(&|r| r.after.along_mm.abs()),
            med(&|r| r.after.along_mm),
            med(&|r| r.sigma.translation_mm[2] / r.diameter),
            share(&|r| r.within_1mm()),
            share(&|r| r.converged),
            med(&|r| r.millis),
        );
    };
    for (id, rs) in &by {
        row(format!("{id}"), rs);
    }
    let all: Vec<&InstanceResult> = results.iter().collect();
    if by.len() > 1 {
        row("all".into(), &all);
    }
    s
}

/// Write `results.jsonl`, `table.md` and, for each instance that ends outside ADD(-S)
/// 0.1 d (or, when `exact_truth`, as for rendered sets, outside 1 mm and 0.5 degrees),
/// `fail_IMID_OBJ.png`: the part's surroundings enlarged, with the contour at the
/// start (grey), the result (red) and the ground truth (blue). Every file is written
/// atomically.
pub fn write_report(
    out: &Path,
    cases: &[Case],
    results: &[InstanceResult],
    exact_truth: bool,
) -> Result<(), RefineError> {
    let io =
        |path: &Path, e: &dyn std::fmt::Display| RefineError::Bop { path: path.to_path_buf(), message: e.to_string() };
    let mut lines = String::new();
    for r in results {
        lines += &serde_json::to_string(r).expect("results serialise");
        lines.push('\n');
    }
    for (name, text) in [("results.jsonl", lines), ("table.md", table(results))] {
        let path = out.join(name);
        write_atomic(&path, |p| std::fs::write(p, &text)).map_err(|e| io(&path, &e))?;
    }
    let mut meshes: BTreeMap<&Path, PreparedMesh> = BTreeMap::new();
    for (c, r) in cases.iter().zip(results).filter(|(_, r)| !r.add_ok() || (exact_truth && !r.within_1mm())) {
        let pic = image::open(&c.image).map_err(|e| io(&c.image, &e))?.to_rgb8();
        if !meshes.contains_key(c.mesh.as_path()) {
            let (mesh, _) = load_mesh(&c.mesh, &LoadOptions::default()).map_err(|e| io(&c.mesh, &e))?;
            meshes.insert(c.mesh.as_path(), PreparedMesh::new(&mesh)?);
        }
        let prepared = &meshes[c.mesh.as_path()];
        let mut o = before_after(&pic, prepared, &c.camera, &r.start, &r.result, [230, 60, 40])?;
        let gt = contour_pixels(prepared, &c.camera, &c.gt)?;
        draw_points(&mut o, &gt, [40, 120, 255], 0.5);
        let o = zoom(&o, &gt, 40.0, 480);
        let path = out.join(format!("fail_{:06}_{:02}.png", r.im_id, r.obj_id));
        write_png(&path, &image::DynamicImage::ImageRgb8(o)).map_err(|e| io(&path, &e))?;
    }
    Ok(())
}

/// Success at one start distance of a basin-of-convergence sweep.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BasinPoint {
    /// The start perturbation.
    pub perturbation: Perturbation,
    /// Instances.
    pub n: usize,
    /// Share within 1 mm and 0.5 degrees of the ground truth.
    pub within_1mm: f64,
    /// Share within ADD(-S) 0.1 d.
    pub add_01d: f64,
    /// Share the refiner called converged.
    pub converged: f64,
}

/// Refine `cases` from the ground truth perturbed by `spec.perturbation` times each of
/// `scales`, and say how often each scale succeeds.
pub fn basin(cases: &[Case], spec: &EvalSpec, scales: &[f64]) -> Result<Vec<BasinPoint>, RefineError> {
    let mut out = Vec::with_capacity(scales.len());
    for &k in scales {
        let p = spec.perturbation;
        let perturbation =
            Perturbation { rotation_deg: p.rotation_deg * k, offset_mm: p.offset_mm * k, los_mm: p.los_mm * k };
        let s = Summary::of(&evaluate(cases, &EvalSpec { perturbation, ..spec.clone() })?);
        out.push(BasinPoint {
            perturbation,
            n: s.n,
            within_1mm: s.within_1mm_05deg,
            add_01d: s.add_01d,
            converged: s.converged,
        });
    }
    Ok(out)
}

/// Plot a basin sweep (success against the start's rotation error) as a PNG, atomically.
pub fn plot_basin(path: &Path, points: &[BasinPoint], title: &str) -> Result<(), RefineError> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| RefineError::Bop { path: path.to_path_buf(), message: e.to_string() };
    if points.is_empty() {
        return Err(err(&"no points to plot"));
    }
    write_atomic(path, |tmp| -> Result<(), Box<dyn std::error::Error>> {
        // The temporary path keeps the .png extension the encoder goes by.
        let root = BitMapBackend::new(tmp, (800, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let xmax = points.iter().map(|p| p.perturbation.rotation_deg).fold(0.0f64, f64::max) * 1.05 + 1e-9;
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..xmax, 0.0..100.0)?;
        let p0 = points[0].perturbation;
        let ratio = |v: f64| if p0.rotation_deg > 0.0 { v / p0.rotation_deg } else { 0.0 };
        c.configure_mesh()
            .x_desc(format!(
                "start error: rotation (deg); with {:.2} mm + {:.2} mm along the line of sight per degree",
                ratio(p0.offset_mm),
                ratio(p0.los_mm)
            ))
            .y_desc("instances (%)")
            .draw()?;
        type Series = (&'static str, RGBColor, fn(&BasinPoint) -> f64);
        let series: [Series; 3] = [
            ("within 1 mm and 0.5 deg", BLUE, |p| p.within_1mm),
            ("ADD(-S) < 0.1 d", RED, |p| p.add_01d),
            ("converged (own verdict)", BLACK, |p| p.converged),
        ];
        for (name, col, f) in series {
            let pts: Vec<(f64, f64)> = points.iter().map(|p| (p.perturbation.rotation_deg, 100.0 * f(p))).collect();
            c.draw_series(LineSeries::new(pts.clone(), &col))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
            c.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, col.filled())))?;
        }
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        drop(c);
        drop(root);
        Ok(())
    })
    .map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbations_have_the_asked_size_and_add_measures_them() {
        let gt = Isometry3::from_translation(DVec3::new(10.0, -5.0, 800.0));
        let p = Perturbation { rotation_deg: 10.0, offset_mm: 10.0, los_mm: 20.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let s = p.apply(&gt, DVec3::ZERO, &mut rng);
        let d = pose_diff(&s, &gt);
        assert!((d.rotation_deg - 10.0).abs() < 1e-9);
        let t = (s.translation - gt.translation).length();
        assert!(d.along_mm.abs() <= 30.0);
        assert!((10.0..=30.0).contains(&t), "{t}");
        let pts = [DVec3::X * 50.0, DVec3::Y * 50.0, DVec3::Z * 50.0];
        assert!(add(&pts, &gt, &gt) == 0.0);
        assert!(add(&pts, &s, &gt) > 5.0);
        assert!(add_s(&pts, &s, &gt) <= add(&pts, &s, &gt) + 1e-9);
    }
}
