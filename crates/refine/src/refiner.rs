//! The refinement: options, the coarse-to-fine Gauss-Newton on se(3), hypotheses, the result.

use glam::{DQuat, DVec2, DVec3};
use nalgebra::{SMatrix, SVector};
use photopose_render::Camera;
use photopose_render::mesh::Mesh;
use photopose_render::pose::Isometry3;
use rayon::prelude::*;
use serde::Serialize;

use crate::RefineError;
use crate::histogram::ColorModel;
use crate::lines::{self, Line, LineFit};
use crate::pyramid::Pyramid;
use crate::silhouette::{ContourPoint, PreparedMesh, Silhouette};

type M6 = SMatrix<f64, 6, 6>;
/// Most rotation (degrees) from its start a result of the coarser retry may end at and
/// still be called converged.
const MAX_RETRY_TURN_DEG: f64 = 25.0;
/// How far below the edge stage's region support the fallback's may be and still be taken.
const FALLBACK_SUPPORT_MARGIN: f64 = 0.1;
/// Measured edge offsets beyond this (px) are down-weighted (Huber) in the edge stage.
const EDGE_HUBER_PX: f64 = 1.0;
type V6 = SVector<f64, 6>;

/// How a refinement runs. The defaults suit a part of 50 to 2,000 px in a photograph and a
/// start within about 10 degrees and a tenth of the part's distance.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Options {
    /// Contour points (correspondence lines) per iteration.
    pub max_points: usize,
    /// Stride (px) of the coarsest pyramid level; 0 chooses it from the part's projected
    /// size (its largest side over `stride_divisor`, rounded down to a power of two from 1
    /// to 16).
    pub coarsest_stride: u32,
    /// See `coarsest_stride`.
    pub stride_divisor: f64,
    /// Silhouette pixels per photograph pixel at each level's stride (the contour's
    /// sampling: finer costs raster time).
    pub oversample: f64,
    /// Largest side of the silhouette raster, px (bounds the cost for parts that fill a
    /// large photograph; contour points are projected exactly whatever the raster).
    pub max_resolution: u32,
    /// Gauss-Newton iterations on each level coarser than full resolution.
    pub iterations_per_level: u32,
    /// Region iterations at full resolution (without an edge stage, they stop once the
    /// contour moves less than `tolerance_px`).
    pub final_iterations: u32,
    /// Most iterations of the final edge stage (edges on the colour profile across the
    /// contour at full resolution, see [`lines::edge_fit`]); it stops once the
    /// contour moves less than `tolerance_px`. 0 ends with the region stage.
    pub edge_iterations: u32,
    /// Whether the edge stage also aligns the mesh's visible interior creases (edges whose
    /// faces meet at more than 30 degrees) with image edges: they fix depth and tilt
    /// better than the silhouette alone.
    pub creases: bool,
    /// The photograph is sRGB-encoded (8-bit files from cameras): edges are located in
    /// linear light after decoding it. False for linear images.
    pub srgb: bool,
    /// Contour motion (RMS over lines, px) below which the full-resolution stage has settled.
    pub tolerance_px: f64,
    /// Levenberg-Marquardt damping, relative to the normal equations' diagonal.
    pub damping: f64,
    /// Fraction of the contour that must find support (an edge within 1 px, 1-sigma within
    /// 1.2 px) for the result to count as converged, unless `edge_verdict` confirms it.
    pub min_support: f64,
    /// [`Refined::edge_support`] at which a settled result counts as converged even with
    /// less region support than `min_support`: a part close in colour to its background
    /// leaves the colour histograms undecided while its edges are all there.
    pub edge_verdict: f64,
    /// Also start from the initial pose flipped 180 degrees about each model axis (through
    /// the box centre) and keep the best-supported result: for near-symmetric parts.
    pub flips: bool,
    /// Weight of the newly sampled colour histograms against the previous level's.
    pub histogram_rate: f32,
    /// When no start ends with enough support (`min_support`, or `edge_verdict`), run them again from a
    /// pyramid level twice as coarse (a wider basin at the cost of detail early on; only
    /// such failures pay for it) and keep the best result of all runs, a converged one first.
    pub retry_coarser: bool,
    /// How the edge stage locates the edge on each line's profile (default: the steepest
    /// fall; `half_way`: where it crosses half way between its two ends).
    pub edge_locator: lines::EdgeLocator,
    /// The [`Refined::edge_support`] at which the image's edges confirm a result; below it
    /// the `rescue` and then the `region_fallback` run, and a result needs
    /// `unconfirmed_depth_sigma` to be called converged.
    pub confirmed_edge_support: f64,
    /// The largest 1-sigma along the line of sight, as a fraction of the part's diameter, at
    /// which a result its edges do not confirm is still called converged: a fine texture
    /// at high resolution leaves few lines on a clean edge while the contour pins the depth,
    /// where on cluttered photographs the contour leaves the depth to a pixel (the figures
    /// that set it: docs/refinement.md, the verdict under "Method").
    pub unconfirmed_depth_sigma: f64,
    /// Refine an unconfirmed result again from itself turned by `rescue_deg` about the
    /// camera's x and y axes through the part's centre (four more starts), and let a
    /// result of those that is confirmed replace it if better: a plate-like part whose near
    /// contour settled on the crease above its thin front face, or a wall tilted about its
    /// own length, ends with few of its edges explained.
    pub rescue: bool,
    /// See `rescue`, degrees.
    pub rescue_deg: f64,
    /// Return, for a result still unconfirmed, the colour-region alignment at full
    /// resolution from the first start instead (no edge stage), unless its region support
    /// is more than 0.1 below: where the image's edges do not confirm the contour (clutter,
    /// occluders, texture), the region statistics are the steadier measurement. Such a
    /// result is never called converged; its `reason` says so.
    pub region_fallback: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            max_points: 200,
            coarsest_stride: 0,
            stride_divisor: 48.0,
            oversample: 1.5,
            max_resolution: 1600,
            iterations_per_level: 4,
            final_iterations: 4,
            edge_iterations: 30,
            creases: true,
            srgb: true,
            tolerance_px: 0.02,
            damping: 0.05,
            min_support: 0.4,
            edge_verdict: 0.9,
            flips: false,
            histogram_rate: 0.5,
            retry_coarser: true,
            edge_locator: lines::EdgeLocator::default(),
            confirmed_edge_support: 0.7,
            unconfirmed_depth_sigma: 0.005,
            rescue: true,
            rescue_deg: 8.0,
            region_fallback: true,
        }
    }
}

impl Options {
    /// Check every value; errors name the field.
    pub fn validate(&self) -> Result<(), RefineError> {
        let bad = |f: &str, m: &str| Err(RefineError::invalid(format!("options.{f}"), m));
        if !(8..=100_000).contains(&self.max_points) {
            return bad("max_points", "must be 8 to 100000");
        }
        if self.coarsest_stride > 64 || (self.coarsest_stride != 0 && !self.coarsest_stride.is_power_of_two()) {
            return bad("coarsest_stride", "must be 0 (automatic) or a power of two up to 64");
        }
        if !(64..=8192).contains(&self.max_resolution) {
            return bad("max_resolution", "must be 64 to 8192");
        }
        if !(self.stride_divisor >= 1.0 && self.stride_divisor <= 10_000.0) {
            return bad("stride_divisor", "must be 1 to 10000");
        }
        if !(self.oversample >= 0.25 && self.oversample <= 8.0) {
            return bad("oversample", "must be 0.25 to 8");
        }
        if self.iterations_per_level > 1000 || self.final_iterations == 0 || self.final_iterations > 1000 {
            return bad("final_iterations", "iterations must be 1 to 1000 (0 to 1000 per coarse level)");
        }
        if !(self.tolerance_px > 0.0 && self.tolerance_px.is_finite()) {
            return bad("tolerance_px", "must be a positive number");
        }
        if !(self.damping >= 0.0 && self.damping <= 1e6) {
            return bad("damping", "must be 0 to 1e6");
        }
        if !(0.0..=1.0).contains(&self.min_support) {
            return bad("min_support", "must be 0 to 1");
        }
        if !(0.0..=1.0).contains(&self.edge_verdict) {
            return bad("edge_verdict", "must be 0 to 1");
        }

        if !(0.0..=1.0).contains(&self.confirmed_edge_support) {
            return bad("confirmed_edge_support", "must be 0 to 1");
        }
        if !(0.0..=1.0).contains(&self.unconfirmed_depth_sigma) {
            return bad("unconfirmed_depth_sigma", "must be 0 to 1");
        }
        if !(self.rescue_deg > 0.0 && self.rescue_deg <= 45.0) {
            return bad("rescue_deg", "must be in (0, 45]");
        }
        if !(self.histogram_rate > 0.0 && self.histogram_rate <= 1.0) {
            return bad("histogram_rate", "must be in (0, 1]");
        }
        Ok(())
    }
}

/// Per-DOF 1-sigma uncertainty from the inverse of the normal equations at the result,
/// assuming independent lines (neighbouring lines share pixels, so it is a lower bound).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Sigma {
    /// About the camera's x, y, z axes through the part's box centre, degrees.
    pub rotation_deg: [f64; 3],
    /// Along the camera's x, y, z axes (z is the line of sight), mm.
    pub translation_mm: [f64; 3],
}

/// The result of one refinement.
#[derive(Debug, Clone, Serialize)]
pub struct Refined {
    /// The refined pose.
    pub cam_from_model: Isometry3,
    /// Whether it settled, the photograph supports it ([`Options::min_support`] or
    /// [`Options::edge_verdict`]) and the image's edges confirm it
    /// ([`Options::confirmed_edge_support`], or its depth is certain enough without them:
    /// [`Options::unconfirmed_depth_sigma`]); never for the region fallback
    /// ([`Options::region_fallback`]).
    pub converged: bool,
    /// Why not, when it did not converge.
    pub reason: Option<String>,
    /// Gauss-Newton iterations run, all levels (and hypotheses) together.
    pub iterations: u32,
    /// Fraction of the contour's lines that found an edge within 1 px at full resolution
    /// (colour regions).
    pub support: f64,
    /// Fraction of the contour's lines with an image edge (as the edge stage locates it)
    /// within half a pixel. On rendered images a wrong pose scores low and calls for the
    /// rescue; below [`Options::confirmed_edge_support`] a result is called converged only
    /// with a certain depth. On cluttered photographs right and wrong poses score alike
    /// (docs/refinement.md).
    pub edge_support: f64,
    /// RMS distance between the contour and the edges the supported lines found, px.
    pub residual_px: f64,
    /// Lines used in the last iteration.
    pub lines: usize,
    /// Uncertainty of the result.
    pub sigma: Sigma,
}

/// A refiner for one mesh seen through one calibrated camera; `Send + Sync`, so one can
/// serve many threads.
#[derive(Debug, Clone)]
pub struct Refiner {
    mesh: PreparedMesh,
    camera: Camera,
    options: Options,
    /// The photograph's field of view in normalised coordinates, with a margin.
    window: Option<(DVec2, DVec2)>,
}

/// Keep `r` in `best` if it is better: converged first; then region support plus edge
/// support; within 0.005 of each other, the smaller residual.
fn keep_better(best: &mut Option<Refined>, r: Refined) {
    let score = |r: &Refined| r.support + r.edge_support;
    let better = match &*best {
        None => true,
        Some(b) if r.converged != b.converged => r.converged,
        Some(b) => score(&r) > score(b) + 0.005 || (score(&r) >= score(b) - 0.005 && r.residual_px < b.residual_px),
    };
    if better {
        *best = Some(r);
    }
}

/// One line's contribution at one iteration.
struct Measured {
    line: Line,
    fit: LineFit,
}

impl Refiner {
    /// Build a refiner; refuses a mesh without faces, an invalid camera or options.
    pub fn new(mesh: &Mesh, camera: Camera, options: Options) -> Result<Self, RefineError> {
        camera.validate().map_err(|e| RefineError::invalid("camera", e.to_string()))?;
        options.validate()?;
        let margin = DVec2::new(16.0 / camera.fx, 16.0 / camera.fy);
        let window = camera.undistorted_bounds().ok().map(|(lo, hi)| (lo - margin, hi + margin));
        Ok(Self { mesh: PreparedMesh::new(mesh)?, camera, options, window })
    }

    /// The prepared mesh.
    pub fn mesh(&self) -> &PreparedMesh {
        &self.mesh
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The options.
    pub fn options(&self) -> &Options {
        &self.options
    }

    /// Refine `initial` (`cam_from_model`) against `image`, which must have the camera's
    /// size. A pose the image does not support comes back with `converged: false`.
    pub fn refine(&self, image: &image::RgbImage, initial: &Isometry3) -> Result<Refined, RefineError> {
        let mut starts = vec![*initial];
        if self.options.flips {
            let c = self.mesh.centre();
            for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
                let flip = Isometry3::from_translation(c)
                    * Isometry3::from_rotation(DQuat::from_axis_angle(axis, std::f64::consts::PI))
                    * Isometry3::from_translation(-c);
                starts.push(*initial * flip);
            }
        }
        self.refine_from(image, &starts)
    }

    /// Refine from each of `starts` and return the best-supported result (the largest
    /// `support + edge_support`; within 0.005, the smaller residual); its `iterations`
    /// counts all of them.
    pub fn refine_from(&self, image: &image::RgbImage, starts: &[Isometry3]) -> Result<Refined, RefineError> {
        if image.width() != self.camera.width || image.height() != self.camera.height {
            return Err(RefineError::ImageSize {
                got_w: image.width(),
                got_h: image.height(),
                want_w: self.camera.width,
                want_h: self.camera.height,
            });
        }
        if starts.is_empty() {
            return Err(RefineError::invalid("starts", "no initial pose"));
        }
        for (i, s) in starts.iter().enumerate() {
            if !(s.rotation.is_finite() && s.translation.is_finite()) || (s.rotation.length() - 1.0).abs() > 1e-6 {
                return Err(RefineError::invalid(format!("initial pose {i}"), "not a finite rigid transform"));
            }
        }
        // Levels up to the coarsest stride any start can ask for (automatic: at most 16),
        // twice that for a retry.
        let retry = if self.options.retry_coarser { 2 } else { 1 };
        let strides = retry * if self.options.coarsest_stride > 0 { self.options.coarsest_stride } else { 16 };
        let pyr = Pyramid::new(image, strides.trailing_zeros() as usize + 1, self.options.srgb);
        let mut best: Option<Refined> = None;
        let mut iterations = 0;
        let coarsening = if self.options.retry_coarser { &[1, 2][..] } else { &[1][..] };
        for &coarser in coarsening {
            // Retry only where the photograph does not support the result: one that merely
            // did not settle (support enough) is not helped by a wider basin.
            if best.as_ref().is_some_and(|b| b.converged || self.supported(b.support, b.edge_support)) {
                break;
            }
            for s in starts {
                let mut r = self.refine_one(&pyr, s, coarser, false)?;
                iterations += r.iterations;
                // The wider basin is for starts a few tens of degrees off; a retry that
                // turns the part further has found a near-symmetric twin, not the pose.
                let turned = photopose_render::pose::rotation_distance_deg(r.cam_from_model.rotation, s.rotation);
                if coarser > 1 && r.converged && turned > MAX_RETRY_TURN_DEG {
                    r.converged = false;
                    r.reason = Some(format!(
                        "the coarser retry turned the part {turned:.0} degrees from its start (more than \
                         {MAX_RETRY_TURN_DEG}): a near-symmetric pose, not trusted"
                    ));
                }
                keep_better(&mut best, r);
            }
        }
        let confirmed = |r: &Refined| r.edge_support >= self.options.confirmed_edge_support;
        let found = best.as_ref().expect("at least one start");
        if self.options.rescue && !confirmed(found) {
            let base = found.cam_from_model;
            let pivot = base.transform_point(self.mesh.centre());
            let angle = self.options.rescue_deg.to_radians();
            // The four starts run in parallel; their results are taken in a fixed order.
            let rescued: Vec<_> = [DVec3::X, DVec3::NEG_X, DVec3::Y, DVec3::NEG_Y]
                .par_iter()
                .map(|&axis| {
                    let turn = Isometry3::from_translation(pivot)
                        * Isometry3::from_rotation(DQuat::from_axis_angle(axis, angle))
                        * Isometry3::from_translation(-pivot);
                    self.refine_one(&pyr, &(turn * base), 1, false)
                })
                .collect();
            for r in rescued {
                let r = r?;
                iterations += r.iterations;
                // Only a result that explains the edges may replace the first: on
                // cluttered photographs, where no pose does, the extra starts would
                // otherwise trade one unexplained pose for another.
                if confirmed(&r) {
                    keep_better(&mut best, r);
                }
            }
        }
        let mut best = best.expect("at least one start");
        if self.options.region_fallback && !confirmed(&best) {
            let mut r = self.refine_one(&pyr, &starts[0], 1, true)?;
            iterations += r.iterations;
            // Unless the region alignment lost the part (its support well below the edge
            // stage's: a large part that full resolution alone cannot pull in).
            if r.support >= best.support - FALLBACK_SUPPORT_MARGIN {
                let why = r.reason.take().map(|m| format!("; {m}")).unwrap_or_default();
                r.reason = Some(format!(
                    "the image's edges confirm only {:.0} % of the contour: the full-resolution region \
                     alignment, not verified by edges{why}",
                    100.0 * best.edge_support
                ));
                r.converged = false;
                best = r;
            }
        }
        // A result its edges do not confirm is called converged only where its contour
        // still pins the depth: on cluttered photographs the colour regions also support
        // wrong poses. The verdict leaves the pose as it is.
        let depth_sigma = best.sigma.translation_mm[2] / self.mesh.diameter();
        if best.converged && !confirmed(&best) && !(depth_sigma <= self.options.unconfirmed_depth_sigma) {
            best.converged = false;
            best.reason = Some(format!(
                "the image's edges confirm only {:.0} % of the contour and leave the depth uncertain by {:.1} % \
                 of the part's diameter (at most {:.1} % needed without them)",
                100.0 * best.edge_support,
                100.0 * depth_sigma,
                100.0 * self.options.unconfirmed_depth_sigma
            ));
        }
        best.iterations = iterations;
        Ok(best)
    }

    /// Whether the photograph supports a result: enough of its contour found by the colour
    /// regions (`min_support`), or confirmed by the image's edges (`edge_verdict`).
    fn supported(&self, support: f64, edge_support: f64) -> bool {
        support >= self.options.min_support || edge_support >= self.options.edge_verdict
    }

    /// Refine many (image, initial pose) pairs in parallel.
    pub fn refine_batch(&self, items: &[(&image::RgbImage, Isometry3)]) -> Vec<Result<Refined, RefineError>> {
        items.par_iter().map(|(img, pose)| self.refine(img, pose)).collect()
    }

    /// Projected extent of the part's box at `pose`, px (largest side), if in front.
    fn extent_px(&self, pose: &Isometry3) -> Option<f64> {
        self.mesh.projected_extent_px(&self.camera, pose)
    }

    /// Correspondence lines of the contour at `pose`, rasterised for `stride`, and of the
    /// visible interior creases when `creases`.
    fn lines_at(&self, pose: &Isometry3, stride: f64, extent: f64, creases: bool) -> Result<Vec<Line>, RefineError> {
        let pts = self.points_at(pose, stride, extent, creases)?;
        Ok(lines::project(&self.camera, pose, pose.transform_point(self.mesh.centre()), &pts))
    }

    /// Contour points (and crease points when `creases`) at `pose`, rasterised for `stride`.
    fn points_at(
        &self,
        pose: &Isometry3,
        stride: f64,
        extent: f64,
        creases: bool,
    ) -> Result<Vec<ContourPoint>, RefineError> {
        let res =
            (self.options.oversample * extent / stride).clamp(64.0, f64::from(self.options.max_resolution)) as u32;
        let sil = Silhouette::render(&self.mesh, pose, res, self.window)?;
        let mut pts = sil.contour(pose, self.options.max_points);
        if creases {
            let spacing = (f64::from(res) / 100.0).max(2.0);
            pts.extend(sil.crease_points(&self.mesh, pose, spacing, self.options.max_points));
        }
        Ok(pts)
    }

    fn not_converged(&self, pose: Isometry3, iterations: u32, reason: String) -> Refined {
        Refined {
            cam_from_model: pose,
            converged: false,
            reason: Some(reason),
            iterations,
            support: 0.0,
            edge_support: 0.0,
            residual_px: f64::NAN,
            lines: 0,
            sigma: Sigma { rotation_deg: [f64::INFINITY; 3], translation_mm: [f64::INFINITY; 3] },
        }
    }

    /// One Gauss-Newton step at `stride` with the lines' measurements from `fit`, on the
    /// lines of `points` (or of the contour rasterised at the current pose); Huber weights
    /// on the measured offset (px) when `huber` is given. Returns the contour's RMS
    /// motion (px), or the reason the step could not be taken.
    fn step(
        &self,
        pose: &mut Isometry3,
        points: Option<&[ContourPoint]>,
        stride: f64,
        fit: impl Fn(&Line, &mut Vec<f64>) -> Option<LineFit>,
        huber: Option<f64>,
        scratch: &mut Vec<f64>,
    ) -> Result<Result<f64, String>, RefineError> {
        let lines = match points {
            Some(p) => lines::project(&self.camera, pose, pose.transform_point(self.mesh.centre()), p),
            None => {
                let Some(extent) = self.extent_px(pose) else {
                    return Ok(Err("the part's box reached behind the camera".into()));
                };
                self.lines_at(pose, stride, extent, false)?
            }
        };
        let mut measured: Vec<Measured> =
            lines.into_iter().filter_map(|line| fit(&line, scratch).map(|fit| Measured { line, fit })).collect();
        if measured.len() < 12 {
            return Ok(Err("the part's contour left the image (or found no edges)".into()));
        }
        if let Some(k) = huber {
            for m in &mut measured {
                let r = m.fit.mean.abs() * stride;
                if r > k {
                    m.fit.variance *= r / k;
                }
            }
        }
        let (h, b) = normal_equations(&measured, stride);
        let mut a = h;
        let max_diag = (0..6).map(|i| h[(i, i)]).fold(0.0f64, f64::max);
        for i in 0..6 {
            a[(i, i)] += self.options.damping * h[(i, i)] + 1e-9 * max_diag + 1e-12;
        }
        let Some(chol) = a.cholesky() else {
            return Ok(Err("the normal equations are singular".into()));
        };
        let delta = chol.solve(&b);
        *pose = update(pose, pose.transform_point(self.mesh.centre()), &delta, self.mesh.diameter());
        let motion = (measured.iter().map(|m| jdot(&m.line.jacobian, &delta).powi(2)).sum::<f64>()
            / measured.len() as f64)
            .sqrt();
        tracing::trace!(stride, lines = measured.len(), motion, t = ?pose.translation, "refine step");
        Ok(Ok(motion))
    }

    /// One refinement from `start`; `coarser` multiplies the coarsest stride (a power of two).
    /// `region_only`: the region stage at full resolution alone (no coarser levels, no edge
    /// stage).
    fn refine_one(
        &self,
        pyr: &Pyramid,
        start: &Isometry3,
        coarser: u32,
        region_only: bool,
    ) -> Result<Refined, RefineError> {
        let o = &self.options;
        let edge_iterations = if region_only { 0 } else { o.edge_iterations };
        let mut pose = *start;
        let Some(extent0) = self.extent_px(&pose) else {
            return Ok(self.not_converged(pose, 0, "the part's box reaches behind the camera".into()));
        };
        let coarsest = if region_only {
            1
        } else if o.coarsest_stride > 0 {
            o.coarsest_stride
        } else {
            let s = (extent0 / self.options.stride_divisor).clamp(1.0, 16.0);
            1u32 << (s.log2().floor() as u32)
        };
        let coarsest = coarsest * coarser;
        let top = coarsest.trailing_zeros() as usize;
        let mut colors: Option<ColorModel> = None;
        let mut iterations = 0u32;
        let mut settled = false;
        let mut scratch = Vec::new();
        for level in (0..=top).rev() {
            let stride = (1usize << level) as f64;
            let Some(extent) = self.extent_px(&pose) else {
                return Ok(self.not_converged(pose, iterations, "the part's box reached behind the camera".into()));
            };
            // The level's first step reuses these points (same pose): one raster fewer.
            let first = self.points_at(&pose, stride, extent, false)?;
            let lines = lines::project(&self.camera, &pose, pose.transform_point(self.mesh.centre()), &first);
            if lines.len() < 12 {
                return Ok(self.not_converged(pose, iterations, "the part's contour is not in the image".into()));
            }
            let (fg, bg) = lines::side_colors(pyr, level, &lines, 1);
            let Some(mut fresh) = ColorModel::from_samples(&fg, &bg) else {
                return Ok(self.not_converged(pose, iterations, "no image around the part's contour".into()));
            };
            if let Some(old) = &colors {
                fresh.blend(old, o.histogram_rate);
            }
            colors = Some(fresh);
            let colors = colors.as_ref().expect("set above");
            let n_iter = if level == 0 { o.final_iterations } else { o.iterations_per_level };
            for it in 0..n_iter {
                let fit = |line: &Line, scratch: &mut Vec<f64>| lines::fit(pyr, level, colors, line, scratch);
                let points = (it == 0).then_some(first.as_slice());
                let motion = match self.step(&mut pose, points, stride, fit, None, &mut scratch)? {
                    Ok(m) => m,
                    Err(reason) => return Ok(self.not_converged(pose, iterations, reason)),
                };
                iterations += 1;
                if level == 0 && edge_iterations == 0 && motion < o.tolerance_px {
                    settled = true;
                    break;
                }
            }
        }
        let mut points = Vec::new();
        for it in 0..edge_iterations {
            // The contour and creases are sampled afresh every other step: between samplings
            // the same surface points are followed, so the steps converge smoothly.
            if it % 2 == 0 {
                let Some(extent) = self.extent_px(&pose) else {
                    return Ok(self.not_converged(pose, iterations, "the part's box reached behind the camera".into()));
                };
                points = self.points_at(&pose, 1.0, extent, o.creases)?;
            }
            let fit = |line: &Line, _: &mut Vec<f64>| lines::edge_fit(pyr, line, o.edge_locator);
            let motion = match self.step(&mut pose, Some(&points), 1.0, fit, Some(EDGE_HUBER_PX), &mut scratch)? {
                Ok(m) => m,
                Err(reason) => return Ok(self.not_converged(pose, iterations, reason)),
            };
            iterations += 1;
            if motion < o.tolerance_px {
                settled = true;
                break;
            }
        }
        // Score the result at full resolution.
        let colors = colors.expect("at least one level ran");
        let extent = self.extent_px(&pose).unwrap_or(extent0);
        let lines = self.lines_at(&pose, 1.0, extent, false)?;
        let measured: Vec<Measured> = lines
            .into_iter()
            .filter_map(|line| lines::fit(pyr, 0, &colors, &line, &mut scratch).map(|fit| Measured { line, fit }))
            .collect();
        if measured.is_empty() {
            return Ok(self.not_converged(pose, iterations, "the part's contour left the image".into()));
        }
        let supported: Vec<&Measured> =
            measured.iter().filter(|m| m.fit.mean.abs() <= 1.0 && m.fit.variance.sqrt() <= 1.2).collect();
        let support = supported.len() as f64 / measured.len() as f64;
        let residual_px = if supported.is_empty() {
            f64::NAN
        } else {
            (supported.iter().map(|m| m.fit.mean * m.fit.mean).sum::<f64>() / supported.len() as f64).sqrt()
        };
        // Edge support: contour lines whose linear-light edge lies within half a pixel.
        let edges: Vec<LineFit> =
            measured.iter().filter_map(|m| lines::edge_fit(pyr, &m.line, o.edge_locator)).collect();
        let edge_support = edges.iter().filter(|f| f.mean.abs() <= 0.5).count() as f64 / measured.len() as f64;
        let (h, _) = normal_equations(&measured, 1.0);
        let sigma = match h.try_inverse() {
            Some(cov) => Sigma {
                rotation_deg: std::array::from_fn(|i| cov[(i, i)].max(0.0).sqrt().to_degrees()),
                translation_mm: std::array::from_fn(|i| cov[(i + 3, i + 3)].max(0.0).sqrt()),
            },
            None => Sigma { rotation_deg: [f64::INFINITY; 3], translation_mm: [f64::INFINITY; 3] },
        };
        let reason = if !settled {
            Some(if edge_iterations > 0 {
                format!("did not settle within {edge_iterations} edge iterations")
            } else {
                format!("did not settle within {} full-resolution iterations", o.final_iterations)
            })
        } else if !self.supported(support, edge_support) {
            Some(format!(
                "only {:.0} % of the contour found support (need {:.0} %, or {:.0} % confirmed by edges)",
                support * 100.0,
                o.min_support * 100.0,
                o.edge_verdict * 100.0
            ))
        } else {
            None
        };
        Ok(Refined {
            cam_from_model: pose,
            converged: reason.is_none(),
            reason,
            iterations,
            support,
            edge_support,
            residual_px,
            lines: measured.len(),
            sigma,
        })
    }
}

fn jdot(j: &[f64; 6], d: &V6) -> f64 {
    (0..6).map(|i| j[i] * d[i]).sum()
}

/// Normal equations of the lines' Gaussian measurements: `H = sum w J^T J`,
/// `b = sum w J^T (mean * stride)`, with `w = 1 / (variance * stride^2)` (px⁻²).
fn normal_equations(measured: &[Measured], stride: f64) -> (M6, V6) {
    let mut h = M6::zeros();
    let mut b = V6::zeros();
    for m in measured {
        let j = V6::from_column_slice(&m.line.jacobian);
        let w = 1.0 / (m.fit.variance * stride * stride);
        h += j * j.transpose() * w;
        b += j * (w * m.fit.mean * stride);
    }
    (h, b)
}

/// Apply an update: rotation `delta[0..3]` about `pivot` in camera axes, then translation
/// `delta[3..6]` (mm). Steps are limited to 0.3 rad and a fifth of the diameter.
fn update(pose: &Isometry3, pivot: DVec3, delta: &V6, diameter: f64) -> Isometry3 {
    let mut w = DVec3::new(delta[0], delta[1], delta[2]);
    let mut t = DVec3::new(delta[3], delta[4], delta[5]);
    if w.length() > 0.3 {
        w *= 0.3 / w.length();
    }
    if t.length() > 0.2 * diameter {
        t *= 0.2 * diameter / t.length();
    }
    let q = photopose_render::pose::quat_from_rodrigues(w);
    let rotation = (q * pose.rotation).normalize();
    let translation = q * (pose.translation - pivot) + pivot + t;
    Isometry3::new(rotation, translation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_are_validated_by_field() {
        let o = Options { min_support: 1.5, ..Default::default() };
        assert!(o.validate().unwrap_err().to_string().contains("options.min_support"));
        let o = Options { coarsest_stride: 3, ..Default::default() };
        assert!(o.validate().unwrap_err().to_string().contains("coarsest_stride"));
        for (o, field) in [
            (Options { confirmed_edge_support: f64::NAN, ..Default::default() }, "options.confirmed_edge_support"),
            (Options { confirmed_edge_support: 1.2, ..Default::default() }, "options.confirmed_edge_support"),
            (Options { edge_verdict: f64::NAN, ..Default::default() }, "options.edge_verdict"),
            (Options { edge_verdict: -0.1, ..Default::default() }, "options.edge_verdict"),
            (Options { rescue_deg: 0.0, ..Default::default() }, "options.rescue_deg"),
            (Options { rescue_deg: f64::INFINITY, ..Default::default() }, "options.rescue_deg"),
            (Options { unconfirmed_depth_sigma: f64::NAN, ..Default::default() }, "options.unconfirmed_depth_sigma"),
        ] {
            assert!(o.validate().unwrap_err().to_string().contains(field), "{field}");
        }
        assert!(Options::default().validate().is_ok());
    }

    #[test]
    fn the_update_rotates_about_the_pivot() {
        let pose = Isometry3::from_translation(DVec3::new(0.0, 0.0, 500.0));
        let pivot = DVec3::new(0.0, 0.0, 500.0);
        let d = V6::from_column_slice(&[0.0, 0.1, 0.0, 0.0, 0.0, 0.0]);
        let p = update(&pose, pivot, &d, 100.0);
        assert!((p.translation - pivot).length() < 1e-12);
        assert!(
            (photopose_render::pose::rotation_distance_deg(p.rotation, DQuat::IDENTITY) - 0.1f64.to_degrees()).abs()
                < 1e-9
        );
    }
}
