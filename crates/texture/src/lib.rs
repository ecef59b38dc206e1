//! photopose-texture: measured and synthetic surface topography, in pure Rust.
//!
//! - [`surface`]: height maps with their sampling (heights in µm, pitch in mm), form
//!   removal, hole filling.
//! - [`formats`]: readers for X3P, SUR, SDF, text grids, PNG/TIFF and EXR height maps.
//! - [`iso`]: ISO 25178-2 areal field parameters.
//! - [`spectrum`]: spectral peaks and radial profile; tileable synthesis that keeps them.
//! - [`pbf`]: the laser powder bed fusion surface model (up-skin, walls, down-skin).
//! - [`maps`]: albedo, roughness and normal maps from height maps; saving them.
//! - [`synth`]: synthesis end to end (`photopose texture synth`).

pub mod formats;
pub mod iso;
pub mod maps;
pub mod pbf;
pub mod spectrum;
pub mod surface;
pub mod synth;

pub use surface::{Surface, SurfaceError};
