//! Camera models: intrinsics, lens distortion, projection and undistortion.
//!
//! Conventions (the same as OpenCV's):
//! - Camera frame: x right, y down, z forward (optical axis). Units: millimetres.
//! - Pixel coordinates: the *centre* of the top-left pixel is (0, 0); the image spans
//!   [-0.5, width - 0.5] x [-0.5, height - 0.5].
//! - Distortion acts on normalised coordinates (x/z, y/z), then `u = fx * x_d + cx`.
//!
//! All distortion models share one parameter vector in OpenCV's order
//! `(k1, k2, p1, p2, k3, k4, k5, k6)`; the [`MODELS`] table says which of the eight each
//! model uses. Evaluation is a single formula for all models (unused terms are zero), so
//! there is exactly one implementation of the mapping to test.

mod io;

pub use io::{CameraFile, CameraFormat, format_camera, load_camera, load_cameras, parse_cameras, save_camera};

use glam::{DMat2, DMat3, DVec2, DVec3};
use photopose_io::limits;
use serde::{Deserialize, Serialize};

/// Errors of camera construction, projection and undistortion.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// Parameters that describe no valid camera.
    #[error("invalid camera: {0}")]
    Invalid(String),
    /// The point lies on or behind the camera plane (z <= 0).
    #[error("point {0:?} is not in front of the camera (z <= 0)")]
    BehindCamera(DVec3),
    /// The distortion model cannot be inverted at this pixel.
    #[error(
        "distortion is not invertible at pixel ({u:.3}, {v:.3}): it lies outside the region where the lens model is one-to-one"
    )]
    NotInvertible { u: f64, v: f64 },
    /// The point is farther off axis than the lens model is one-to-one.
    #[error("point {0:?} lies beyond the field where the lens model is one-to-one")]
    BeyondFold(DVec3),
    /// A calibration file could not be read or parsed.
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

/// The lens distortion models, in the table order of [`MODELS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// No distortion.
    Pinhole,
    /// OpenCV's 5-term Brown-Conrady ("plumb bob"): k1, k2, p1, p2, k3.
    BrownConrady,
    /// OpenCV's rational 8-term model: k1, k2, p1, p2, k3, k4, k5, k6.
    Rational,
}

/// One row of the model table.
#[derive(Debug, Clone, Copy)]
pub struct ModelDef {
    /// The model.
    pub model: DistortionModel,
    /// The name used in photopose files.
    pub name: &'static str,
    /// The names of the parameters the model uses, in order; they are always a prefix of
    /// [`PARAM_NAMES`].
    pub params: &'static [&'static str],
}

/// The names of the eight distortion slots, in OpenCV's fixed order.
pub const PARAM_NAMES: [&str; 8] = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"];

/// The table of distortion models (COLMAP-style: one definition each, fixed parameter order).
pub const MODELS: [ModelDef; 3] = [
    ModelDef { model: DistortionModel::Pinhole, name: "pinhole", params: &[] },
    ModelDef { model: DistortionModel::BrownConrady, name: "brown_conrady", params: &["k1", "k2", "p1", "p2", "k3"] },
    ModelDef {
        model: DistortionModel::Rational,
        name: "rational",
        params: &["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
    },
];

impl DistortionModel {
    /// This model's row of [`MODELS`].
    pub fn def(self) -> &'static ModelDef {
        MODELS.iter().find(|d| d.model == self).expect("every model has a table row")
    }
    /// Number of parameters the model uses.
    pub fn num_params(self) -> usize {
        self.def().params.len()
    }
    /// The model with this photopose name.
    pub fn from_name(name: &str) -> Option<Self> {
        MODELS.iter().find(|d| d.name == name).map(|d| d.model)
    }
    /// The smallest model that holds an OpenCV coefficient vector of this length
    /// (0, 4, 5 or 8 coefficients).
    pub fn for_opencv_len(n: usize) -> Option<Self> {
        match n {
            0 => Some(Self::Pinhole),
            4 | 5 => Some(Self::BrownConrady),
            8 => Some(Self::Rational),
            _ => None,
        }
    }
}

/// Lens distortion: a model and its coefficients in OpenCV order
/// `(k1, k2, p1, p2, k3, k4, k5, k6)`; slots the model does not use are zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distortion {
    model: DistortionModel,
    coeffs: [f64; 8],
}

impl Default for Distortion {
    fn default() -> Self {
        Self::none()
    }
}

impl Distortion {
    /// No distortion.
    pub const fn none() -> Self {
        Self { model: DistortionModel::Pinhole, coeffs: [0.0; 8] }
    }
    /// Build from a model and exactly its parameters (see [`MODELS`]).
    pub fn new(model: DistortionModel, params: &[f64]) -> Result<Self, CameraError> {
        let n = model.num_params();
        if params.len() != n {
            return Err(CameraError::Invalid(format!(
                "model {} takes {} parameters ({}), got {}",
                model.def().name,
                n,
                model.def().params.join(", "),
                params.len()
            )));
        }
        if let Some(p) = params.iter().find(|p| !p.is_finite()) {
            return Err(CameraError::Invalid(format!("distortion parameter {p} is not finite")));
        }
        let mut coeffs = [0.0; 8];
        coeffs[..n].copy_from_slice(params);
        Ok(Self { model, coeffs })
    }
    /// Build from an OpenCV coefficient vector of length 0, 4, 5 or 8.
    pub fn from_opencv(coeffs: &[f64]) -> Result<Self, CameraError> {
        let model = DistortionModel::for_opencv_len(coeffs.len()).ok_or_else(|| {
            CameraError::Invalid(format!(
                "{} distortion coefficients; supported are 0, 4, 5 (k1 k2 p1 p2 [k3]) or 8 (rational)",
                coeffs.len()
            ))
        })?;
        let mut params = coeffs.to_vec();
        params.resize(model.num_params(), 0.0);
        Self::new(model, &params)
    }
    /// Brown-Conrady (plumb bob) from its five coefficients.
    pub fn brown_conrady(k1: f64, k2: f64, p1: f64, p2: f64, k3: f64) -> Self {
        Self { model: DistortionModel::BrownConrady, coeffs: [k1, k2, p1, p2, k3, 0.0, 0.0, 0.0] }
    }
    /// The model.
    pub fn model(&self) -> DistortionModel {
        self.model
    }
    /// The model's parameters (a prefix of the eight OpenCV slots).
    pub fn params(&self) -> &[f64] {
        &self.coeffs[..self.model.num_params()]
    }
    /// All eight coefficients in OpenCV order.
    pub fn coeffs(&self) -> [f64; 8] {
        self.coeffs
    }
    /// Whether every coefficient is zero (the mapping is the identity).
    pub fn is_identity(&self) -> bool {
        self.coeffs.iter().all(|c| *c == 0.0)
    }

    /// Apply distortion to a normalised point (x/z, y/z).
    #[inline]
    pub fn distort(&self, p: DVec2) -> DVec2 {
        // One formula: inlined, the unused Jacobian terms are optimised away.
        self.distort_with_jacobian(p).0
    }

    /// The distorted point and the Jacobian d(distorted)/d(undistorted).
    #[inline]
    pub fn distort_with_jacobian(&self, p: DVec2) -> (DVec2, DMat2) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.coeffs;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        let dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // d num / d r2
        let dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2);
        let radial = num / den;
        let dradial = (dnum * den - num * dden) / (den * den); // d radial / d r2
        let d = DVec2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        );
        // d r2/dx = 2x, d r2/dy = 2y
        let dxdx = radial + x * dradial * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
        let dxdy = x * dradial * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
        let dydx = y * dradial * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
        let dydy = radial + y * dradial * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
        // glam matrices are column-major: columns are d/dx and d/dy.
        (d, DMat2::from_cols(DVec2::new(dxdx, dydx), DVec2::new(dxdy, dydy)))
    }
}

/// The lens-model walks go out to this undistorted, normalised radius (84 degrees off axis:
/// far enough for any lens the model describes), in this many steps, in this many evenly
/// spaced directions.
const WALK_RADIUS: f64 = 10.0;
const WALK_STEPS: usize = 4000;
const WALK_DIRECTIONS: usize = 32;

fn walk_directions() -> impl Iterator<Item = DVec2> {
    (0..WALK_DIRECTIONS).map(|k| {
        let a = k as f64 * std::f64::consts::TAU / WALK_DIRECTIONS as f64;
        DVec2::new(a.cos(), a.sin())
    })
}

/// What a walk out along one direction of the lens model found ([`Camera::walk`]).
enum Walk {
    /// A distorted point left the region of interest while the mapping still grew.
    Left,
    /// The mapping stopped growing (or its Jacobian turned) at undistorted radius `r`;
    /// `radial` is the last distorted radius that grew.
    Fold { r: f64, radial: f64 },
    /// The walk reached its end without leaving or folding.
    Reached,
}

/// A calibrated camera: image size, pinhole intrinsics and lens distortion.
///
/// Intrinsics follow OpenCV: `u = fx * x_d + cx`, `v = fy * y_d + cy`, with the centre of
/// the top-left pixel at (0, 0). Focal lengths and principal point are in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (OpenCV convention).
    pub cx: f64,
    /// Principal point y, pixels (OpenCV convention).
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl Camera {
    /// A camera, validated (positive size and focal lengths, finite values).
    pub fn new(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        distortion: Distortion,
    ) -> Result<Self, CameraError> {
        let cam = Self { width, height, fx, fy, cx, cy, distortion };
        cam.validate()?;
        Ok(cam)
    }

    /// A distortion-free camera.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self, CameraError> {
        Self::new(width, height, fx, fy, cx, cy, Distortion::none())
    }

    /// Check the parameters describe a usable camera.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::Invalid(format!("image size {}x{} is empty", self.width, self.height)));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(CameraError::Invalid(format!("{name} = {v} is not finite")));
            }
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(CameraError::Invalid(format!(
                "focal lengths must be positive (fx = {}, fy = {})",
                self.fx, self.fy
            )));
        }
        if self.distortion.coeffs.iter().any(|c| !c.is_finite()) {
            return Err(CameraError::Invalid("distortion coefficients must be finite".into()));
        }
        let side = self.width.max(self.height) as u64;
        limits::check_limit("image side", side, "MAX_IMAGE_SIDE").map_err(|e| CameraError::Invalid(e.to_string()))?;
        limits::check_limit("image_width x image_height", self.width as u64 * self.height as u64, "MAX_IMAGE_PIXELS")
            .map_err(|e| CameraError::Invalid(e.to_string()))?;
        self.check_no_fold()
    }

    /// The undistorted (normalised) radius up to which the lens model is one-to-one in
    /// every direction: the smallest radius, over 32 directions, where the distorted radius
    /// stops growing (`f64::INFINITY` for a pinhole, 10 at most otherwise). Points farther
    /// off axis have no meaningful projection: the model folds them back over the image.
    pub fn max_valid_radius(&self) -> f64 {
        if self.distortion.is_identity() {
            return f64::INFINITY;
        }
        let mut best = WALK_RADIUS;
        for dir in walk_directions() {
            if let Walk::Fold { r, .. } = self.walk(dir, WALK_RADIUS, WALK_STEPS, |_| false) {
                best = best.min(r - WALK_RADIUS / WALK_STEPS as f64);
            }
        }
        best
    }

    /// Walk the lens model out from the principal axis along `dir` in `steps` steps up to
    /// the undistorted radius `r_max`, until `leaves` says a distorted point is off the
    /// region of interest (while still growing) or the mapping folds.
    fn walk(&self, dir: DVec2, r_max: f64, steps: usize, leaves: impl Fn(DVec2) -> bool) -> Walk {
        let mut prev = 0.0;
        for i in 1..=steps {
            let r = r_max * i as f64 / steps as f64;
            let (d, j) = self.distortion.distort_with_jacobian(dir * r);
            let radial = d.dot(dir);
            if leaves(d) && d.is_finite() && radial > prev {
                return Walk::Left;
            }
            if !(j.determinant() > 0.0) || !(radial > prev) {
                return Walk::Fold { r, radial: prev };
            }
            prev = radial;
        }
        Walk::Reached
    }

    /// Project like [`Camera::project`], but refuse points beyond
    /// [`Camera::max_valid_radius`] (pass it in: computing it walks the lens model).
    pub fn project_within(&self, p_cam: DVec3, max_radius: f64) -> Result<DVec2, CameraError> {
        if p_cam.z > 0.0 && DVec2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z).length() > max_radius {
            return Err(CameraError::BeyondFold(p_cam));
        }
        self.project(p_cam)
    }

    /// Refuse a lens model that is not one-to-one over the image: walking outwards from the
    /// principal axis in 32 directions, the distorted radius must grow (and the Jacobian stay
    /// positive) until the point leaves the image. The error gives the radius of the fold.
    fn check_no_fold(&self) -> Result<(), CameraError> {
        if self.distortion.is_identity() {
            return Ok(());
        }
        let (w, h) = (self.width as f64, self.height as f64);
        let inside = |d: DVec2| {
            let (u, v) = (self.fx * d.x + self.cx, self.fy * d.y + self.cy);
            (-0.5..=w - 0.5).contains(&u) && (-0.5..=h - 0.5).contains(&v)
        };
        if !inside(DVec2::ZERO) {
            return Ok(()); // principal point outside the image: nothing to walk from
        }
        for dir in walk_directions() {
            let degrees = dir.y.atan2(dir.x).to_degrees().rem_euclid(360.0);
            match self.walk(dir, WALK_RADIUS, WALK_STEPS, |d| !inside(d)) {
                Walk::Left => {}
                Walk::Fold { r, radial } => {
                    let px = (DVec2::new(self.fx, self.fy) * dir * radial).length();
                    return Err(CameraError::Invalid(format!(
                        "the lens model folds over inside the image: towards {degrees:.0} degrees its distorted \
                         radius stops growing at r = {r:.3} (undistorted, normalised), {px:.0} px from the \
                         principal point"
                    )));
                }
                Walk::Reached => {
                    return Err(CameraError::Invalid(format!(
                        "the lens model does not reach the image border towards {degrees:.0} degrees within r = \
                         {WALK_RADIUS} (normalised): it folds or saturates inside the image"
                    )));
                }
            }
        }
        Ok(())
    }

    /// The 3x3 intrinsic matrix K (column-major glam; `K * [x, y, 1]` gives pixels).
    pub fn k_matrix(&self) -> DMat3 {
        DMat3::from_cols(
            DVec3::new(self.fx, 0.0, 0.0),
            DVec3::new(0.0, self.fy, 0.0),
            DVec3::new(self.cx, self.cy, 1.0),
        )
    }

    /// K as row-major rows, as OpenCV, ROS and BOP write it.
    pub fn k_row_major(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Normalised (undistorted) coordinates to pixel, applying distortion.
    pub fn normalized_to_pixel(&self, n: DVec2) -> DVec2 {
        let d = self.distortion.distort(n);
        DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Project a point in the camera frame (mm) to a pixel, with distortion.
    pub fn project(&self, p_cam: DVec3) -> Result<DVec2, CameraError> {
        if p_cam.z <= 0.0 || !p_cam.is_finite() {
            return Err(CameraError::BehindCamera(p_cam));
        }
        Ok(self.normalized_to_pixel(DVec2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z)))
    }

    /// Undistort a pixel to normalised coordinates (x/z, y/z) of its ray.
    ///
    /// Newton iteration on the exact distortion mapping, converged until the reprojection
    /// of the result is within 1e-6 px of `pixel`. Fails with
    /// [`CameraError::NotInvertible`] where the model is not one-to-one (its Jacobian is
    /// singular or folds over) or the iteration does not converge.
    pub fn undistort(&self, pixel: DVec2) -> Result<DVec2, CameraError> {
        self.undistort_within(pixel, 0.0)
    }

    /// [`Camera::undistort`] of every pixel centre of the image (row-major), `None` where
    /// the model does not invert; the same values, computed in parallel, and for results
    /// within 0.9 of [`Camera::max_valid_radius`] (where the model is one-to-one in every
    /// direction, with a margin for the directions between that function's walks) without
    /// the per-pixel walk that checks the branch, which is most of `undistort`'s cost.
    pub fn undistort_image(&self) -> Vec<Option<DVec2>> {
        use rayon::prelude::*;
        let one_to_one = 0.9 * self.max_valid_radius();
        (0..self.height)
            .into_par_iter()
            .flat_map_iter(|y| {
                (0..self.width).map(move |x| self.undistort_within(DVec2::new(x as f64, y as f64), one_to_one).ok())
            })
            .collect()
    }

    /// [`Camera::undistort`], trusting results less than `one_to_one_radius` off axis
    /// (normalised) to lie on the invertible branch.
    fn undistort_within(&self, pixel: DVec2, one_to_one_radius: f64) -> Result<DVec2, CameraError> {
        let target = DVec2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        if self.distortion.is_identity() {
            return Ok(target);
        }
        let fail = || CameraError::NotInvertible { u: pixel.x, v: pixel.y };
        let tol_px = 1e-6;
        let scale = DVec2::new(self.fx, self.fy);
        let mut x = target;
        for _ in 0..100 {
            let (d, j) = self.distortion.distort_with_jacobian(x);
            let r = d - target;
            if (r * scale).length() < tol_px * 0.1 {
                break;
            }
            let det = j.determinant();
            if !det.is_finite() || det.abs() < 1e-12 {
                return Err(fail());
            }
            let mut step = j.inverse() * r;
            // Damp steps that would jump far (keeps the iteration in the basin of the
            // branch that contains the principal point).
            let max_step = 0.5 * (1.0 + x.length());
            if step.length() > max_step {
                step *= max_step / step.length();
            }
            x -= step;
            if !x.is_finite() {
                return Err(fail());
            }
        }
        let (d, j) = self.distortion.distort_with_jacobian(x);
        let on_branch = x.length() < one_to_one_radius || self.is_monotonic_to(x);
        if ((d - target) * scale).length() > tol_px || j.determinant() <= 0.0 || !on_branch {
            return Err(fail());
        }
        Ok(x)
    }

    /// Unit ray direction (camera frame) through a pixel.
    pub fn pixel_ray(&self, pixel: DVec2) -> Result<DVec3, CameraError> {
        let n = self.undistort(pixel)?;
        Ok(DVec3::new(n.x, n.y, 1.0).normalize())
    }

    /// Whether the radial part of the mapping is increasing along the segment from the
    /// principal axis to `x` (i.e. `x` is on the invertible branch).
    fn is_monotonic_to(&self, x: DVec2) -> bool {
        let r = x.length();
        if r == 0.0 {
            return true;
        }
        matches!(self.walk(x / r, r, 16, |_| false), Walk::Reached)
    }

    /// The camera for the image resized to `width` x `height` (scales focal lengths and the
    /// principal point about pixel edges, so that `cx + 0.5` scales with the width).
    pub fn scaled(&self, width: u32, height: u32) -> Result<Self, CameraError> {
        if width == 0 || height == 0 {
            return Err(CameraError::Invalid(format!("cannot scale to {width}x{height}")));
        }
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self::new(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            self.distortion,
        )
    }

    /// The camera for the crop whose top-left pixel is (x0, y0) of this image.
    pub fn cropped(&self, x0: u32, y0: u32, width: u32, height: u32) -> Result<Self, CameraError> {
        if x0 + width > self.width || y0 + height > self.height {
            return Err(CameraError::Invalid(format!(
                "crop {width}x{height}+{x0}+{y0} exceeds the {}x{} image",
                self.width, self.height
            )));
        }
        Self::new(width, height, self.fx, self.fy, self.cx - x0 as f64, self.cy - y0 as f64, self.distortion)
    }

    /// Bounds (min, max) of the normalised coordinates of the rays through every pixel of
    /// the image boundary: the field of view an undistorted image must cover so that no
    /// output pixel is void. Errors when some border pixel is not invertible.
    pub fn undistorted_bounds(&self) -> Result<(DVec2, DVec2), CameraError> {
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        let (w, h) = (self.width as f64, self.height as f64);
        let n = 64;
        let mut visit = |u: f64, v: f64| -> Result<(), CameraError> {
            let p = self.undistort(DVec2::new(u, v))?;
            lo = lo.min(p);
            hi = hi.max(p);
            Ok(())
        };
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let u = -0.5 + t * w;
            let v = -0.5 + t * h;
            visit(u, -0.5)?;
            visit(u, h - 0.5)?;
            visit(-0.5, v)?;
            visit(w - 0.5, v)?;
        }
        Ok((lo, hi))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The real left_intrinsics.yml calibration (strong barrel distortion), for tests.
    pub(crate) fn strong() -> Camera {
        // The real left_intrinsics.yml calibration: strong barrel distortion.
        Camera::new(
            640,
            480,
            535.91573396163199,
            535.91573396163199,
            342.28315473308373,
            235.57082909788173,
            Distortion::brown_conrady(
                -0.26637260909660682,
                -0.038588898922304653,
                0.0017831947042852964,
                -0.00028122100441115472,
                0.23839153080878486,
            ),
        )
        .unwrap()
    }

    fn weak() -> Camera {
        Camera::new(
            2448,
            2048,
            3500.0,
            3502.0,
            1230.3,
            1019.7,
            Distortion::brown_conrady(-0.02, 0.01, 1e-4, -2e-4, 0.0),
        )
        .unwrap()
    }

    fn rational() -> Camera {
        Camera::new(
            1280,
            960,
            900.0,
            905.0,
            641.0,
            478.0,
            Distortion::new(DistortionModel::Rational, &[0.3, -0.1, 5e-4, -3e-4, 0.02, 0.55, -0.05, 0.01]).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn hand_computed_projection() {
        let cam = Camera::pinhole(640, 480, 500.0, 400.0, 320.0, 240.0).unwrap();
        let p = cam.project(DVec3::new(10.0, -20.0, 100.0)).unwrap();
        assert!((p - DVec2::new(370.0, 160.0)).length() < 1e-12);
        // Distorted: x=0.1, y=0.2, r2=0.05, k1=0.1 -> radial 1.005;
        // p1=0.01: dx = 2*0.01*0.02 = 0.0004, dy = 0.01*(0.05+0.08) = 0.0013.
        let cam =
            Camera::new(640, 480, 500.0, 400.0, 320.0, 240.0, Distortion::brown_conrady(0.1, 0.0, 0.01, 0.0, 0.0))
                .unwrap();
        let p = cam.project(DVec3::new(10.0, 20.0, 100.0)).unwrap();
        let xd = 0.1 * 1.005 + 0.0004;
        let yd = 0.2 * 1.005 + 0.0013;
        assert!((p - DVec2::new(500.0 * xd + 320.0, 400.0 * yd + 240.0)).length() < 1e-12);
        assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_err());
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let d = rational().distortion;
        for p in [DVec2::new(0.3, -0.2), DVec2::new(-0.5, 0.4), DVec2::new(0.01, 0.7)] {
            let (_, j) = d.distort_with_jacobian(p);
            let h = 1e-7;
            let jx = (d.distort(p + DVec2::X * h) - d.distort(p - DVec2::X * h)) / (2.0 * h);
            let jy = (d.distort(p + DVec2::Y * h) - d.distort(p - DVec2::Y * h)) / (2.0 * h);
            assert!((j.x_axis - jx).length() < 1e-6, "{:?} vs {:?}", j.x_axis, jx);
            assert!((j.y_axis - jy).length() < 1e-6);
        }
    }

    #[test]
    fn project_undistort_identity_over_whole_image() {
        for cam in [strong(), weak(), rational()] {
            let step = (cam.width / 40).max(1);
            let mut worst: f64 = 0.0;
            for v in (0..=cam.height).step_by(step as usize) {
                for u in (0..=cam.width).step_by(step as usize) {
                    let px = DVec2::new(u as f64 - 0.5, v as f64 - 0.5);
                    let n = cam.undistort(px).unwrap_or_else(|e| panic!("{e}"));
                    let back = cam.normalized_to_pixel(n);
                    worst = worst.max((back - px).length());
                }
            }
            assert!(worst < 1e-6, "worst reprojection {worst} px");
        }
    }

    #[test]
    fn undistort_fails_outside_invertible_region() {
        // Pure k1 barrel: r_d = r (1 + k1 r^2) peaks at r = 1/sqrt(-3 k1), r_d max = 2/3 r.
        // Built as a literal: validation refuses this lens, whose fold lies inside the image.
        let distortion = Distortion::brown_conrady(-0.3, 0.0, 0.0, 0.0, 0.0);
        let cam = Camera { width: 1000, height: 1000, fx: 100.0, fy: 100.0, cx: 500.0, cy: 500.0, distortion };
        let r_peak = 1.0 / (0.9f64).sqrt();
        let rd_max = r_peak * (1.0 - 0.3 * r_peak * r_peak);
        // Inside: fine.
        assert!(cam.undistort(DVec2::new(500.0 + 100.0 * rd_max * 0.95, 500.0)).is_ok());
        // Beyond the fold: no preimage.
        let err = cam.undistort(DVec2::new(500.0 + 100.0 * rd_max * 1.1, 500.0)).unwrap_err();
        assert!(matches!(err, CameraError::NotInvertible { .. }), "{err}");
    }

    #[test]
    fn a_lens_that_folds_inside_the_image_is_refused_with_the_radius() {
        // r_d = r (1 + k1 r^2) stops growing at r = 1/sqrt(-3 k1) = 1.054 for k1 = -0.3,
        // 70 px from the centre of this 1000 px image.
        let fold = Distortion::brown_conrady(-0.3, 0.0, 0.0, 0.0, 0.0);
        let e = Camera::new(1000, 1000, 100.0, 100.0, 500.0, 500.0, fold).unwrap_err().to_string();
        assert!(e.contains("folds over") && e.contains("r = 1.05"), "{e}");
        let e =
            Camera::new(640, 480, 500.0, 500.0, 320.0, 240.0, Distortion::brown_conrady(-100.0, 0.0, 0.0, 0.0, 0.0))
                .unwrap_err()
                .to_string();
        assert!(e.contains("folds over"), "{e}");
        // The same lens on a narrow field of view (the fold beyond the image) is fine.
        assert!(Camera::new(100, 100, 200.0, 200.0, 50.0, 50.0, fold).is_ok());
    }

    #[test]
    fn image_sizes_beyond_the_limits_are_refused_before_any_allocation() {
        for (w, h) in [(1_000_000_000, 480), (u32::MAX, u32::MAX), (100_000, 100_000), (16_000, 16_000)] {
            let e = Camera::pinhole(w, h, 500.0, 500.0, 320.0, 240.0).unwrap_err().to_string();
            assert!(e.contains("above the limit"), "{w}x{h}: {e}");
        }
        assert!(Camera::pinhole(2592, 1944, 3000.0, 3000.0, 1296.0, 972.0).is_ok());
    }

    #[test]
    fn scale_and_crop_are_consistent() {
        let cam = weak();
        let half = cam.scaled(cam.width / 2, cam.height / 2).unwrap();
        let p = DVec3::new(12.0, -7.0, 300.0);
        let a = cam.project(p).unwrap();
        let b = half.project(p).unwrap();
        // Pixel edges scale: (a + 0.5) / 2 - 0.5.
        assert!(((a + 0.5) * 0.5 - 0.5 - b).length() < 1e-9);
        let crop = cam.cropped(100, 50, 800, 600).unwrap();
        let c = crop.project(p).unwrap();
        assert!((a - DVec2::new(100.0, 50.0) - c).length() < 1e-9);
        assert!(cam.cropped(2000, 0, 800, 600).is_err());
    }

    #[test]
    fn model_table_is_consistent() {
        for def in MODELS {
            assert_eq!(def.params, &PARAM_NAMES[..def.params.len()]);
            assert_eq!(DistortionModel::from_name(def.name), Some(def.model));
        }
        assert!(Distortion::new(DistortionModel::BrownConrady, &[0.1]).is_err());
        assert!(Distortion::from_opencv(&[0.0; 6]).is_err());
    }

    #[test]
    fn undistorted_bounds_cover_barrel() {
        let cam = strong();
        let (lo, hi) = cam.undistorted_bounds().unwrap();
        // Barrel distortion: the undistorted field is wider than the pinhole one.
        assert!(lo.x < (-0.5 - cam.cx) / cam.fx);
        assert!(hi.y > (cam.height as f64 - 0.5 - cam.cy) / cam.fy);
    }
}
