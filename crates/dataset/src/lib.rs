//! photopose-dataset: the rig, its stage sampling, the bundled artefacts, dataset generation on
//! disk (resumable, sharded, verified) and BOP export.

pub mod artefacts;
pub mod bop;
pub mod crop;
#[cfg(feature = "gpu")]
pub mod external;
#[cfg(feature = "gpu")]
pub mod generate;
pub mod loader;
pub mod preview;
pub mod randomise;
pub mod resting;
pub mod rig;
pub mod sample;
#[cfg(feature = "gpu")]
pub mod scene;
pub mod seeded;
pub mod store;

use std::path::PathBuf;

/// Errors of rig files, datasets and exports; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A rig or dataset file is malformed.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A camera file.
    #[error(transparent)]
    Camera(#[from] photopose_render::camera::CameraError),
    /// A mesh file.
    #[error(transparent)]
    Mesh(#[from] photopose_render::mesh::MeshError),
    /// A surface or map file.
    #[error(transparent)]
    Surface(#[from] photopose_texture::SurfaceError),
    /// Rendering.
    #[cfg(feature = "gpu")]
    #[error(transparent)]
    Gpu(#[from] photopose_render::gpu::GpuError),
}
