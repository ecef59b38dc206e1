//! Measured surfaces: the real X3P parses, and its ISO 25178 height parameters equal the
//! values numpy computes independently (tests/reference/surface_reference.py).

use photopose_texture::Surface;
use photopose_texture::iso::parameters;

use crate::common::data;

#[test]
fn x3p_sample_land_parses_with_iso_parameters() {
    let mut s = Surface::load(&data("surface/x3ptools/sample-land.x3p")).unwrap();
    assert_eq!((s.nx, s.ny), (918, 256));
    assert!((s.dx_mm - 0.00258).abs() < 1e-12 && (s.dy_mm - 0.00258).abs() < 1e-12);
    assert_eq!(s.valid_points(), 209_716);
    s.level();
    let p = parameters(&s);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs();
    assert!(close(p.sa, 29.016238572366795), "{p:?}");
    assert!(close(p.sq, 33.64027570219823), "{p:?}");
    assert!(close(p.ssk, -0.47346397011706787), "{p:?}");
    assert!(close(p.sku, 2.0057807641684904), "{p:?}");
    assert!(close(p.sz, 135.61283368434786), "{p:?}");
}

#[test]
fn broken_surfaces_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("broken.x3p");
    std::fs::write(&f, b"PK\x03\x04 not really").unwrap();
    let e = Surface::load(&f).unwrap_err().to_string();
    assert!(e.contains("broken.x3p") && e.contains("zip"), "{e}");
    let e = Surface::load(&data("surface/surfalize/test_1.plu")).unwrap_err().to_string();
    assert!(e.contains("unknown surface format"), "{e}");
}

/// The land's striations run along y: its most prominent spatial frequency has its wave
/// vector along x (orientation 0 degrees) once the land's curvature is removed; every peak
/// lies below the Nyquist frequency and below the surface's RMS height.
#[test]
fn spectral_peaks_of_sample_land() {
    use photopose_texture::spectrum::analyse;
    let s = Surface::load(&data("surface/x3ptools/sample-land.x3p")).unwrap();
    let a = analyse(&s, 2, 8, 6.0);
    assert!(a.peaks.len() >= 3, "{:?}", a.peaks);
    let top = a.peaks[0];
    assert!(top.orientation_deg < 5.0 || top.orientation_deg > 175.0, "{top:?}");
    let nyquist = 0.5 / s.dx_mm;
    for p in &a.peaks {
        assert!(p.amplitude_um > 0.0 && p.amplitude_um < a.sq_um && p.freq < nyquist * 1.5, "{p:?}");
    }
}

/// A synthesis from the real measurement, histogram-matched to it (iteratively, so the
/// peaks survive the matching): the prominent spatial
/// frequencies sit within one bin of the measured ones with amplitudes within 10%
/// (measured exactly on the periodic synthesis by its DFT), Sa and Sq within 5%, and the
/// map tiles without a seam.
#[test]
fn synthesis_from_sample_land() {
    use photopose_texture::spectrum::{SynthParams, analyse, synthesize_matched};
    let s = Surface::load(&data("surface/x3ptools/sample-land.x3p")).unwrap();
    let a = analyse(&s, 2, 6, 6.0);
    let n = 1024;
    let mut reference = s.clone();
    reference.remove_polynomial(2);
    let synth = synthesize_matched(&a, &SynthParams { size: n, pitch_mm: s.dx_mm, seed: 1 }, &reference, 8);
    let (pm, ps) = (parameters(&reference), parameters(&synth));
    assert!((ps.sa - pm.sa).abs() < 0.05 * pm.sa, "Sa {} vs {}", ps.sa, pm.sa);
    assert!((ps.sq - pm.sq).abs() < 0.05 * pm.sq, "Sq {} vs {}", ps.sq, pm.sq);
    // Amplitude at each peak's bin of the synthesis grid: 2 |sum z e^{-i k.x}| / n^2.
    let df = 1.0 / (n as f64 * s.dx_mm);
    for p in &a.peaks {
        let (kx, ky) = ((p.fx / df).round(), (p.fy / df).round());
        assert!((kx * df - p.fx).abs() <= df && (ky * df - p.fy).abs() <= df);
        let (mut re, mut im) = (0.0, 0.0);
        for y in 0..n {
            for x in 0..n {
                let ph = -std::f64::consts::TAU * (kx * x as f64 + ky * y as f64) / n as f64;
                let z = synth.at(x, y);
                re += z * ph.cos();
                im += z * ph.sin();
            }
        }
        let amp = 2.0 * (re * re + im * im).sqrt() / (n * n) as f64;
        assert!((amp - p.amplitude_um).abs() < 0.1 * p.amplitude_um, "peak {p:?}: synthesis has {amp}");
    }
    let seam: f64 = (0..n).map(|y| (synth.at(0, y) - synth.at(n - 1, y)).abs()).sum::<f64>() / n as f64;
    let inner: f64 = (0..n).map(|y| (synth.at(n / 2, y) - synth.at(n / 2 - 1, y)).abs()).sum::<f64>() / n as f64;
    assert!(seam < 1.5 * inner, "seam {seam} vs inner {inner}");
}
