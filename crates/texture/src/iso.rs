//! ISO 25178-2 areal field parameters of a (levelled) surface: height parameters Sa, Sq,
//! Ssk, Sku, Sp, Sv, Sz and the hybrid parameter Sdq. Heights in µm; Sdq is dimensionless.
//! Missing points (NaN) are skipped; Sdq uses only complete finite-difference stencils.
//! Spatial parameters Sal and Str come from the areal autocorrelation function (ACF)
//! computed by FFT ([`spatial`]).

use serde::Serialize;

use crate::Surface;

/// The parameters of one surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IsoParameters {
    /// Arithmetic mean height, µm.
    pub sa: f64,
    /// Root mean square height, µm.
    pub sq: f64,
    /// Skewness.
    pub ssk: f64,
    /// Kurtosis.
    pub sku: f64,
    /// Maximum peak height, µm.
    pub sp: f64,
    /// Maximum pit depth, µm (positive).
    pub sv: f64,
    /// Maximum height Sp + Sv, µm.
    pub sz: f64,
    /// Root mean square gradient.
    pub sdq: f64,
}

/// Compute the parameters about the mean height of the surface as given (level it first
/// with [`Surface::level`] for a form-removed evaluation).
pub fn parameters(s: &Surface) -> IsoParameters {
    let valid: Vec<f64> = s.z_um.iter().copied().filter(|z| z.is_finite()).collect();
    let n = valid.len().max(1) as f64;
    let mean = valid.iter().sum::<f64>() / n;
    let (mut a, mut q2, mut c3, mut c4) = (0.0, 0.0, 0.0, 0.0);
    let (mut hi, mut lo) = (f64::NEG_INFINITY, f64::INFINITY);
    for z in &valid {
        let d = z - mean;
        a += d.abs();
        q2 += d * d;
        c3 += d * d * d;
        c4 += d * d * d * d;
        hi = hi.max(d);
        lo = lo.min(d);
    }
    let sq = (q2 / n).sqrt();
    // Gradients by central differences (heights µm, pitch mm -> slope = dz / (1000 dx)).
    let (mut g2, mut m) = (0.0, 0usize);
    for y in 1..s.ny - 1 {
        for x in 1..s.nx - 1 {
            let (l, r, u, d) = (s.at(x - 1, y), s.at(x + 1, y), s.at(x, y - 1), s.at(x, y + 1));
            if l.is_finite() && r.is_finite() && u.is_finite() && d.is_finite() {
                let gx = (r - l) / (2.0 * s.dx_mm * 1000.0);
                let gy = (d - u) / (2.0 * s.dy_mm * 1000.0);
                g2 += gx * gx + gy * gy;
                m += 1;
            }
        }
    }
    IsoParameters {
        sa: a / n,
        sq,
        ssk: if sq > 0.0 { c3 / n / sq.powi(3) } else { 0.0 },
        sku: if sq > 0.0 { c4 / n / sq.powi(4) } else { 0.0 },
        sp: hi,
        sv: -lo,
        sz: hi - lo,
        sdq: (g2 / m.max(1) as f64).sqrt(),
    }
}

/// ISO 25178-2 spatial parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpatialParameters {
    /// Autocorrelation length: the shortest horizontal distance at which the normalised ACF
    /// falls to `threshold`, mm.
    pub sal_mm: f64,
    /// Texture aspect ratio: shortest over longest such distance (0..1; 1 = isotropic).
    /// `None` where the ACF does not fall to the threshold within half the field in some
    /// direction (a strongly directional texture: Str is then below `sal / half field`).
    pub str: Option<f64>,
    /// Direction of the longest decay length (the lay), degrees from +x towards +y, [0, 180).
    pub lay_deg: f64,
    /// The threshold used (ISO default 0.2).
    pub threshold: f64,
}

/// Sal and Str of a surface from its ACF. Missing points are filled first and the mean
/// removed. `periodic`: the surface tiles (a synthesis), so the ACF is circular; otherwise
/// the surface is zero-padded to twice its size (the biased estimate, which decays at the
/// borders). Decay lengths are found along rays every 0.5 degrees, out to half the field.
pub fn spatial(s: &Surface, periodic: bool, threshold: f64) -> SpatialParameters {
    use rustfft::num_complex::Complex;
    let mut f = s.clone();
    f.fill_missing();
    let mean = f.z_um.iter().sum::<f64>() / f.z_um.len() as f64;
    let (px, py) = if periodic { (f.nx, f.ny) } else { (2 * f.nx, 2 * f.ny) };
    let mut buf = vec![Complex::new(0.0, 0.0); px * py];
    for y in 0..f.ny {
        for x in 0..f.nx {
            buf[y * px + x].re = f.at(x, y) - mean;
        }
    }
    crate::spectrum::fft2(&mut buf, px, py, false);
    for c in &mut buf {
        *c = Complex::new(c.norm_sqr(), 0.0);
    }
    crate::spectrum::fft2(&mut buf, px, py, true);
    let zero = buf[0].re;
    let acf = |x: f64, y: f64| -> f64 {
        // Bilinear, with the circular wrap of the (padded) array.
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |i: f64, j: f64| {
            buf[(j as i64).rem_euclid(py as i64) as usize * px + (i as i64).rem_euclid(px as i64) as usize].re
        };
        ((at(x0, y0) * (1.0 - fx) + at(x0 + 1.0, y0) * fx) * (1.0 - fy)
            + (at(x0, y0 + 1.0) * (1.0 - fx) + at(x0 + 1.0, y0 + 1.0) * fx) * fy)
            / zero
    };
    let r_max = 0.5 * (f.nx as f64 * f.dx_mm).min(f.ny as f64 * f.dy_mm);
    let dr = 0.25 * f.dx_mm.min(f.dy_mm);
    let (mut shortest, mut longest, mut all_decay) = (f64::INFINITY, 0.0f64, true);
    // The lay: the ray with the longest decay; among rays that never decay, the one whose
    // ACF stays highest on average.
    let (mut lay, mut best) = (0.0, f64::NEG_INFINITY);
    for step in 0..360 {
        let th = (step as f64 * 0.5).to_radians();
        let (c, sn) = (th.cos(), th.sin());
        let (mut prev, mut r, mut sum, mut n) = (1.0, 0.0, 0.0, 0.0);
        let mut found = None;
        while r < r_max {
            r += dr;
            let v = acf(r * c / f.dx_mm, r * sn / f.dy_mm);
            sum += v;
            n += 1.0;
            if v <= threshold {
                // Linear interpolation between the last two samples.
                found = Some(r - dr * (threshold - v) / (prev - v));
                break;
            }
            prev = v;
        }
        let score = match found {
            Some(l) => {
                shortest = shortest.min(l);
                longest = longest.max(l);
                l
            }
            None => {
                all_decay = false;
                r_max * (2.0 + sum / n)
            }
        };
        if score > best {
            (best, lay) = (score, step as f64 * 0.5);
        }
    }
    SpatialParameters { sal_mm: shortest, str: all_decay.then(|| shortest / longest), lay_deg: lay, threshold }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-12)
    }

    #[test]
    fn plane_is_all_zero() {
        let mut s = Surface::from_fn(32, 32, 0.01, 0.01, |x, y| 5.0 + 3.0 * x + 2.0 * y).unwrap();
        s.level();
        let p = parameters(&s);
        assert!(p.sa < 1e-9 && p.sq < 1e-9 && p.sz < 1e-9 && p.sdq < 1e-9, "{p:?}");
    }

    #[test]
    fn sine_by_hand() {
        // z = A sin(2 pi x / L), whole periods: Sa = 2A/pi, Sq = A/sqrt2, Ssk = 0, Sku = 1.5,
        // Sz = 2A, Sdq = A (2 pi / L) / sqrt2 (in units of µm per µm).
        let (a, l, n, dx) = (2.0, 0.1, 400, 0.001); // 4 periods, 100 samples per period
        let s = Surface::from_fn(n, 16, dx, dx, |x, _| a * (2.0 * PI * x / l).sin()).unwrap();
        let p = parameters(&s);
        assert!(close(p.sa, 2.0 * a / PI, 1e-3), "{p:?}");
        assert!(close(p.sq, a / 2f64.sqrt(), 1e-3));
        assert!(p.ssk.abs() < 1e-6);
        assert!(close(p.sku, 1.5, 1e-3));
        assert!(close(p.sz, 2.0 * a, 1e-3));
        let slope = a * 2.0 * PI / (l * 1000.0);
        // Central differences see sin(k dx)/(k dx) of the slope; the border columns the
        // stencil skips cost a few 0.1% on 4 periods.
        let k = 2.0 * PI / l * dx;
        assert!(close(p.sdq, slope / 2f64.sqrt() * k.sin() / k, 5e-3), "{} vs {}", p.sdq, slope / 2f64.sqrt());
    }

    #[test]
    fn crossed_sines_by_hand() {
        // z = A sin(kx) + B sin(ky): Sq = sqrt((A^2 + B^2) / 2), Sz = 2 (A + B).
        let (a, b) = (1.0, 0.5);
        let s = Surface::from_fn(200, 200, 0.001, 0.001, |x, y| {
            a * (2.0 * PI * x / 0.05).sin() + b * (2.0 * PI * y / 0.04).sin()
        })
        .unwrap();
        let p = parameters(&s);
        assert!(close(p.sq, ((a * a + b * b) / 2.0).sqrt(), 1e-3), "{p:?}");
        assert!(close(p.sz, 2.0 * (a + b), 2e-3));
        // Sum of independent sines: Sku = (3/2)(A^4 + B^4)/(A^2 + B^2)^2 ... + cross terms:
        // E[(X+Y)^4] = E X^4 + 6 E X^2 E Y^2 + E Y^4 with E X^4 = 3A^4/8, E X^2 = A^2/2.
        let m4 = 3.0 * a.powi(4) / 8.0 + 6.0 * (a * a / 2.0) * (b * b / 2.0) + 3.0 * b.powi(4) / 8.0;
        let sku = m4 / ((a * a + b * b) / 2.0).powi(2);
        assert!(close(p.sku, sku, 2e-3), "{} vs {sku}", p.sku);
    }

    #[test]
    fn sal_and_str_of_crossed_sines_by_hand() {
        // z = sin(2 pi x / L) + sin(2 pi y / L): ACF(t) = (cos(2 pi tx / L) + cos(2 pi ty / L)) / 2.
        // Along an axis it reaches 0.2 at t = acos(-0.6) L / (2 pi); along a diagonal at
        // t = acos(0.2) sqrt2 L / (2 pi). Sal is the diagonal one, Str their ratio.
        let (l, n, dx) = (0.064, 256, 0.001); // 64 samples per period, 4 periods
        let s = Surface::from_fn(n, n, dx, dx, |x, y| (2.0 * PI * x / l).sin() + (2.0 * PI * y / l).sin()).unwrap();
        let axis = (-0.6f64).acos() * l / (2.0 * PI);
        let diag = 0.2f64.acos() * 2f64.sqrt() * l / (2.0 * PI);
        let p = spatial(&s, true, 0.2);
        assert!(close(p.sal_mm, diag, 2e-3), "Sal {} vs {diag}", p.sal_mm);
        let str = p.str.unwrap();
        assert!(close(str, diag / axis, 3e-3), "Str {str} vs {}", diag / axis);
        assert!(p.lay_deg % 90.0 < 1.0 || p.lay_deg % 90.0 > 89.0, "{p:?}");
        // The zero-padded (non-periodic) estimate is biased low by (1 - t/field) per axis.
        let q = spatial(&s, false, 0.2);
        assert!(close(q.sal_mm, diag, 0.06), "Sal {} vs {diag}", q.sal_mm);
    }

    #[test]
    fn a_lay_in_one_direction_has_no_str() {
        // Grooves along y: the ACF never decays along y, the lay is 90 degrees.
        let (l, n, dx) = (0.032, 128, 0.001);
        let s = Surface::from_fn(n, n, dx, dx, |x, _| (2.0 * PI * x / l).sin()).unwrap();
        let p = spatial(&s, true, 0.2);
        assert!(p.str.is_none() && (p.lay_deg - 90.0).abs() < 1.0, "{p:?}");
        let want = 0.2f64.acos() * l / (2.0 * PI);
        assert!(close(p.sal_mm, want, 2e-3), "Sal {} vs {want}", p.sal_mm);
    }
}
