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

pub use camera::{Camera, CameraError, Distortion, DistortionModel};
pub use mesh::{Mesh, MeshError, MeshProperties};
pub use pose::{EulerAngles, Isometry3};
