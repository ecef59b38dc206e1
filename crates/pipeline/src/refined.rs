//! The network followed by refinement, evaluated: each prediction on a photopose test set
//! refined against its full-resolution image (`photopose eval --refine`), and the robustness
//! report with the refined errors beside the network's (`photopose robustness --refine`),
//! so that a shifted look is measured where it counts, on the final pose.

use std::path::{Path, PathBuf};

use photopose_net::eval::{RobustnessRow, robustness_with_predictions};
use photopose_net::{Prediction, Predictor};
use photopose_refine::eval::{Case, EvalSpec, InstanceResult, Perturbation, Summary, dataset_cases};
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

/// One row of the pipeline's robustness report.
#[derive(Debug, Clone, Serialize)]
pub struct RobustnessEntry {
    /// The network's figures on the set.
    #[serde(flatten)]
    pub network: RobustnessRow,
    /// The refined errors (with refinement).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined: Option<Summary>,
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
                Some(o) => Some(Summary::of(&refine_predictions(dir, &preds, o)?.1)),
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
