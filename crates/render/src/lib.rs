//! photopose-render: the geometry every label depends on, and the renderer.
//!
//! - [`camera`]: intrinsics, distortion models, projection, calibration file formats.
//! - [`pose`]: rigid transforms (`b_from_a`) and rotation representations.
//! - [`mesh`]: CAD mesh import and derived properties.
//! - [`lens`]: the undistorted view and lens table for rendering distorted cameras.
//! - [`sensor`]: the sensor model's parameters.
//! - [`output`]: writing colour, depth (EXR, BOP PNG), masks and normals atomically.
//! - `gpu` (feature `gpu`, default on): the headless wgpu renderer.
//!
//! Units are millimetres; the camera frame is OpenCV's (x right, y down, z forward).

pub mod camera;
pub mod lens;
pub mod mesh;
pub mod output;
pub mod pose;
pub mod sensor;

#[cfg(feature = "gpu")]
pub mod gpu;

/// Shadow maps one frame of the renderer draws: light 0's and, with `point_shadows`, one per
/// point light after it (a ring of up to 16 lamps). Outside the `gpu` feature, so that rig
/// checks without the renderer refuse what it cannot draw.
pub const MAX_SHADOW_MAPS: usize = 17;
/// Point lights after light 0 that the renderer's `point_shadows` can shadow: one map each.
pub const MAX_POINT_SHADOWS: usize = MAX_SHADOW_MAPS - 1;

pub use camera::{Camera, CameraError, Distortion, DistortionModel};
pub use mesh::{Mesh, MeshError, MeshProperties};
pub use pose::{EulerAngles, Isometry3};
