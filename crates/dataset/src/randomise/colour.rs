//! Colours the randomisation draws from: the tint of a lamp's colour temperature and the
//! procedural background textures.

use rand::RngExt;

/// A linear value in [0, 1] as an 8-bit sRGB code.
fn srgb8(v: f32) -> u8 {
    (photopose_texture::maps::linear_to_srgb(v) * 255.0).round() as u8
}

/// Procedural background texture `k` of a rig at `width` x `height` (sRGB-encoded RGBA8, as
/// background photographs are): two colours uniform in `colours` (linear), mixed by value
/// noise (k % 3 == 0: four octaves from a cell of 16 to 64 px), stripes (1: a period of 8 to
/// 64 px at any angle, soft edges) or checks (2: cells of 8 to 48 px, turned). A pure
/// function of its arguments.
pub fn procedural_background(k: u32, width: u32, height: u32, colours: [[f32; 3]; 2]) -> image::RgbaImage {
    let mut rng = super::stream(u64::from(k), 0, b"bgpatter");
    let mut u = || rng.random::<f32>();
    let [lo, hi] = colours;
    let mut colour = || -> [f32; 3] { std::array::from_fn(|c| lo[c] + (hi[c] - lo[c]) * u()) };
    let (c0, c1) = (colour(), colour());
    let mut rng = super::stream(u64::from(k), 1, b"bgpatter");
    let mut u = || rng.random::<f32>();
    let angle = u() * std::f32::consts::PI;
    let (ca, sa) = (angle.cos(), angle.sin());
    let period = 8.0 + 56.0 * u();
    let cell = 8.0 + 40.0 * u();
    let base = 16.0 + 48.0 * u();
    let lattice_seed = (u() * u32::MAX as f32) as u32;
    // A smooth lattice noise in [0, 1]: hashed corner values, smoothstep-interpolated.
    let hash = |x: i32, y: i32, o: u32| -> f32 {
        let mut h = (x as u32).wrapping_mul(0x8da6_b343)
            ^ (y as u32).wrapping_mul(0xd816_3841)
            ^ lattice_seed
            ^ o.wrapping_mul(0xcb1a_b31f);
        h ^= h >> 13;
        h = h.wrapping_mul(0x5bd1_e995);
        h ^= h >> 15;
        (h & 0xffff) as f32 / 65535.0
    };
    let noise = |x: f32, y: f32, o: u32| -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
        let (i, j) = (x0 as i32, y0 as i32);
        let a = hash(i, j, o) + (hash(i + 1, j, o) - hash(i, j, o)) * sx;
        let b = hash(i, j + 1, o) + (hash(i + 1, j + 1, o) - hash(i, j + 1, o)) * sx;
        a + (b - a) * sy
    };
    image::RgbaImage::from_fn(width, height, |x, y| {
        let (x, y) = (x as f32, y as f32);
        let (r, s) = (ca * x + sa * y, -sa * x + ca * y);
        let m = match k % 3 {
            0 => {
                let (mut m, mut amp, mut f, mut total) = (0.0, 1.0, 1.0 / base, 0.0);
                for o in 0..4 {
                    m += amp * noise(x * f, y * f, o);
                    total += amp;
                    amp *= 0.5;
                    f *= 2.0;
                }
                m / total
            }
            1 => 0.5 + 0.5 * (std::f32::consts::TAU * r / period).sin().clamp(-0.6, 0.6) / 0.6,
            _ => (((r / cell).floor() + (s / cell).floor()) as i64).rem_euclid(2) as f32,
        };
        let c: [f32; 3] = std::array::from_fn(|i| c0[i] + (c1[i] - c0[i]) * m);
        image::Rgba([srgb8(c[0]), srgb8(c[1]), srgb8(c[2]), 255])
    })
}

/// The linear-RGB colour of a black body at `kelvin`, scaled to luminance 1 (Rec. 709
/// weights): CIE 1931 chromaticity of the Planckian locus (Kim et al.'s cubic spline fit,
/// 1,667 to 25,000 K, clamped), converted through XYZ to linear sRGB.
pub fn tint(kelvin: f32) -> [f32; 3] {
    let t = (kelvin as f64).clamp(1667.0, 25000.0);
    let x = if t <= 4000.0 {
        -0.2661239e9 / t.powi(3) - 0.2343589e6 / t.powi(2) + 0.8776956e3 / t + 0.179910
    } else {
        -3.0258469e9 / t.powi(3) + 2.1070379e6 / t.powi(2) + 0.2226347e3 / t + 0.240390
    };
    let y = if t <= 2222.0 {
        -1.1063814 * x.powi(3) - 1.34811020 * x.powi(2) + 2.18555832 * x - 0.20219683
    } else if t <= 4000.0 {
        -0.9549476 * x.powi(3) - 1.37418593 * x.powi(2) + 2.09137015 * x - 0.16748867
    } else {
        3.0817580 * x.powi(3) - 5.87338670 * x.powi(2) + 3.75112997 * x - 0.37001483
    };
    let (xx, zz) = (x / y, (1.0 - x - y) / y);
    let r = 3.2404542 * xx - 1.5371385 - 0.4985314 * zz;
    let g = -0.9692660 * xx + 1.8760108 + 0.0415560 * zz;
    let b = 0.0556434 * xx - 0.2040259 + 1.0572252 * zz;
    let rgb = [r.max(0.0), g.max(0.0), b.max(0.0)];
    let lum = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2];
    rgb.map(|c| (c / lum) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_backgrounds_are_pure_distinct_and_within_their_colours() {
        let range = [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]];
        let (lo, hi) = (range[0].map(srgb8), range[1].map(srgb8));
        let images: Vec<_> = (0..6).map(|k| procedural_background(k, 96, 64, range)).collect();
        assert_eq!(images[4], procedural_background(4, 96, 64, range));
        for (k, img) in images.iter().enumerate() {
            for p in img.pixels() {
                assert!((0..3).all(|c| p[c] + 1 >= lo[c] && p[c] <= hi[c] + 1), "texture {k}: {p:?}");
            }
            // Each is a pattern, not a flat colour: its pixels spread.
            let g: Vec<f64> = img.pixels().map(|p| p[1] as f64).collect();
            let mean = g.iter().sum::<f64>() / g.len() as f64;
            let sd = (g.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / g.len() as f64).sqrt();
            assert!(sd > 2.0, "texture {k}: sd {sd}");
            for other in &images[..k] {
                assert_ne!(other, img);
            }
        }
    }

    #[test]
    fn tints_have_unit_luminance_and_warm_lamps_are_red() {
        for k in [2000.0, 3200.0, 5500.0, 6500.0, 10000.0] {
            let t = tint(k);
            let lum = 0.2126 * t[0] + 0.7152 * t[1] + 0.0722 * t[2];
            assert!((lum - 1.0).abs() < 1e-5, "{k} K: {t:?}");
        }
        let (warm, cold) = (tint(2800.0), tint(9000.0));
        assert!(warm[0] > warm[2] && cold[2] > cold[0], "{warm:?} {cold:?}");
        let d65 = tint(6504.0);
        assert!(d65.iter().all(|c| (c - 1.0).abs() < 0.1), "D65 is about white: {d65:?}");
    }
}
