//! photopose-net: pose-regression networks on libtorch (through tch).
//!
//! - [`runtime`]: what libtorch this process runs on (version, threads, devices).

pub mod runtime;

pub use runtime::{LibtorchInfo, libtorch_info};

/// Errors of the network crate.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// An error from libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// A file that could not be read or written.
    #[error("{path}: {message}")]
    File { path: String, message: String },
}
