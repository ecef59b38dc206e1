//! photopose-net: pose-regression networks on libtorch (through tch).
//!
//! - [`model`]: the paper's CNN family (simple/residual blocks, 1-2 dense layers), LogCosh.
//! - [`bundle`]: the self-describing model bundle and its persistence; targets per head;
//!   a crop network's locator.
//! - [`config`]: training settings and the `[model]`/`[train]` config file.
//! - [`log`]: the per-epoch log and the report a run ends with.
//! - [`average`]: the moving average of the weights that training can validate and keep.
//! - [`train`]: training with early stopping, logs, checkpoints, resume.
//! - [`sweep`]: the paper's Table 1, trained on one dataset.
//! - [`predict`]: the embeddable [`Predictor`] (whole-image or crop networks).
//! - [`plot`]: training curves.
//! - [`runtime`]: what libtorch this process runs on (version, threads, devices).

pub mod average;
pub mod bundle;
pub mod config;
pub mod eval;
pub mod log;
pub mod model;
pub mod optim;
pub mod overlay;
pub mod plot;
pub mod predict;
pub mod runtime;
pub mod sweep;
pub mod train;

pub use predict::{Precision, Prediction, Predictor, PredictorOptions};

pub use runtime::{LibtorchInfo, libtorch_info};

/// Errors of the network crate.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// An error from libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// A file that could not be read or written, or holds something wrong.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A dataset problem.
    #[error(transparent)]
    Dataset(#[from] photopose_dataset::DatasetError),
    /// An argument of a call is invalid (an image of the wrong size, a byte count); it
    /// names the field.
    #[error(transparent)]
    Invalid(#[from] photopose_io::Invalid),
    /// A previous prediction panicked while holding the network.
    #[error("the predictor is unusable: a previous prediction panicked")]
    Poisoned,
}

impl NetError {
    /// A file error.
    pub fn file(path: impl AsRef<std::path::Path>, message: impl Into<String>) -> Self {
        Self::File { path: path.as_ref().display().to_string(), message: message.into() }
    }
}
