//! Workspace integration tests: one target, shared helpers in `common`.
//!
//! Real input files come from `PHOTOPOSE_TEST_DATA` (default: `../shared/data` next to the
//! repository).

mod cameras;
mod cli;
mod common;
mod datasets;
mod e2e;
mod gpu;
mod hostile;
mod meshes;
mod net;
mod refine;
mod render;
mod surfaces;
