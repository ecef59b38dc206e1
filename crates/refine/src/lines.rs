//! Correspondence lines: the contour projected through the calibrated lens, and on each line
//! the distribution of where the photograph puts the part's edge.
//!
//! A line starts at a contour point's projection and runs along the projected contour normal
//! (outward). It is sampled in segments of `stride` pixels from the pyramid level of that
//! stride. Each segment's colour gives a foreground posterior; the likelihood that the edge
//! lies at offset `d` (segments) is the product over segments of a smoothed step (foreground
//! inside, background outside) mixed with those posteriors. The mean and variance of the
//! normalised distribution are the measurement and its uncertainty.

use glam::{DVec2, DVec3};
use photopose_render::Camera;
use photopose_render::pose::Isometry3;

use crate::histogram::ColorModel;
use crate::pyramid::Pyramid;
use crate::silhouette::ContourPoint;

/// Segments sampled on each side of the line's centre.
pub const HALF_SAMPLES: i32 = 10;
/// Candidate edge offsets reach this far on each side (segments).
pub const HALF_OFFSETS: i32 = 7;
/// Candidate offsets per segment.
const RES: usize = 4;
/// Number of candidate offsets.
const N_OFFSETS: usize = 2 * HALF_OFFSETS as usize * RES + 1;

/// Candidate offset `j`, segments.
fn offset(j: usize) -> f64 {
    (j as f64 - f64::from(HALF_OFFSETS) * RES as f64) / RES as f64
}

/// The smoothed step `h_f(x)` at every sample-minus-offset difference:
/// entry `k * RES + (N_OFFSETS - 1 - j)` is `h_f(sample_k - offset_j)`.
fn step_table() -> &'static [f64] {
    static TABLE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let n = (2 * HALF_SAMPLES) as usize * RES + N_OFFSETS;
        (0..n)
            .map(|i| {
                // i = k * RES + (N_OFFSETS - 1 - j) -> x = (k - HALF_SAMPLES + 0.5) - offset(j)
                let x = (i as f64 - (N_OFFSETS - 1) as f64) / RES as f64 - f64::from(HALF_SAMPLES)
                    + 0.5
                    + f64::from(HALF_OFFSETS);
                0.5 - STEP_AMPLITUDE * (x / (2.0 * STEP_SLOPE)).tanh()
            })
            .collect()
    })
}
/// Amplitude of the smoothed step (below 0.5 so no single pixel is decisive).
const STEP_AMPLITUDE: f64 = 0.43;
/// Slope of the smoothed step, segments.
const STEP_SLOPE: f64 = 0.5;
/// Floor of a line's variance, segments² (a perfect edge is not infinitely certain).
pub const MIN_VARIANCE: f64 = 0.1;

/// A correspondence line in the photograph.
#[derive(Debug, Clone, Copy)]
pub struct Line {
    /// The contour point's projection, px.
    pub centre: DVec2,
    /// Outward unit normal of the projected contour, px.
    pub normal: DVec2,
    /// Derivative of `normal · projection` with respect to the pose update
    /// (rotation about the pivot in camera axes, rad; translation in camera axes, mm), px.
    pub jacobian: [f64; 6],
}

/// What a line measured.
#[derive(Debug, Clone, Copy)]
pub struct LineFit {
    /// Mean offset of the edge from the centre, segments (positive: outward).
    pub mean: f64,
    /// Variance of that offset, segments².
    pub variance: f64,
}

/// Project contour points through `camera` at `cam_from_model`; `pivot` (camera frame, mm)
/// is the centre of the rotation update. Points behind the camera are dropped.
pub fn project(camera: &Camera, cam_from_model: &Isometry3, pivot: DVec3, points: &[ContourPoint]) -> Vec<Line> {
    let k2 = glam::DMat2::from_diagonal(DVec2::new(camera.fx, camera.fy));
    let mut out = Vec::with_capacity(points.len());
    for p in points {
        let x = cam_from_model.transform_point(p.model);
        if !(x.z > 1e-6) {
            continue;
        }
        let xn = DVec2::new(x.x / x.z, x.y / x.z);
        let (d, jd) = camera.distortion.distort_with_jacobian(xn);
        let centre = DVec2::new(camera.fx * d.x + camera.cx, camera.fy * d.y + camera.cy);
        let j = k2 * jd; // d pixel / d normalised
        let tangent = j * p.normal.perp();
        let mut normal = tangent.perp().normalize_or_zero();
        if normal.dot(j * p.normal) < 0.0 {
            normal = -normal;
        }
        if normal == DVec2::ZERO || !centre.is_finite() {
            continue;
        }
        // d normalised / d X_cam
        let iz = 1.0 / x.z;
        let dn_dx = [DVec3::new(iz, 0.0, -x.x * iz * iz), DVec3::new(0.0, iz, -x.y * iz * iz)];
        // Row vector g = normal^T J d(normalised)/dX (1x3).
        let nj = j.transpose() * normal;
        let g = dn_dx[0] * nj.x + dn_dx[1] * nj.y;
        // dX/d(omega) = -[X - pivot]x, dX/d(t) = I: g^T (-[r]x) = (r x g)^T.
        let r = x - pivot;
        let rot = r.cross(g);
        out.push(Line { centre, normal, jacobian: [rot.x, rot.y, rot.z, g.x, g.y, g.z] });
    }
    out
}

/// Foreground posteriors of the line's segments at `level` (stride 2^level px), or `None`
/// when the line's centre is outside the image. Segments outside the image get 0.5.
fn posteriors(pyr: &Pyramid, level: usize, colors: &ColorModel, line: &Line, out: &mut Vec<f64>) -> bool {
    let stride = (1usize << level) as f64;
    out.clear();
    if pyr.sample(0, line.centre).is_none() {
        return false;
    }
    for k in -HALF_SAMPLES..HALF_SAMPLES {
        let x = f64::from(k) + 0.5;
        let p = line.centre + line.normal * (x * stride);
        out.push(pyr.sample(level, p).map_or(0.5, |c| f64::from(colors.p_fg(c))));
    }
    true
}

/// The edge-offset distribution on one line; `None` when the line is outside the image.
pub fn fit(pyr: &Pyramid, level: usize, colors: &ColorModel, line: &Line, scratch: &mut Vec<f64>) -> Option<LineFit> {
    if !posteriors(pyr, level, colors, line, scratch) {
        return None;
    }
    let mut ll = [0.0f64; N_OFFSETS];
    let table = step_table();
    for (j, slot) in ll.iter_mut().enumerate() {
        let mut s = 0.0;
        for (k, pf) in scratch.iter().enumerate() {
            // Sample k sits at k - HALF_SAMPLES + 0.5; offset j at (j - HALF_OFFSETS * RES) / RES.
            let hf = table[k * RES + N_OFFSETS - 1 - j];
            s += (hf * pf + (1.0 - hf) * (1.0 - pf)).ln();
        }
        *slot = s;
    }
    let max = ll.iter().copied().fold(f64::MIN, f64::max);
    let (mut z, mut m1, mut m2) = (0.0, 0.0, 0.0);
    for (j, l) in ll.iter().enumerate() {
        let p = (l - max).exp();
        let d = offset(j);
        z += p;
        m1 += p * d;
        m2 += p * d * d;
    }
    let mean = m1 / z;
    let variance = (m2 / z - mean * mean).max(MIN_VARIANCE);
    Some(LineFit { mean, variance })
}

/// Colours on the inner and outer parts of the lines (at `level`), for colour histograms:
/// segments from `gap` to `HALF_SAMPLES` segments away from the centre on each side.
pub fn side_colors(pyr: &Pyramid, level: usize, lines: &[Line], gap: i32) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let stride = (1usize << level) as f64;
    let (mut fg, mut bg) = (Vec::new(), Vec::new());
    for line in lines {
        for k in gap..HALF_SAMPLES {
            let x = (f64::from(k) + 0.5) * stride;
            if let Some(c) = pyr.sample(level, line.centre - line.normal * x) {
                fg.push(c);
            }
            if let Some(c) = pyr.sample(level, line.centre + line.normal * x) {
                bg.push(c);
            }
        }
    }
    (fg, bg)
}

/// Where the edge stage puts the edge on a line's colour profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeLocator {
    /// Where the profile crosses half way between its two ends.
    HalfWay,
    /// Where the profile falls fastest (the peak of its slope, sub-pixel; the middle of a
    /// flat peak): where a symmetric blur centres a step, and nearly unmoved by shading
    /// that ramps towards the rim, which moves the half-way level.
    #[default]
    Steepest,
}

/// Half-length of an edge line, px.
pub const EDGE_REACH: f64 = 4.0;
/// Sample spacing on an edge line, px.
const EDGE_STEP: f64 = 0.5;
/// Samples on an edge line.
const EDGE_SAMPLES: usize = (2.0 * EDGE_REACH / EDGE_STEP) as usize + 1;
/// Least colour contrast (linear RGB distance, 0..255 units) across an edge for it to count.
pub const MIN_EDGE_CONTRAST: f64 = 2.0;

/// Where the profile `f` (1 inside, 0 outside) crosses half way falling, in samples.
fn half_way_crossings(f: &[f64; EDGE_SAMPLES]) -> impl Iterator<Item = f64> + '_ {
    (0..EDGE_SAMPLES - 1)
        .filter(|&k| f[k] >= 0.5 && f[k + 1] < 0.5)
        .map(|k| k as f64 + (f[k] - 0.5) / (f[k] - f[k + 1]))
}

/// Where the profile `f` falls fastest, in samples: each local peak of its fall over one
/// pixel (`f[k - 1] - f[k + 1]`) of at least half the steepest, sub-pixel by a parabola
/// through it and its neighbours; a flat top (a pixel or more within 10 % of the peak, as a
/// box blur makes) by the middle of its width at half the peak.
fn steepest_falls(f: &[f64; EDGE_SAMPLES]) -> impl Iterator<Item = f64> {
    let n = EDGE_SAMPLES;
    let mut g = [0.0f64; EDGE_SAMPLES];
    for k in 1..n - 1 {
        g[k] = f[k - 1] - f[k + 1];
    }
    let peak = g.iter().copied().fold(0.0f64, f64::max);
    // The last sample of the run from `k`, stepping by `dir`, whose fall stays above
    // `level` (`k` itself when its neighbour's does not; never the profile's end samples).
    let run_end = move |k: usize, dir: isize, level: f64| {
        let mut j = k;
        while (1..n - 1).contains(&j.wrapping_add_signed(dir)) && g[j.wrapping_add_signed(dir)] > level {
            j = j.wrapping_add_signed(dir);
        }
        j
    };
    (2..n - 2).filter(move |&k| peak > 0.0 && g[k] >= 0.5 * peak && g[k] >= g[k - 1] && g[k] > g[k + 1]).map(move |k| {
        let top = g[k];
        if run_end(k, 1, 0.9 * top) - run_end(k, -1, 0.9 * top) < 2 {
            let den = g[k - 1] - 2.0 * top + g[k + 1];
            return k as f64 + if den < 0.0 { (0.5 * (g[k - 1] - g[k + 1]) / den).clamp(-0.5, 0.5) } else { 0.0 };
        }
        // The middle between where the fall rises through and drops back below half
        // the peak.
        let half = 0.5 * top;
        let (a, b) = (run_end(k, -1, half), run_end(k, 1, half));
        let left = a as f64 - (g[a] - half) / (g[a] - g[a - 1]).max(1e-12);
        let right = b as f64 + (g[b] - half) / (g[b] - g[b + 1]).max(1e-12);
        0.5 * (left.max(a as f64 - 1.0) + right.min(b as f64 + 1.0))
    })
}

/// The edge on a line at full resolution, for the final, precise stage: the colours on the
/// line (in linear light) are projected on the difference between its inner and outer
/// ends, and the edge is placed on that profile as `locator` says (of several candidates,
/// the nearest the centre, falling from inside to outside). Either way a blurred step is
/// found at the edge whatever its two colours are, where a histogram posterior would
/// shift it towards the less varied side, and gamma encoding towards the darker one.
/// `None` when the line leaves the image, has too little contrast or no candidate.
/// `mean` and `variance` are in px.
pub fn edge_fit(pyr: &Pyramid, line: &Line, locator: EdgeLocator) -> Option<LineFit> {
    const N: usize = EDGE_SAMPLES;
    let mut c = [[0.0f32; 3]; N];
    for (k, slot) in c.iter_mut().enumerate() {
        let x = -EDGE_REACH + k as f64 * EDGE_STEP;
        *slot = pyr.linear().sample(line.centre + line.normal * x)?;
    }
    let end = |range: std::ops::Range<usize>| {
        let n = range.len() as f64;
        let mut m = [0.0f64; 3];
        for k in range {
            for ch in 0..3 {
                m[ch] += f64::from(c[k][ch]) / n;
            }
        }
        m
    };
    let inner = end(0..4);
    let outer = end(N - 4..N);
    let axis = [inner[0] - outer[0], inner[1] - outer[1], inner[2] - outer[2]];
    let contrast2 = axis.iter().map(|a| a * a).sum::<f64>();
    let contrast = contrast2.sqrt();
    if contrast < MIN_EDGE_CONTRAST {
        return None;
    }
    let f: [f64; N] = c.map(|v| (0..3).map(|ch| (f64::from(v[ch]) - outer[ch]) * axis[ch]).sum::<f64>() / contrast2);
    // Of several candidates (in samples, EDGE_STEP apart from -EDGE_REACH), the one nearest
    // the line's centre, px.
    let nearest = |at: &mut dyn Iterator<Item = f64>| {
        at.map(|k| -EDGE_REACH + k * EDGE_STEP).min_by(|a, b| a.abs().total_cmp(&b.abs()))
    };
    let best = match locator {
        EdgeLocator::HalfWay => nearest(&mut half_way_crossings(&f)),
        EdgeLocator::Steepest => nearest(&mut steepest_falls(&f)),
    };
    let mean = best?;
    // Uncertainty grows as contrast falls (noise of a few DN per pixel on either side).
    let variance = (0.05 * (20.0 / contrast).powi(2)).clamp(0.02, 4.0);
    Some(LineFit { mean, variance })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertical edge at x = 20.3 px: red left (inside), blue right (outside).
    #[test]
    fn edges_are_found_half_way_in_linear_light() {
        // A bright-to-dark step blurred in linear light over three pixels, sRGB encoded: the
        // half-way crossing of the encoded values sits in the dark.
        let edge = 20.4;
        let mut img = image::RgbImage::new(48, 8);
        for (x, _, p) in img.enumerate_pixels_mut() {
            let cover = ((edge - x as f64) / 3.0 + 0.5).clamp(0.0, 1.0); // inside (bright) left
            let lin = 0.02 + 0.6 * cover;
            let enc = if lin <= 0.0031308 { 12.92 * lin } else { 1.055 * lin.powf(1.0 / 2.4) - 0.055 };
            let v = (enc * 255.0).round() as u8;
            *p = image::Rgb([v, v, v]);
        }
        let pyr = Pyramid::new(&img, 1, true);
        for (c, locator) in
            [19.5, 20.0, 20.9, 21.3].into_iter().flat_map(|c| [(c, EdgeLocator::HalfWay), (c, EdgeLocator::Steepest)])
        {
            let line = Line { centre: DVec2::new(c, 4.0), normal: DVec2::X, jacobian: [0.0; 6] };
            let f = edge_fit(&pyr, &line, locator).unwrap();
            assert!((c + f.mean - edge).abs() < 0.08, "centre {c}, {locator:?}: edge at {}", c + f.mean);
        }
        // Decoding off (the image taken as linear), the edge moves towards the dark side.
        let raw = Pyramid::new(&img, 1, false);
        let line = Line { centre: DVec2::new(20.0, 4.0), normal: DVec2::X, jacobian: [0.0; 6] };
        let f = edge_fit(&raw, &line, EdgeLocator::HalfWay).unwrap();
        assert!(20.0 + f.mean - edge > 0.3, "{}", 20.0 + f.mean);
    }

    #[test]
    fn the_steepest_fall_is_not_moved_by_shading_that_ramps_towards_the_rim() {
        // Inside, the part darkens towards its rim (0.6 to 0.3 over 10 px, linear light);
        // outside it is dark (0.02); the step is blurred by a Gaussian of 0.8 px, as optics do.
        let edge = 20.4;
        let sigma = 0.8;
        let inside = |x: f64| 0.3 + 0.3 * ((edge - x) / 10.0).clamp(0.0, 1.0);
        let mut img = image::RgbImage::new(48, 8);
        for (x, _, p) in img.enumerate_pixels_mut() {
            // The blurred profile, integrated numerically over the kernel.
            let (mut sum, mut wsum) = (0.0, 0.0);
            for k in -40..=40 {
                let u = f64::from(k) * 0.1;
                let w = (-0.5 * (u / sigma).powi(2)).exp();
                let at = x as f64 + u;
                sum += w * if at < edge { inside(at) } else { 0.02 };
                wsum += w;
            }
            let lin: f64 = sum / wsum;
            let enc = if lin <= 0.0031308 { 12.92 * lin } else { 1.055 * lin.powf(1.0 / 2.4) - 0.055 };
            *p = image::Rgb([(enc * 255.0).round() as u8; 3]);
        }
        let pyr = Pyramid::new(&img, 1, true);
        for c in [19.3, 20.0, 20.6, 21.2] {
            let line = Line { centre: DVec2::new(c, 4.0), normal: DVec2::X, jacobian: [0.0; 6] };
            let steep = c + edge_fit(&pyr, &line, EdgeLocator::Steepest).unwrap().mean;
            let half = c + edge_fit(&pyr, &line, EdgeLocator::HalfWay).unwrap().mean;
            assert!((steep - edge).abs() < 0.1, "centre {c}: steepest fall at {steep}");
            // The half-way level lies above the rim's own brightness: inside the edge.
            assert!(edge - half > 0.2, "centre {c}: half way at {half}");
        }
    }

    #[test]
    fn the_distribution_finds_a_step_edge_to_a_fraction_of_a_segment() {
        let mut img = image::RgbImage::new(64, 16);
        for (x, _, p) in img.enumerate_pixels_mut() {
            *p = match x {
                0..=20 => image::Rgb([220, 30, 30]),
                21..=40 => image::Rgb([30, 30, 220]),
                _ => image::Rgb([30, 220, 30]),
            };
        }
        let pyr = Pyramid::new(&img, 1, true);
        let colors = ColorModel::from_samples(&[[220.0, 30.0, 30.0]], &[[30.0, 30.0, 220.0]]).unwrap();
        let mut scratch = Vec::new();
        for c in [16.0, 18.0, 20.0, 23.0] {
            let line = Line { centre: DVec2::new(c, 8.0), normal: DVec2::X, jacobian: [0.0; 6] };
            let f = fit(&pyr, 0, &colors, &line, &mut scratch).unwrap();
            // The edge between the last red (20) and first blue (21) pixel centres.
            assert!((c + f.mean - 20.5).abs() < 0.6, "centre {c}: mean {}", f.mean);
            assert!(f.variance < 1.0, "variance {}", f.variance);
        }
        // A line in a colour neither histogram has seen has a flat, uncertain distribution.
        let flat = Line { centre: DVec2::new(52.0, 8.0), normal: DVec2::Y, jacobian: [0.0; 6] };
        let f = fit(&pyr, 0, &colors, &flat, &mut scratch).unwrap();
        assert!(f.variance > 10.0 && f.mean.abs() < 0.5, "{f:?}");
        // A line all in the background puts the edge as far inside as it can.
        let out = Line { centre: DVec2::new(30.0, 8.0), normal: DVec2::Y, jacobian: [0.0; 6] };
        assert!(fit(&pyr, 0, &colors, &out, &mut scratch).unwrap().mean < -5.0);
    }
}
