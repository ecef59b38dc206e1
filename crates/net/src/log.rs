//! What a training run records: one [`EpochLog`] per epoch (written as `log.jsonl` and
//! `log.csv`), and the [`TrainReport`] it ends with.

use std::path::Path;

use photopose_dataset::sample::SixDof;
use photopose_dataset::store::write_atomic;
use serde::{Deserialize, Serialize};

use crate::NetError;

/// One epoch of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based.
    pub epoch: usize,
    /// Mean training LogCosh.
    pub train_loss: f64,
    /// Validation LogCosh.
    pub val_loss: f64,
    /// Validation MAE per DOF, normalised (x, y, z, pitch, roll, yaw).
    pub mae_norm: [f64; 6],
    /// Mean of `mae_norm` (the paper's "prediction MAE").
    pub mae_norm_mean: f64,
    /// Validation MAE per DOF in mm and degrees (angles wrapped to +-180).
    pub mae_phys: [f64; 6],
    /// Seconds of the epoch (training and validation).
    pub seconds: f64,
    /// Training images per second.
    pub train_images_per_s: f64,
    /// The learning rate the epoch trained at (0 in logs written before it was recorded).
    #[serde(default)]
    pub lr: f64,
}

/// What a training run ended with.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// Trainable parameters.
    pub parameters: i64,
    /// Epochs in the log.
    pub epochs: usize,
    /// Best epoch (its weights are in `bundle/`).
    pub best_epoch: usize,
    /// Its log line.
    pub best: EpochLog,
    /// Whether early stopping ended it.
    pub early_stopped: bool,
    /// Epochs resumed from an earlier run.
    pub resumed_from: usize,
    /// Mean wall time of the logged epochs, s.
    pub seconds_per_epoch: f64,
    /// What was added to the translation outputs of the saved weights (output units:
    /// normalised, or crop-relative for a crop network); zeros without
    /// `calibrate_translation`.
    pub translation_shift: [f64; 3],
}

/// Write the whole log as `log.jsonl` and `log.csv` in `out` (each atomically).
pub(crate) fn write_logs(out: &Path, epochs: &[EpochLog]) -> Result<(), NetError> {
    let mut jsonl = Vec::new();
    for e in epochs {
        serde_json::to_writer(&mut jsonl, e).expect("serialisable");
        jsonl.push(b'\n');
    }
    write_atomic(&out.join("log.jsonl"), &jsonl).map_err(|e| NetError::file(out, e.to_string()))?;
    let names = SixDof::NAMES;
    let mut csv = format!(
        "epoch,train_loss,val_loss,mae_norm_mean,{},{},seconds,train_images_per_s,lr\n",
        names.map(|n| format!("mae_norm_{n}")).join(","),
        ["x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg", "yaw_deg"].map(|n| format!("mae_{n}")).join(",")
    );
    for e in epochs {
        csv += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            e.epoch,
            e.train_loss,
            e.val_loss,
            e.mae_norm_mean,
            e.mae_norm.map(|v| v.to_string()).join(","),
            e.mae_phys.map(|v| v.to_string()).join(","),
            e.seconds,
            e.train_images_per_s,
            e.lr
        );
    }
    write_atomic(&out.join("log.csv"), csv.as_bytes()).map_err(|e| NetError::file(out, e.to_string()))
}
