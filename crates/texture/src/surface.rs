//! Height maps: a regular grid of heights in micrometres with the pitch of its samples in
//! millimetres, missing points as NaN; readers for measured surfaces; form removal.
//!
//! Grid layout: row-major, `z[y * nx + x]`, x along the first axis of the instrument.

use std::path::Path;

use photopose_io::limits;

/// Errors reading or processing a surface.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct SurfaceError {
    /// The file (or "surface" for in-memory problems).
    pub path: String,
    /// What is wrong.
    pub message: String,
}

pub(crate) fn err(path: &Path, message: impl Into<String>) -> SurfaceError {
    SurfaceError { path: path.display().to_string(), message: message.into() }
}

/// Check a tile of `n x n` samples at `pitch_mm` (shared by every synthesis).
pub fn check_tile(n: usize, pitch_mm: f64) -> Result<(), SurfaceError> {
    let bad = |message: String| SurfaceError { path: "texture".into(), message };
    if n < 8 {
        return Err(bad(format!("size {n}: give at least 8 samples")));
    }
    limits::check_limit("texture size", n as u64, "MAX_TEXTURE_SIDE").map_err(|e| bad(e.to_string()))?;
    if !(pitch_mm > 0.0 && pitch_mm.is_finite()) {
        return Err(bad(format!("pitch {pitch_mm} mm: must be a positive number")));
    }
    Ok(())
}

/// A measured or synthetic height map.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
    /// Pitch along x, mm.
    pub dx_mm: f64,
    /// Pitch along y, mm.
    pub dy_mm: f64,
    /// Heights, µm, row-major; NaN where the instrument has no point.
    pub z_um: Vec<f64>,
}

impl Surface {
    /// A surface from heights in µm; errors if the sizes do not agree or a pitch is not positive.
    pub fn new(nx: usize, ny: usize, dx_mm: f64, dy_mm: f64, z_um: Vec<f64>) -> Result<Self, SurfaceError> {
        let bad = |m: String| SurfaceError { path: "surface".into(), message: m };
        if nx < 2 || ny < 2 {
            return Err(bad(format!("{nx} x {ny} samples: need at least 2 x 2")));
        }
        if z_um.len() != nx * ny {
            return Err(bad(format!("{} heights for {nx} x {ny} samples", z_um.len())));
        }
        if !(dx_mm > 0.0 && dy_mm > 0.0 && dx_mm.is_finite() && dy_mm.is_finite()) {
            return Err(bad(format!("pitch {dx_mm} x {dy_mm} mm must be positive")));
        }
        Ok(Self { nx, ny, dx_mm, dy_mm, z_um })
    }

    /// A surface sampled from a function of (x, y) in mm returning µm.
    pub fn from_fn(
        nx: usize,
        ny: usize,
        dx_mm: f64,
        dy_mm: f64,
        f: impl Fn(f64, f64) -> f64,
    ) -> Result<Self, SurfaceError> {
        let z = (0..nx * ny).map(|i| f((i % nx) as f64 * dx_mm, (i / nx) as f64 * dy_mm)).collect();
        Self::new(nx, ny, dx_mm, dy_mm, z)
    }

    /// Height at (x, y).
    pub fn at(&self, x: usize, y: usize) -> f64 {
        self.z_um[y * self.nx + x]
    }

    /// Number of valid (non-NaN) points.
    pub fn valid_points(&self) -> usize {
        self.z_um.iter().filter(|z| z.is_finite()).count()
    }

    /// Subtract the least-squares plane through the valid points (form removal, order 1).
    pub fn level(&mut self) {
        self.remove_polynomial(1);
    }

    /// Subtract the least-squares bivariate polynomial of total degree `order` (0..=3)
    /// through the valid points. Coordinates are centred and scaled for conditioning.
    pub fn remove_polynomial(&mut self, order: usize) {
        let order = order.min(3);
        let terms: Vec<(i32, i32)> = (0..=order as i32).flat_map(|d| (0..=d).map(move |i| (d - i, i))).collect();
        let m = terms.len();
        let (cx, cy) = ((self.nx - 1) as f64 / 2.0, (self.ny - 1) as f64 / 2.0);
        let basis = |x: usize, y: usize| -> Vec<f64> {
            let (u, v) = ((x as f64 - cx) / cx.max(1.0), (y as f64 - cy) / cy.max(1.0));
            terms.iter().map(|&(a, b)| u.powi(a) * v.powi(b)).collect()
        };
        let mut ata = vec![0.0; m * m];
        let mut atz = vec![0.0; m];
        for y in 0..self.ny {
            for x in 0..self.nx {
                let z = self.at(x, y);
                if !z.is_finite() {
                    continue;
                }
                let b = basis(x, y);
                for i in 0..m {
                    atz[i] += b[i] * z;
                    for j in 0..m {
                        ata[i * m + j] += b[i] * b[j];
                    }
                }
            }
        }
        let Some(coef) = solve(&mut ata, &mut atz, m) else { return };
        for y in 0..self.ny {
            for x in 0..self.nx {
                let b = basis(x, y);
                let fit: f64 = b.iter().zip(&coef).map(|(b, c)| b * c).sum();
                self.z_um[y * self.nx + x] -= fit;
            }
        }
    }

    /// Fill missing (NaN) points smoothly from their neighbours (push-pull: average the valid
    /// points down an image pyramid, then fill each level's holes from the level below by
    /// bilinear interpolation and relax them with Laplace sweeps). Valid points are
    /// never changed. Returns how many points were filled.
    pub fn fill_missing(&mut self) -> usize {
        let missing = self.z_um.len() - self.valid_points();
        if missing == 0 || missing == self.z_um.len() {
            return 0;
        }
        fill_level(&mut self.z_um, self.nx, self.ny);
        missing
    }
}

/// Push-pull hole filling of one pyramid level (recursive).
fn fill_level(z: &mut [f64], nx: usize, ny: usize) {
    if z.iter().all(|v| v.is_finite()) {
        return;
    }
    let hole: Vec<bool> = z.iter().map(|v| !v.is_finite()).collect();
    let (cx, cy) = (nx.div_ceil(2), ny.div_ceil(2));
    let mut coarse = vec![f64::NAN; cx * cy];
    for j in 0..cy {
        for i in 0..cx {
            let (mut sum, mut n) = (0.0, 0);
            for (x, y) in [(2 * i, 2 * j), (2 * i + 1, 2 * j), (2 * i, 2 * j + 1), (2 * i + 1, 2 * j + 1)] {
                if x < nx && y < ny && z[y * nx + x].is_finite() {
                    sum += z[y * nx + x];
                    n += 1;
                }
            }
            if n > 0 {
                coarse[j * cx + i] = sum / n as f64;
            }
        }
    }
    if cx * cy < nx * ny {
        fill_level(&mut coarse, cx, cy);
    } else {
        // 1 x 1: cannot happen with a valid point present; fall back to the mean.
        let m = z.iter().filter(|v| v.is_finite()).sum::<f64>() / z.iter().filter(|v| v.is_finite()).count() as f64;
        coarse.iter_mut().for_each(|c| *c = m);
    }
    for y in 0..ny {
        for x in 0..nx {
            if hole[y * nx + x] {
                // Coarse sample i sits at fine coordinate 2i + 0.5.
                let (u, v) = (((x as f64 - 0.5) / 2.0).max(0.0), ((y as f64 - 0.5) / 2.0).max(0.0));
                let (i0, j0) = ((u as usize).min(cx - 1), (v as usize).min(cy - 1));
                let (i1, j1) = ((i0 + 1).min(cx - 1), (j0 + 1).min(cy - 1));
                let (fu, fv) = (u - i0 as f64, v - j0 as f64);
                let c = |i: usize, j: usize| coarse[j * cx + i];
                z[y * nx + x] = (c(i0, j0) * (1.0 - fu) + c(i1, j0) * fu) * (1.0 - fv)
                    + (c(i0, j1) * (1.0 - fu) + c(i1, j1) * fu) * fv;
            }
        }
    }
    for _ in 0..16 {
        for y in 0..ny {
            for x in 0..nx {
                if hole[y * nx + x] {
                    let mut sum = 0.0;
                    let mut n = 0.0;
                    for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                        if xx >= 0 && yy >= 0 && (xx as usize) < nx && (yy as usize) < ny {
                            sum += z[yy as usize * nx + xx as usize];
                            n += 1.0;
                        }
                    }
                    z[y * nx + x] = sum / n;
                }
            }
        }
    }
}

/// Gaussian elimination with partial pivoting on an m x m system; None if singular.
fn solve(a: &mut [f64], b: &mut [f64], m: usize) -> Option<Vec<f64>> {
    for c in 0..m {
        let p = (c..m).max_by(|&i, &j| a[i * m + c].abs().total_cmp(&a[j * m + c].abs()))?;
        if a[p * m + c].abs() < 1e-300 {
            return None;
        }
        for k in 0..m {
            a.swap(c * m + k, p * m + k);
        }
        b.swap(c, p);
        for r in c + 1..m {
            let f = a[r * m + c] / a[c * m + c];
            for k in c..m {
                a[r * m + k] -= f * a[c * m + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|k| a[r * m + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * m + r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_removal_leaves_the_residual() {
        let mut s = Surface::from_fn(40, 30, 0.01, 0.01, |x, y| 3.0 + 20.0 * x - 7.0 * y + (x * 900.0).sin()).unwrap();
        s.level();
        // What is left is the sine, minus its own (small) planar part.
        let resid = s
            .z_um
            .iter()
            .enumerate()
            .map(|(i, z)| (z - ((i % 40) as f64 * 0.01 * 900.0).sin()).abs())
            .fold(0.0, f64::max);
        assert!(resid < 0.2, "{resid}");
        let mean: f64 = s.z_um.iter().sum::<f64>() / s.z_um.len() as f64;
        assert!(mean.abs() < 1e-9);
    }

    #[test]
    fn filling_holes_keeps_valid_points_and_interpolates_smooth_surfaces() {
        let f = |x: f64, y: f64| 10.0 * x + 4.0 * y + 2.0;
        let full = Surface::from_fn(64, 48, 0.01, 0.01, f).unwrap();
        let mut s = full.clone();
        // A 10 x 12 hole, a scattered pattern and a missing corner.
        for y in 0..48 {
            for x in 0..64 {
                let hole = (20..30).contains(&x) && (10..22).contains(&y);
                if hole || (x * 7 + y * 3) % 11 == 0 || (x < 3 && y < 3) {
                    s.z_um[y * 64 + x] = f64::NAN;
                }
            }
        }
        let before = s.clone();
        let filled = s.fill_missing();
        assert_eq!(filled, before.z_um.len() - before.valid_points());
        assert_eq!(s.valid_points(), s.z_um.len());
        for (i, (a, b)) in before.z_um.iter().zip(&s.z_um).enumerate() {
            if a.is_finite() {
                assert_eq!(a, b);
            } else {
                // On a plane the fill is close to the plane inside (harmonic); at the corner,
                // where it must extrapolate, it flattens (the plane rises 0.1 µm per point).
                let tol = if i % 64 < 3 && i / 64 < 3 { 0.3 } else { 0.05 };
                assert!((b - full.z_um[i]).abs() < tol, "point {i}: {b} vs {}", full.z_um[i]);
            }
        }
    }

    #[test]
    fn rejects_bad_sizes() {
        assert!(Surface::new(3, 3, 0.1, 0.1, vec![0.0; 8]).is_err());
        assert!(Surface::new(3, 3, 0.0, 0.1, vec![0.0; 9]).is_err());
    }
}
