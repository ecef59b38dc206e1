//! Evaluation of a model on a dataset: per-DOF MAE (normalised, mm, degrees), geodesic
//! rotation and translation errors, ADD and ADD-S (recall at 0.1 diameter), recall at
//! 5 deg / 5 mm and 2 deg / 2 mm, timing, the predict-the-mean baseline; reports as JSON,
//! Markdown and BOP's results CSV.

use std::path::Path;

use glam::DVec3;
use photopose_dataset::loader::CachedDataset;
use photopose_dataset::store::Split;
use photopose_render::pose::rotation_distance_deg;
use serde::Serialize;

use crate::{NetError, Predictor};

/// The metrics of one evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Images evaluated.
    pub images: usize,
    /// MAE per DOF, normalised (x, y, z, pitch, roll, yaw).
    pub mae_norm: [f64; 6],
    /// Their mean (the paper's prediction MAE).
    pub mae_norm_mean: f64,
    /// MAE per DOF in mm and degrees (angles wrapped).
    pub mae_phys: [f64; 6],
    /// The same for always predicting the training set's mean label.
    pub baseline_mae_norm_mean: f64,
    /// Geodesic rotation error, degrees: mean and median.
    pub rotation_error_deg: [f64; 2],
    /// Translation error, mm: mean and median.
    pub translation_error_mm: [f64; 2],
    /// Mean signed error along the camera's z axis (predicted minus true depth), mm: a
    /// network that sees the part too small under some look puts it too far away.
    pub depth_bias_mm: f64,
    /// Mean ADD / diameter and recall of ADD < 0.1 diameter.
    pub add: [f64; 2],
    /// Mean ADD-S / diameter and recall of ADD-S < 0.1 diameter.
    pub add_s: [f64; 2],
    /// Recall at 5 deg and 5 mm.
    pub recall_5deg_5mm: f64,
    /// Recall at 2 deg and 2 mm.
    pub recall_2deg_2mm: f64,
    /// Milliseconds per image (batches of 32, the network alone; a crop network with its
    /// locator, and decoding and cropping the photographs).
    pub ms_per_image: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { v[v.len() / 2] }
}

/// Model points for ADD: up to `max` vertices of each artefact, spread evenly.
fn model_points(dir: &Path, data: &CachedDataset, max: usize) -> Result<Vec<(Vec<DVec3>, f64)>, NetError> {
    data.manifest
        .artefacts
        .iter()
        .map(|a| {
            let (mesh, _) = photopose_render::mesh::load_mesh(&dir.join(&a.file), &Default::default())
                .map_err(photopose_dataset::DatasetError::from)?;
            let mut pts: Vec<DVec3> = mesh.positions.iter().map(|p| p.as_dvec3()).collect();
            pts.sort_by(|a, b| a.to_array().partial_cmp(&b.to_array()).expect("finite"));
            pts.dedup();
            let step = pts.len().div_ceil(max).max(1);
            Ok((pts.into_iter().step_by(step).collect(), a.diameter_mm))
        })
        .collect()
}

/// A dataset as [`evaluate`] needs it for `model`: the images at its input, or only the
/// labels for a crop network (which reads each photograph itself).
pub fn load_for(model: &Predictor, dir: &Path) -> Result<CachedDataset, NetError> {
    let input = model.meta().model.input;
    Ok(if model.is_crop() { CachedDataset::labels_only(dir, input)? } else { CachedDataset::load(dir, input)? })
}

/// Evaluate on a split of a dataset (`None`: every sample, for a held-out test dataset).
pub fn evaluate(
    model: &Predictor,
    data: &CachedDataset,
    dir: &Path,
    split: Option<Split>,
    train_mean: Option<[f64; 6]>,
) -> Result<(EvalReport, Vec<(usize, crate::Prediction)>), NetError> {
    if data.spec != model.meta().model.input {
        return Err(NetError::file(dir, "the dataset was loaded at another size than the model's input"));
    }
    let idx: Vec<usize> = match split {
        Some(s) => data.split(s),
        None => (0..data.labels.len()).collect(),
    };
    if idx.is_empty() {
        return Err(NetError::file(dir, "no samples to evaluate"));
    }
    let points = model_points(dir, data, 1000)?;
    let mean = train_mean.unwrap_or_else(|| data.mean_target(&data.split(Split::Train)));
    let t0 = std::time::Instant::now();
    let mut preds = Vec::with_capacity(idx.len());
    for chunk in idx.chunks(32) {
        if model.is_crop() {
            // A crop network crops the photographs where its locator finds the part.
            let images = chunk
                .iter()
                .map(|&i| {
                    let p = dir.join(&data.labels[i].image);
                    image::open(&p).map_err(|e| NetError::file(&p, e.to_string()))
                })
                .collect::<Result<Vec<_>, _>>()?;
            preds.extend(chunk.iter().copied().zip(model.predict_batch(&images)?));
            continue;
        }
        let mut bytes = Vec::with_capacity(chunk.len() * data.spec.len());
        for &i in chunk {
            bytes.extend_from_slice(data.image_bytes(i));
        }
        preds.extend(chunk.iter().copied().zip(model.predict_inputs(&bytes, chunk.len())?));
    }
    let ms = t0.elapsed().as_secs_f64() * 1000.0 / idx.len() as f64;
    let n = idx.len() as f64;
    let (mut mae, mut phys, mut base) = ([0.0; 6], [0.0; 6], 0.0);
    let (mut rot, mut tra, mut add, mut adds) = (vec![], vec![], vec![], vec![]);
    let (mut r5, mut r2, mut add_ok, mut adds_ok) = (0.0, 0.0, 0.0, 0.0);
    let mut depth_bias = 0.0;
    let norm = &data.manifest.normalisation;
    let constant = norm.invert(&mean);
    for (i, p) in &preds {
        let l = &data.labels[*i];
        let e = norm.abs_errors(&p.six, &l.six);
        let e_mean = norm.abs_errors(&constant, &l.six);
        for d in 0..6 {
            mae[d] += e.normalised[d] / n;
            phys[d] += e.physical[d] / n;
            base += e_mean.normalised[d] / (6.0 * n);
        }
        let re = rotation_distance_deg(p.cam_from_model.rotation, l.cam_from_model.rotation);
        let te = p.cam_from_model.translation.distance(l.cam_from_model.translation);
        depth_bias += (p.cam_from_model.translation.z - l.cam_from_model.translation.z) / n;
        r5 += ((re < 5.0 && te < 5.0) as u8) as f64 / n;
        r2 += ((re < 2.0 && te < 2.0) as u8) as f64 / n;
        rot.push(re);
        tra.push(te);
        let (ai, _) = data.manifest.locate(l.id);
        let (pts, diam) = &points[ai];
        let moved: Vec<DVec3> = pts.iter().map(|q| p.cam_from_model.transform_point(*q)).collect();
        let truth: Vec<DVec3> = pts.iter().map(|q| l.cam_from_model.transform_point(*q)).collect();
        let a = moved.iter().zip(&truth).map(|(a, b)| a.distance(*b)).sum::<f64>() / pts.len() as f64;
        let s = truth
            .iter()
            .map(|t| moved.iter().map(|m| m.distance_squared(*t)).fold(f64::INFINITY, f64::min).sqrt())
            .sum::<f64>()
            / pts.len() as f64;
        add_ok += ((a < 0.1 * diam) as u8) as f64 / n;
        adds_ok += ((s < 0.1 * diam) as u8) as f64 / n;
        add.push(a / diam);
        adds.push(s / diam);
    }
    let report = EvalReport {
        images: idx.len(),
        mae_norm: mae,
        mae_norm_mean: mae.iter().sum::<f64>() / 6.0,
        mae_phys: phys,
        baseline_mae_norm_mean: base,
        rotation_error_deg: [rot.iter().sum::<f64>() / n, median(&mut rot)],
        translation_error_mm: [tra.iter().sum::<f64>() / n, median(&mut tra)],
        depth_bias_mm: depth_bias,
        add: [add.iter().sum::<f64>() / n, add_ok],
        add_s: [adds.iter().sum::<f64>() / n, adds_ok],
        recall_5deg_5mm: r5,
        recall_2deg_2mm: r2,
        ms_per_image: ms,
    };
    Ok((report, preds))
}

/// The report as Markdown.
pub fn markdown(r: &EvalReport, title: &str) -> String {
    let names = photopose_dataset::sample::SixDof::NAMES;
    let units = ["mm", "mm", "mm", "deg", "deg", "deg"];
    let mut s = format!("# {title}\n\n{} images, {:.2} ms per image.\n\n", r.images, r.ms_per_image);
    s += "| DOF | MAE (normalised) | MAE |\n|---|---|---|\n";
    for k in 0..6 {
        s += &format!("| {} | {:.4} | {:.3} {} |\n", names[k], r.mae_norm[k], r.mae_phys[k], units[k]);
    }
    s += &format!(
        "| **mean** | **{:.4}** | |\n\nPredicting the training mean instead: {:.4}.\n\n\
         | metric | value |\n|---|---|\n\
         | rotation error (mean / median) | {:.2} / {:.2} deg |\n\
         | translation error (mean / median) | {:.2} / {:.2} mm |\n\
         | depth bias (predicted - true z, mean) | {:+.2} mm |\n\
         | ADD / diameter (mean), recall < 0.1 d | {:.4}, {:.1} % |\n\
         | ADD-S / diameter (mean), recall < 0.1 d | {:.4}, {:.1} % |\n\
         | recall 5 deg 5 mm | {:.1} % |\n| recall 2 deg 2 mm | {:.1} % |\n",
        r.mae_norm_mean,
        r.baseline_mae_norm_mean,
        r.rotation_error_deg[0],
        r.rotation_error_deg[1],
        r.translation_error_mm[0],
        r.translation_error_mm[1],
        r.depth_bias_mm,
        r.add[0],
        100.0 * r.add[1],
        r.add_s[0],
        100.0 * r.add_s[1],
        100.0 * r.recall_5deg_5mm,
        100.0 * r.recall_2deg_2mm
    );
    s
}

/// BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`; scene and obj id = artefact
/// index + 1, as `photopose dataset export-bop` numbers them).
pub fn bop_csv(data: &CachedDataset, preds: &[(usize, crate::Prediction)]) -> String {
    let mut s = String::from("scene_id,im_id,obj_id,score,R,t,time\n");
    for (i, p) in preds {
        let l = &data.labels[*i];
        let (ai, _) = data.manifest.locate(l.id);
        let r = p.cam_from_model.rotation_row_major().map(|v| format!("{v:.6}")).join(" ");
        let t = p.cam_from_model.translation;
        s += &format!("{},{},{},1.0,{r},{:.4} {:.4} {:.4},{:.6}\n", ai + 1, l.id, ai + 1, t.x, t.y, t.z, p.seconds);
    }
    s
}

/// One test set of a robustness report.
#[derive(Debug, Clone, Serialize)]
pub struct RobustnessRow {
    /// The set's name (`in-domain` for the first).
    pub name: String,
    /// Its folder.
    pub dir: String,
    /// The evaluation on every sample of it.
    pub report: EvalReport,
    /// Its MAE (normalised) over the first set's.
    pub mae_ratio: f64,
}

/// Evaluate `model` on every sample of each set; the first is the in-domain reference, and
/// the constant baseline of every row predicts the first set's mean label (so a network
/// worse than a constant on a shifted set shows as MAE above the baseline).
pub fn robustness(model: &Predictor, sets: &[(String, std::path::PathBuf)]) -> Result<Vec<RobustnessRow>, NetError> {
    Ok(robustness_with_predictions(model, sets)?.into_iter().map(|(row, _)| row).collect())
}

/// Predictions on a set: sample index in its labels, prediction.
pub type IndexedPredictions = Vec<(usize, crate::Prediction)>;

/// [`robustness`], each row with the predictions it was computed from, for a refinement of
/// them.
pub fn robustness_with_predictions(
    model: &Predictor,
    sets: &[(String, std::path::PathBuf)],
) -> Result<Vec<(RobustnessRow, IndexedPredictions)>, NetError> {
    let Some((_, first)) = sets.first() else {
        return Err(photopose_io::Invalid::new("sets", "robustness: give at least the in-domain test set").into());
    };
    let mut data = load_for(model, first)?;
    let mean = data.mean_target(&(0..data.labels.len()).collect::<Vec<_>>());
    let mut rows: Vec<(RobustnessRow, IndexedPredictions)> = Vec::new();
    for (k, (name, dir)) in sets.iter().enumerate() {
        if k > 0 {
            data = load_for(model, dir)?;
        }
        let (report, preds) = evaluate(model, &data, dir, None, Some(mean))?;
        let mae_ratio = rows.first().map_or(1.0, |(r, _)| report.mae_norm_mean / r.report.mae_norm_mean);
        rows.push((RobustnessRow { name: name.clone(), dir: dir.display().to_string(), report, mae_ratio }, preds));
    }
    Ok(rows)
}

/// The columns of the robustness table, in [`robustness_cells`]' order.
pub const ROBUSTNESS_COLUMNS: [&str; 8] = [
    "test images",
    "images",
    "MAE (normalised)",
    "x in-domain",
    "constant baseline",
    "rotation error mean (deg)",
    "translation error mean (mm)",
    "depth bias (mm)",
];

/// One row's cells of the robustness table.
pub fn robustness_cells(r: &RobustnessRow) -> Vec<String> {
    let e = &r.report;
    vec![
        r.name.clone(),
        e.images.to_string(),
        format!("{:.4}", e.mae_norm_mean),
        format!("{:.2}", r.mae_ratio),
        format!("{:.4}", e.baseline_mae_norm_mean),
        format!("{:.1}", e.rotation_error_deg[0]),
        format!("{:.1}", e.translation_error_mm[0]),
        format!("{:+.1}", e.depth_bias_mm),
    ]
}

/// A Markdown table of `head` and the rows of cells.
pub fn markdown_table(head: &[&str], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
    let mut s = line(&head.iter().map(|h| h.to_string()).collect::<Vec<_>>());
    s += &format!("|{}\n", "---|".repeat(head.len()));
    for r in rows {
        s += &line(&r);
    }
    s
}

/// The robustness report as a Markdown table.
pub fn robustness_markdown(rows: &[RobustnessRow]) -> String {
    markdown_table(&ROBUSTNESS_COLUMNS, rows.iter().map(robustness_cells))
}
