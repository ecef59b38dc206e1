//! The network followed by refinement, evaluated: each prediction on a photopose test set
//! refined against its full-resolution image (`photopose eval --refine`), and the robustness
//! report with the refined errors beside the network's (`photopose robustness --refine`),
//! so that a shifted look is measured where it counts, on the final pose.

use std::path::{Path, PathBuf};

use photopose_net::eval::{RobustnessRow, robustness_with_predictions};
use photopose_net::{Prediction, Predictor};
use photopose_refine::eval::{Case, EvalSpec, InstanceResult, Perturbation, dataset_cases, median};
use serde::Serialize;

use crate::PipelineError;

/// Refine each of `preds` (sample index in the dataset's labels, prediction) on the
/// photopose dataset `dir`, starting from the network's pose; the cases (in the order of
/// `preds`) and their results.
pub fn refine_predictions(
    dir: &Path,
    preds: &[(usize, Prediction)],
    options: &photopose_refine::Options,
) -> Result<(Vec<Case>, Vec<InstanceResult>), PipelineError> {
    let all = dataset_cases(dir, None, 0.0, &[])?;
    let cases = preds
        .iter()
        .map(|(i, p)| {
            let case = all.get(*i).ok_or_else(|| {
                PipelineError::file(dir, format!("prediction for sample {i}, but the dataset has {}", all.len()))
            })?;
            Ok(Case { start: Some(p.cam_from_model), ..case.clone() })
        })
        .collect::<Result<Vec<_>, PipelineError>>()?;
    let spec = EvalSpec {
        perturbation: Perturbation { rotation_deg: 0.0, offset_mm: 0.0, los_mm: 0.0 },
        seed: 0,
        options: options.clone(),
        max_model_points: 1000,
    };
    let results = photopose_refine::eval::evaluate(&cases, &spec)?;
    Ok((cases, results))
}

/// The refined errors on one test set.
#[derive(Debug, Clone, Serialize)]
pub struct RefinedSummary {
    /// Instances refined.
    pub n: usize,
    /// Share of results within 1 mm and 0.5 degrees of the truth.
    pub within_1mm_05deg: f64,
    /// Share of results with ADD below a tenth of the diameter.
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

impl RefinedSummary {
    /// Summarise refinement results.
    pub fn of(results: &[InstanceResult]) -> Self {
        let n = results.len();
        let share =
            |f: &dyn Fn(&InstanceResult) -> bool| results.iter().filter(|r| f(r)).count() as f64 / n.max(1) as f64;
        let med = |f: &dyn Fn(&InstanceResult) -> f64| median(results.iter().map(f).collect());
        Self {
            n,
            within_1mm_05deg: share(&|r| r.within_1mm()),
            add_01d: share(&|r| r.add_after < 0.1 * r.diameter),
            median_rotation_deg: med(&|r| r.after.rotation_deg),
            median_across_mm: med(&|r| r.after.across_mm),
            median_along_mm: med(&|r| r.after.along_mm.abs()),
            converged: share(&|r| r.converged),
        }
    }
}

/// One row of the pipeline's robustness report.
#[derive(Debug, Clone, Serialize)]
pub struct RobustnessEntry {
    /// The network's figures on the set.
    #[serde(flatten)]
    pub network: RobustnessRow,
    /// The refined errors (with refinement).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined: Option<RefinedSummary>,
}

/// The robustness report of `model` over `sets` (the first in-domain; see
/// [`photopose_net::eval::robustness`]); with `refine`, every prediction is also refined
/// with `options` and each row carries the refined errors.
pub fn robustness(
    model: &Predictor,
    sets: &[(String, PathBuf)],
    refine: Option<&photopose_refine::Options>,
) -> Result<Vec<RobustnessEntry>, PipelineError> {
    let rows = robustness_with_predictions(model, sets)?;
    rows.into_iter()
        .zip(sets)
        .map(|((network, preds), (_, dir))| {
            let refined = match refine {
                Some(o) => Some(RefinedSummary::of(&refine_predictions(dir, &preds, o)?.1)),
                None => None,
            };
            Ok(RobustnessEntry { network, refined })
        })
        .collect()
}

/// The report as a Markdown table: the network's columns, then the refined ones where the
/// rows have them.
pub fn robustness_markdown(rows: &[RobustnessEntry]) -> String {
    let refined = rows.iter().any(|r| r.refined.is_some());
    let mut head: Vec<&str> = photopose_net::eval::ROBUSTNESS_COLUMNS.to_vec();
    if refined {
        head.extend(REFINED_COLUMNS);
    }
    let body = rows.iter().map(|r| {
        let mut cells = photopose_net::eval::robustness_cells(&r.network);
        match (&r.refined, refined) {
            (Some(f), _) => cells.extend([
                format!("{:.1} %", 100.0 * f.within_1mm_05deg),
                format!("{:.1} %", 100.0 * f.add_01d),
                format!("{:.3}", f.median_rotation_deg),
                format!("{:.3}", f.median_across_mm),
                format!("{:.3}", f.median_along_mm),
                format!("{:.1} %", 100.0 * f.converged),
            ]),
            (None, true) => cells.extend(REFINED_COLUMNS.map(|_| String::new())),
            (None, false) => {}
        }
        cells
    });
    photopose_net::eval::markdown_table(&head, body)
}

/// The refined columns of [`robustness_markdown`].
const REFINED_COLUMNS: [&str; 6] =
    ["refined: within 1 mm, 0.5 deg", "ADD < 0.1 d", "median deg", "median mm across", "median mm along", "converged"];
