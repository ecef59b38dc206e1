//! photopose-pipeline: the flows that chain several photopose crates end to end, so that
//! the CLI only parses flags and shows progress.
//!
//! - [`demo`]: a dataset of the bundled artefacts on the default rig, a network trained on
//!   it, evaluation on held-out images, and a report; every stage resumes.
//! - [`refined`]: a network's predictions refined and evaluated (`eval --refine`), and the
//!   robustness report with the refined errors (`robustness --refine`).
//! - [`report`]: Markdown reports turned into self-contained HTML pages.

pub mod demo;
pub mod refined;
pub mod report;

/// Errors of a pipeline: those of the crates it chains, and its own files.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A dataset problem (rig, generation, loading).
    #[error(transparent)]
    Dataset(#[from] photopose_dataset::DatasetError),
    /// A network problem (training, prediction, evaluation, overlays).
    #[error(transparent)]
    Net(#[from] photopose_net::NetError),
    /// A refinement that could not run (its cases, images or options).
    #[error(transparent)]
    Refine(#[from] photopose_refine::RefineError),
    /// A mesh that could not be read.
    #[error(transparent)]
    Mesh(#[from] photopose_render::MeshError),
    /// A camera that could not be built or scaled.
    #[error(transparent)]
    Camera(#[from] photopose_render::CameraError),
    /// A file of the pipeline's own that could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

impl PipelineError {
    fn file(path: &std::path::Path, message: impl std::fmt::Display) -> Self {
        Self::File { path: path.display().to_string(), message: message.to_string() }
    }
}
