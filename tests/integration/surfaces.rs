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

/// A synthesis from a real measurement, histogram-matched to it (iteratively, so the
/// peaks survive the matching): the prominent spatial frequencies sit within one bin of the
/// measured ones with amplitudes within 10% (measured exactly on the periodic synthesis by
/// its DFT), Sa and Sq within 5%, and the map tiles without a seam.
fn check_synthesis(s: &Surface, form: usize, n: usize) {
    use photopose_texture::spectrum::{SynthParams, analyse, synthesize_matched};
    let a = analyse(s, form, 6, 6.0);
    assert!(!a.peaks.is_empty(), "no peaks");
    let mut reference = s.clone();
    reference.remove_polynomial(form);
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

#[test]
fn synthesis_from_sample_land() {
    let s = Surface::load(&data("surface/x3ptools/sample-land.x3p")).unwrap();
    check_synthesis(&s, 2, 1024);
}

#[test]
fn synthesis_from_the_sur_measurement() {
    let s = Surface::load(&data("surface/surfalize/test_uncompressed.sur")).unwrap();
    check_synthesis(&s, 1, 512);
}

/// The Digital Surf file (a DVD's surface, 512 x 512 points at 19.6 nm) parses with the
/// pitch of its header and the ISO parameters numpy computes from its raw points.
#[test]
fn sur_parses_with_iso_parameters() {
    let mut s = Surface::load(&data("surface/surfalize/test_uncompressed.sur")).unwrap();
    assert_eq!((s.nx, s.ny, s.valid_points()), (512, 512, 512 * 512));
    assert!((s.dx_mm - 1.9570916265365668e-05).abs() < 1e-15 && (s.dy_mm - 1.9580209482228383e-05).abs() < 1e-15);
    s.level();
    let p = parameters(&s);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs();
    assert!(close(p.sa, 0.043248017854503856) && close(p.sq, 0.05574256381518751), "{p:?}");
    assert!(close(p.ssk, 1.4047470770390043) && close(p.sku, 3.5457435132179955), "{p:?}");
    // The pits lie on tracks 1.6 µm apart (a CD's track pitch): the strongest peak is at
    // 1 / 1.6 µm = 625 /mm (one bin is 100 /mm here), with its second harmonic next.
    let a = photopose_texture::spectrum::analyse(&s, 1, 4, 6.0);
    let (f, f2) = (a.peaks[0].freq, a.peaks[1].freq);
    assert!((f - 625.0).abs() < 1.5 * a.df.0 && (f2 - 2.0 * f).abs() < 1.5 * a.df.0, "{:?}", a.peaks);
    // Across the tracks the ACF falls within a fraction of the pitch; along them it does not.
    let sp = photopose_texture::iso::spatial(&s, false, 0.2);
    assert!(sp.sal_mm > 0.0 && sp.sal_mm < 0.8e-3, "{sp:?}");
}

/// The ISO 25178-71 example file: 7 points x 4 profiles at 1 µm, heights in µm.
#[test]
fn sdf_ascii_parses() {
    let s = Surface::load(&data("surface/surfalize/test_ascii.sdf")).unwrap();
    assert_eq!((s.nx, s.ny), (7, 4));
    assert!((s.dx_mm - 1e-3).abs() < 1e-15 && (s.dy_mm - 1e-3).abs() < 1e-15);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(s.at(0, 0), 1.0) && close(s.at(1, 0), 0.99874) && close(s.at(5, 3), 0.94907), "{:?}", s.z_um);
}

/// Grids, 16-bit PNG and EXR carry no pitch: they read with the one given, heights scaled,
/// missing values honoured; without a pitch the error says what to give.
#[test]
fn raster_formats_read_with_a_given_pitch() {
    use photopose_texture::formats::RasterOptions;
    let dir = tempfile::tempdir().unwrap();
    let opts = RasterOptions { pitch_mm: Some((0.002, 0.003)), z_scale_um: 0.5, missing: Some(0.0) };
    let csv = dir.path().join("g.csv");
    std::fs::write(&csv, "# a comment\n1, 2, 3\n4, nan, 6\n0, 8, 9\n").unwrap();
    let s = Surface::load_with(&csv, &opts).unwrap();
    assert_eq!((s.nx, s.ny, s.valid_points()), (3, 3, 7));
    assert_eq!((s.at(2, 0), s.at(2, 2), s.dy_mm), (1.5, 4.5, 0.003));
    let e = Surface::load(&csv).unwrap_err().to_string();
    assert!(e.contains("g.csv") && e.contains("pitch"), "{e}");
    std::fs::write(&csv, "1 2 3\n4 5\n").unwrap();
    let e = Surface::load_with(&csv, &opts).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("2 values"), "{e}");

    let png = dir.path().join("h.png");
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(5, 4, |x, y| image::Luma([(x * 1000 + y) as u16]));
    img.save(&png).unwrap();
    let s = Surface::load_with(&png, &opts).unwrap();
    assert_eq!((s.nx, s.ny, s.valid_points()), (5, 4, 19));
    assert_eq!(s.at(3, 2), 1501.0);

    let exr = dir.path().join("h.exr");
    let depth: Vec<f32> = (0..12).map(|i| i as f32 * 0.25 + 1.0).collect();
    photopose_render::output::write_depth_exr(&exr, 4, 3, &depth).unwrap();
    let s = Surface::load_with(&exr, &opts).unwrap();
    assert_eq!((s.nx, s.ny), (4, 3));
    assert_eq!(s.at(1, 2), (9.0 * 0.25 + 1.0) * 0.5);
}

#[test]
fn truncated_sur_and_sdf_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let b = std::fs::read(data("surface/surfalize/test_uncompressed.sur")).unwrap();
    let f = dir.path().join("cut.sur");
    std::fs::write(&f, &b[..b.len() / 2]).unwrap();
    let e = Surface::load(&f).unwrap_err().to_string();
    assert!(e.contains("cut.sur") && e.contains("point data"), "{e}");
    std::fs::write(&f, &b[..300]).unwrap();
    assert!(Surface::load(&f).unwrap_err().to_string().contains("512-byte"));
    let t = std::fs::read_to_string(data("surface/surfalize/test_ascii.sdf")).unwrap();
    let f = dir.path().join("cut.sdf");
    std::fs::write(&f, t.replace("NumPoints = 7", "NumPoints = 9")).unwrap();
    let e = Surface::load(&f).unwrap_err().to_string();
    assert!(e.contains("cut.sdf") && e.contains("28 data values"), "{e}");
}
