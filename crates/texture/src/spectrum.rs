//! Spectral analysis and synthesis of height maps.
//!
//! Analysis: the windowed 2D spectrum of a levelled surface, its most prominent peaks
//! (frequency, orientation, amplitude) and the radially averaged amplitude of the rest.
//! Synthesis: a tileable height map of any size and pitch whose spectrum holds the peaks
//! (at the nearest frequency the new grid can represent, with seeded random phases) plus a
//! background with the radial profile of the measurement, scaled so the total RMS height
//! (Sq) equals the measurement's.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::Serialize;

use crate::Surface;

/// One prominent spatial frequency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Peak {
    /// Frequency along x, cycles per mm.
    pub fx: f64,
    /// Frequency along y, cycles per mm.
    pub fy: f64,
    /// |f|, cycles per mm.
    pub freq: f64,
    /// Direction of the wave vector from +x towards +y, degrees in [0, 180).
    pub orientation_deg: f64,
    /// Amplitude of the sinusoid, µm.
    pub amplitude_um: f64,
}

/// What the analysis keeps for synthesis.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// Prominent peaks, strongest first.
    pub peaks: Vec<Peak>,
    /// Radially averaged amplitude spectrum of everything but the peaks: (cycles/mm,
    /// relative amplitude per bin), increasing frequency.
    pub radial: Vec<(f64, f64)>,
    /// RMS height of the levelled measurement, µm.
    pub sq_um: f64,
    /// Frequency resolution along x and y, cycles per mm.
    pub df: (f64, f64),
}

pub(crate) fn fft2(data: &mut [Complex<f64>], nx: usize, ny: usize, inverse: bool) {
    use rayon::prelude::*;
    let mut planner = FftPlanner::new();
    let (fx, fy) = if inverse {
        (planner.plan_fft_inverse(nx), planner.plan_fft_inverse(ny))
    } else {
        (planner.plan_fft_forward(nx), planner.plan_fft_forward(ny))
    };
    data.par_chunks_exact_mut(nx).for_each(|row| fx.process(row));
    // Columns: transpose, transform rows, transpose back (cache-friendly and parallel).
    let mut t = transpose(data, nx, ny);
    t.par_chunks_exact_mut(ny).for_each(|row| fy.process(row));
    data.copy_from_slice(&transpose(&t, ny, nx));
}

/// Blocked transpose of an `ny x nx` row-major matrix into `nx x ny`.
fn transpose(src: &[Complex<f64>], nx: usize, ny: usize) -> Vec<Complex<f64>> {
    use rayon::prelude::*;
    const B: usize = 32;
    let mut dst = vec![Complex::new(0.0, 0.0); nx * ny];
    dst.par_chunks_mut(B * ny).enumerate().for_each(|(bx, out)| {
        let x0 = bx * B;
        let x1 = (x0 + B).min(nx);
        for y0 in (0..ny).step_by(B) {
            for y in y0..(y0 + B).min(ny) {
                for x in x0..x1 {
                    out[(x - x0) * ny + y] = src[y * nx + x];
                }
            }
        }
    });
    dst
}

/// Signed frequency index of bin k of an n-point FFT.
fn signed(k: usize, n: usize) -> i64 {
    if k <= n / 2 { k as i64 } else { k as i64 - n as i64 }
}

/// Analyse a surface: remove its form (least-squares polynomial of total degree
/// `form_order`: 1 a plane, 2 for curved parts), fill missing points with the mean, apply a
/// Hann window, and find up to `max_peaks` spectral peaks that stand `prominence` times
/// above the radially averaged background at their frequency.
pub fn analyse(surface: &Surface, form_order: usize, max_peaks: usize, prominence: f64) -> Analysis {
    let mut s = surface.clone();
    s.remove_polynomial(form_order);
    let (nx, ny) = (s.nx, s.ny);
    let valid: Vec<f64> = s.z_um.iter().copied().filter(|z| z.is_finite()).collect();
    let mean = valid.iter().sum::<f64>() / valid.len().max(1) as f64;
    let sq = (valid.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / valid.len().max(1) as f64).sqrt();
    let hann = |i: usize, n: usize| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos();
    let mut wsum = 0.0;
    let mut data: Vec<Complex<f64>> = (0..nx * ny)
        .map(|i| {
            let w = hann(i % nx, nx) * hann(i / nx, ny);
            wsum += w;
            let z = s.z_um[i];
            Complex::new(if z.is_finite() { (z - mean) * w } else { 0.0 }, 0.0)
        })
        .collect();
    fft2(&mut data, nx, ny, false);
    // Amplitude of a sinusoid from its (one-sided) bin: 2 |F| / sum(w).
    let amp: Vec<f64> = data.iter().map(|c| 2.0 * c.norm() / wsum).collect();
    let (dfx, dfy) = (1.0 / (nx as f64 * s.dx_mm), 1.0 / (ny as f64 * s.dy_mm));
    let freq_of = |k: usize| {
        let (kx, ky) = (signed(k % nx, nx), signed(k / nx, ny));
        (kx as f64 * dfx, ky as f64 * dfy)
    };
    // Radial background: median amplitude in rings one bin wide.
    let df = dfx.max(dfy);
    let nbins = ((0.5 / s.dx_mm).hypot(0.5 / s.dy_mm) / df).ceil() as usize + 2;
    let mut rings: Vec<Vec<f64>> = vec![Vec::new(); nbins];
    for (k, a) in amp.iter().enumerate() {
        let (f1, f2) = freq_of(k);
        let b = (f1.hypot(f2) / df).round() as usize;
        if b > 0 && b < nbins {
            rings[b].push(*a);
        }
    }
    let median = |v: &mut Vec<f64>| {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let background: Vec<f64> = rings.iter_mut().map(median).collect();
    // Peaks: local maxima of the amplitude (8-neighbourhood, periodic), one of each
    // conjugate pair, well above the ring's background. A Hann-windowed sinusoid between
    // bins spreads over neighbours: sum the 3x3 power around the maximum.
    let at = |kx: i64, ky: i64| amp[(ky.rem_euclid(ny as i64) as usize) * nx + kx.rem_euclid(nx as i64) as usize];
    let mut peaks = Vec::new();
    for (k, &a) in amp.iter().enumerate().skip(1) {
        let (kx, ky) = (signed(k % nx, nx), signed(k / nx, ny));
        if ky < 0 || (ky == 0 && kx <= 0) {
            continue;
        }
        let (f1, f2) = freq_of(k);
        let b = (f1.hypot(f2) / df).round() as usize;
        if b < 2 || b >= nbins || a < prominence * background[b] {
            continue;
        }
        if (-1..=1).any(|dy| (-1..=1).any(|dx| (dx, dy) != (0, 0) && at(kx + dx, ky + dy) > a)) {
            continue;
        }
        // By Parseval, a windowed sinusoid of amplitude A has sum(amp^2) = (1.5 A)^2 over
        // its lobe for the 2D Hann window (1.5 = sqrt of the window's noise bandwidth per
        // axis, squared over two axes); the 3x3 neighbourhood holds nearly all of it.
        let energy: f64 =
            (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (dx, dy))).map(|(dx, dy)| at(kx + dx, ky + dy).powi(2)).sum();
        let amplitude = (energy / (1.5 * 1.5)).sqrt();
        let mut o = f2.atan2(f1).to_degrees();
        if o < 0.0 {
            o += 180.0;
        }
        if o >= 180.0 {
            o -= 180.0;
        }
        peaks.push(Peak { fx: f1, fy: f2, freq: f1.hypot(f2), orientation_deg: o, amplitude_um: amplitude });
    }
    peaks.sort_by(|a, b| b.amplitude_um.total_cmp(&a.amplitude_um));
    peaks.truncate(max_peaks);
    let radial = background.iter().enumerate().skip(1).map(|(b, a)| (b as f64 * df, *a)).collect();
    Analysis { peaks, radial, sq_um: sq, df: (dfx, dfy) }
}

/// Reshape `target`'s height distribution to `reference`'s by quantile mapping (keeps the
/// rank order, so the pattern and its tiling stay; Sa, Sq, Ssk, Sku follow the reference).
/// NaNs in the reference are ignored.
pub fn match_histogram(target: &mut Surface, reference: &Surface) {
    let mut refv: Vec<f64> = reference.z_um.iter().copied().filter(|z| z.is_finite()).collect();
    if refv.is_empty() {
        return;
    }
    refv.sort_by(f64::total_cmp);
    let mean = refv.iter().sum::<f64>() / refv.len() as f64;
    let mut order: Vec<usize> = (0..target.z_um.len()).collect();
    order.sort_by(|&a, &b| target.z_um[a].total_cmp(&target.z_um[b]));
    let n = order.len();
    for (rank, &i) in order.iter().enumerate() {
        // Quantile (rank + 0.5) / n of the reference, linearly interpolated.
        let q = (rank as f64 + 0.5) / n as f64 * refv.len() as f64 - 0.5;
        let lo = q.floor().clamp(0.0, (refv.len() - 1) as f64) as usize;
        let hi = (lo + 1).min(refv.len() - 1);
        let w = (q - lo as f64).clamp(0.0, 1.0);
        target.z_um[i] = refv[lo] * (1.0 - w) + refv[hi] * w - mean;
    }
}

/// Synthesise, then make the height distribution follow `reference` while keeping the
/// peaks: alternate histogram matching with restoring the peaks' amplitudes in the spectrum
/// (an iterative amplitude-adjusted Fourier scheme), ending on the histogram.
pub fn synthesize_matched(a: &Analysis, p: &SynthParams, reference: &Surface, iterations: usize) -> Surface {
    let mut s = synthesize(a, p);
    let n = s.nx;
    let df = 1.0 / (n as f64 * p.pitch_mm);
    let idx = |kx: i64, ky: i64| (ky.rem_euclid(n as i64) as usize) * n + kx.rem_euclid(n as i64) as usize;
    for _ in 0..iterations {
        match_histogram(&mut s, reference);
        let mut spec: Vec<Complex<f64>> = s.z_um.iter().map(|&z| Complex::new(z, 0.0)).collect();
        fft2(&mut spec, n, n, false);
        for pk in &a.peaks {
            let (kx, ky) = ((pk.fx / df).round() as i64, (pk.fy / df).round() as i64);
            // Forward DFT of a sinusoid of amplitude A: |F| = A n^2 / 2 at k and -k.
            let want = pk.amplitude_um * (n * n) as f64 / 2.0;
            for k in [idx(kx, ky), idx(-kx, -ky)] {
                let c = spec[k];
                spec[k] = if c.norm() > 0.0 { c * (want / c.norm()) } else { Complex::new(want, 0.0) };
            }
        }
        fft2(&mut spec, n, n, true);
        let norm = (n * n) as f64;
        for (z, c) in s.z_um.iter_mut().zip(&spec) {
            *z = c.re / norm;
        }
    }
    match_histogram(&mut s, reference);
    s
}

/// Parameters of a synthesis.
#[derive(Debug, Clone)]
pub struct SynthParams {
    /// Samples per side (the map is square and tiles seamlessly).
    pub size: usize,
    /// Pitch, mm per sample.
    pub pitch_mm: f64,
    /// Seed of the random phases.
    pub seed: u64,
}

/// SplitMix64: a tiny seeded generator for the phases (reproducible across platforms).
struct SplitMix(u64);

impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A uniform phase in [0, 2 pi) from a hash of (seed, kx, ky).
fn phase(seed: u64, kx: i64, ky: i64) -> f64 {
    let mut r = SplitMix(
        seed ^ (kx as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (ky as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f),
    );
    r.next_f64();
    r.next_f64() * std::f64::consts::TAU
}

/// Synthesise a tileable surface from an analysis.
///
/// Built directly as the half spectrum of a real map (kx in 0..=n/2, every ky), held column
/// by column so the inverse transform runs as parallel complex FFTs along y followed by
/// parallel complex-to-real FFTs along x.
///
/// # Panics
/// If [`crate::surface::check_tile`] refuses the size or pitch (check them where they are read).
pub fn synthesize(a: &Analysis, p: &SynthParams) -> Surface {
    use rayon::prelude::*;
    if let Err(e) = crate::surface::check_tile(p.size, p.pitch_mm) {
        panic!("synthesize called with an invalid tile: {e}");
    }
    let n = p.size & !1; // even, so the Nyquist bin is well defined
    let nh = n / 2 + 1;
    let df = 1.0 / (n as f64 * p.pitch_mm);
    let half = n as i64 / 2;
    let radial_at = |f: f64| -> f64 {
        if a.radial.is_empty() {
            return 0.0;
        }
        let step = a.radial[0].0;
        let t = f / step - 1.0;
        if t <= 0.0 {
            return a.radial[0].1;
        }
        let i = t.floor() as usize;
        if i + 1 >= a.radial.len() {
            return 0.0; // beyond the measured band
        }
        let w = t - i as f64;
        a.radial[i].1 * (1.0 - w) + a.radial[i + 1].1 * w
    };
    // cols[kx][y]: bin (kx, signed(y)). Each bin's phase is a hash of (seed, kx, ky) so the
    // work can run in any order; bins with kx = 0 are made Hermitian in ky (real result).
    let mut cols = vec![Complex::new(0.0, 0.0); nh * n];
    cols.par_chunks_exact_mut(n).enumerate().for_each(|(kx, col)| {
        let kx = kx as i64;
        if kx == half {
            return; // the unpaired Nyquist column stays zero
        }
        for (y, c) in col.iter_mut().enumerate() {
            let ky = signed(y, n);
            if (kx == 0 && ky <= 0) || ky == -half {
                continue;
            }
            let f = (kx as f64 * df).hypot(ky as f64 * df);
            *c = Complex::from_polar(radial_at(f), phase(p.seed, kx, ky));
        }
        if kx == 0 {
            for y in 1..n / 2 {
                col[n - y] = col[y].conj();
            }
        }
    });
    // Scale the background so that background + peaks have the measured Sq. The inverse
    // transform sums c e^{i k x} unnormalised: a conjugate pair of magnitude |c| is a
    // sinusoid of variance 2|c|^2; the half spectrum holds one of each pair (kx = 0 both).
    let peak_power: f64 = a.peaks.iter().map(|pk| pk.amplitude_um.powi(2) / 2.0).sum();
    let bg_target = (a.sq_um.powi(2) - peak_power).max(0.0).sqrt();
    let bg_var: f64 = cols
        .par_chunks_exact(n)
        .enumerate()
        .map(|(kx, col)| col.iter().map(|c| c.norm_sqr()).sum::<f64>() * if kx == 0 { 1.0 } else { 2.0 })
        .sum();
    let scale = if bg_var > 0.0 { bg_target / bg_var.sqrt() } else { 0.0 };
    cols.par_iter_mut().for_each(|c| *c *= scale);
    // The peaks, at the nearest representable frequency: a sinusoid of amplitude A is the
    // pair (A/2) e^{i phi} at k and its conjugate at -k; store the member with kx >= 0.
    let mut rng = SplitMix(p.seed ^ 0x005e_ed0f_9ea4);
    for pk in &a.peaks {
        let (mut kx, mut ky) = ((pk.fx / df).round() as i64, (pk.fy / df).round() as i64);
        let c = Complex::from_polar(pk.amplitude_um / 2.0, rng.next_f64() * std::f64::consts::TAU);
        if (kx == 0 && ky == 0) || kx.abs() >= half || ky.abs() >= half {
            continue; // the mean, or beyond what the grid can hold
        }
        let mut c = c;
        if kx < 0 {
            (kx, ky, c) = (-kx, -ky, c.conj());
        }
        let col = &mut cols[kx as usize * n..(kx as usize + 1) * n];
        col[ky.rem_euclid(n as i64) as usize] = c;
        if kx == 0 {
            col[(-ky).rem_euclid(n as i64) as usize] = c.conj();
        }
    }
    let mut planner = FftPlanner::new();
    let fy = planner.plan_fft_inverse(n);
    cols.par_chunks_exact_mut(n).for_each(|col| fy.process(col));
    let mut rows = transpose(&cols, n, nh); // rows[y][kx]
    drop(cols);
    let c2r = realfft::RealFftPlanner::<f64>::new().plan_fft_inverse(n);
    let mut z = vec![0.0; n * n];
    z.par_chunks_exact_mut(n).zip(rows.par_chunks_exact_mut(nh)).for_each(|(out, row)| {
        row[0].im = 0.0;
        row[nh - 1].im = 0.0;
        let mut scratch = c2r.make_scratch_vec();
        c2r.process_with_scratch(row, out, &mut scratch).expect("sizes match the plan");
    });
    Surface::new(n, n, p.pitch_mm, p.pitch_mm, z).expect("valid size")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::iso::parameters;
    use std::f64::consts::TAU;

    /// Two sinusoids plus deterministic pseudo-noise.
    fn test_surface() -> Surface {
        let mut r = SplitMix(3);
        let noise: Vec<f64> = (0..256 * 256).map(|_| r.next_f64() - 0.5).collect();
        let s = Surface::from_fn(256, 256, 0.002, 0.002, |x, y| {
            2.0 * (TAU * 20.0 * x).sin() + 1.0 * (TAU * (15.0 * x + 30.0 * y)).cos()
        })
        .unwrap();
        let z = s.z_um.iter().zip(&noise).map(|(z, n)| z + 0.4 * n).collect();
        Surface::new(256, 256, 0.002, 0.002, z).unwrap()
    }

    #[test]
    fn finds_the_prominent_frequencies_and_amplitudes() {
        let a = analyse(&test_surface(), 1, 4, 8.0);
        assert!(a.peaks.len() >= 2, "{:?}", a.peaks);
        let (p1, p2) = (a.peaks[0], a.peaks[1]);
        // 20 cycles/mm along x; (15, 30) cycles/mm. One bin is 1/(256*0.002) = 1.95 /mm.
        assert!((p1.fx - 20.0).abs() <= a.df.0 && p1.fy.abs() <= a.df.1, "{p1:?}");
        assert!((p1.amplitude_um - 2.0).abs() < 0.2, "{p1:?}");
        assert!((p2.fx - 15.0).abs() <= a.df.0 && (p2.fy - 30.0).abs() <= a.df.1, "{p2:?}");
        assert!((p2.amplitude_um - 1.0).abs() < 0.1, "{p2:?}");
    }

    #[test]
    fn histogram_matching_copies_the_distribution() {
        let r = Surface::from_fn(64, 64, 0.01, 0.01, |x, y| (x * 40.0).sin().powi(3) * 3.0 + y).unwrap();
        let mut t = Surface::from_fn(64, 64, 0.01, 0.01, |x, y| (x * 13.0 + y * 7.0).sin()).unwrap();
        let before: Vec<usize> = {
            let mut o: Vec<usize> = (0..t.z_um.len()).collect();
            o.sort_by(|&a, &b| t.z_um[a].total_cmp(&t.z_um[b]));
            o
        };
        match_histogram(&mut t, &r);
        let (pr, pt) = (parameters(&r), parameters(&t));
        assert!(
            (pr.sq - pt.sq).abs() < 1e-9 * pr.sq && (pr.ssk - pt.ssk).abs() < 1e-9 && (pr.sku - pt.sku).abs() < 1e-9
        );
        // Rank order kept.
        assert!(before.windows(2).all(|w| t.z_um[w[0]] <= t.z_um[w[1]]));
    }

    #[test]
    fn synthesis_keeps_peaks_and_sq_and_tiles() {
        let src = test_surface();
        let a = analyse(&src, 1, 4, 8.0);
        let s = synthesize(&a, &SynthParams { size: 512, pitch_mm: 0.0015, seed: 42 });
        let b = analyse(&s, 1, 4, 8.0);
        for want in &a.peaks[..2] {
            let got = b
                .peaks
                .iter()
                .find(|p| (p.fx - want.fx).abs() <= b.df.0 * 1.5 && (p.fy - want.fy).abs() <= b.df.1 * 1.5);
            let got = got.unwrap_or_else(|| panic!("peak {want:?} lost: {:?}", b.peaks));
            assert!((got.amplitude_um - want.amplitude_um).abs() < 0.1 * want.amplitude_um, "{got:?} vs {want:?}");
        }
        let (pa, pb) = (
            parameters(&{
                let mut c = src.clone();
                c.level();
                c
            }),
            parameters(&s),
        );
        assert!((pb.sq - pa.sq).abs() < 0.05 * pa.sq, "Sq {} vs {}", pb.sq, pa.sq);
        // Tiles: the jump across the seam is like any step inside.
        let n = s.nx;
        let seam: f64 = (0..n).map(|y| (s.at(0, y) - s.at(n - 1, y)).abs()).sum::<f64>() / n as f64;
        let inner: f64 = (0..n).map(|y| (s.at(n / 2, y) - s.at(n / 2 - 1, y)).abs()).sum::<f64>() / n as f64;
        assert!(seam < 1.5 * inner, "seam {seam} vs inner {inner}");
        // Same seed, same map; another seed, another map.
        let again = synthesize(&a, &SynthParams { size: 512, pitch_mm: 0.0015, seed: 42 });
        assert_eq!(again.z_um, s.z_um);
        assert_ne!(synthesize(&a, &SynthParams { size: 512, pitch_mm: 0.0015, seed: 43 }).z_um, s.z_um);
    }
}
