//! ISO 25178-2 areal field parameters of a (levelled) surface: height parameters Sa, Sq,
//! Ssk, Sku, Sp, Sv, Sz and the hybrid parameter Sdq. Heights in µm; Sdq is dimensionless.
//! Missing points (NaN) are skipped; Sdq uses only complete finite-difference stencils.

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
}
