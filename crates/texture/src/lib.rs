//! photopose-texture: measured and synthetic surface topography, in pure Rust.
//!
//! - [`surface`]: height maps with their sampling (heights in µm, pitch in mm), readers for
//!   measurement formats, form removal.
//! - [`formats`]: readers for X3P, SUR, SDF, text grids, PNG/TIFF and EXR height maps.
//! - [`iso`]: ISO 25178-2 areal field parameters.
//! - [`spectrum`]: spectral peaks and radial profile; tileable synthesis that keeps them.

pub mod formats;
pub mod iso;
pub mod maps;
pub mod pbf;
pub mod spectrum;
pub mod surface;

pub use surface::{Surface, SurfaceError};
