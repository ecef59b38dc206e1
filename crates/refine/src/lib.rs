//! Model-based 6-DOF pose refinement of a CAD part in a photograph.
//!
//! Given a triangle mesh (mm), a calibrated [`Camera`](photopose_render::Camera) (distortion
//! included) and an initial `cam_from_model` (from the network, a user or a previous frame),
//! [`Refiner::refine`] finds the pose whose silhouette best separates the part's colours from
//! its surroundings in the photograph. The method is region-based (in the family of SRT3D /
//! ICG): correspondence lines along the projected contour normals, per-pixel foreground
//! probabilities from colour histograms, a smoothed-step likelihood of the contour position
//! on each line, and a damped Gauss-Newton step on se(3), coarse to fine over an image
//! pyramid. It works on geometry and colour statistics, not learned appearance, so it needs
//! neither a GPU nor libtorch.
//!
//! Modules, in the order a frame flows through them:
//! - [`silhouette`]: CPU rasteriser of the mesh's silhouette and depth in a virtual pinhole
//!   view around the part; contour points with 3D model points and normals.
//! - [`pyramid`]: the photograph as linear RGB floats at strides 1, 2, 4, ...
//! - [`histogram`]: foreground / background colour histograms, pixel posteriors.
//! - [`lines`]: correspondence lines and the contour-position distribution on each.
//! - [`refiner`]: options, the optimisation, hypotheses, uncertainty, the result.
//! - [`overlay`]: drawing contours on a photograph.
//! - [`bop`]: reading BOP test scenes (images, `cam_K`, ground truth, PLY models).
//! - [`eval`]: pose errors (ADD, ADD-S, rotation, translation) and seeded start perturbations.

pub mod bop;
mod error;
pub mod eval;
pub mod histogram;
pub mod lines;
pub mod overlay;
pub mod pyramid;
pub mod refiner;
pub mod silhouette;

pub use error::RefineError;
pub use refiner::{Options, Refined, Refiner, Sigma};
