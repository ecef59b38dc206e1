//! A parametric model of as-built laser powder bed fusion (LPBF) Ti-6Al-4V surfaces, for
//! when no measurement of the part's process exists.
//!
//! Each skin is a sum of physically motivated components on a tileable grid:
//! - **scan tracks**: rounded melt-track beads across the hatch direction (hatch spacing),
//!   with fine solidification ripples along the track (up-skin);
//! - **layer lines / staircase**: beads one layer thick stacked along the build direction
//!   (walls), a sawtooth staircase of the same layers on inclined down-skin;
//! - **waviness / dross**: a Gaussian-correlated random field (dross on down-skin is large
//!   and strong);
//! - **partially fused powder**: spheres of the powder's size distribution, embedded to a
//!   random depth, covering a given fraction of the area.
//!
//! Map axes: x along the texture's columns, y along its rows; for walls and down-skin the
//! build direction is +y (layer lines run along x).
//!
//! Defaults follow the LPBF literature for Ti-6Al-4V: 30 µm layers and ~0.1-0.14 mm hatch
//! spacing (typical machine parameter sets), powder of the standard 15-45 µm cut; areal
//! roughness Sa of a few µm on up-skin, around 10 µm on vertical walls and 15-30 µm on
//! down-skin, with the staircase and adhered particles as the dominant side-wall features
//! (Strano et al., J. Mater. Process. Technol. 213 (2013) 589-597; Townsend et al., Precis.
//! Eng. 46 (2016) 34-47; Triantaphyllou et al., Surf. Topogr. Metrol. Prop. 3 (2015) 024002).
//! The Sa each preset produces is tested to fall in those ranges.

use serde::{Deserialize, Serialize};

use photopose_io::limits;

use crate::spectrum::{Analysis, SynthParams, synthesize};
use crate::{Surface, SurfaceError};

/// Which face of a PBF part a map is for, by its normal against the build direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Skin {
    /// Faces looking up (the last layer's scan tracks).
    Up,
    /// Vertical walls (layer lines, adhered powder).
    Wall,
    /// Overhangs looking down (staircase, dross, dense powder).
    Down,
}

impl Skin {
    /// All three, in the renderer's layer order (up, wall, down).
    pub const ALL: [Skin; 3] = [Skin::Up, Skin::Wall, Skin::Down];
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Skin::Up => "up",
            Skin::Wall => "wall",
            Skin::Down => "down",
        }
    }
}

/// Parameters of the model (lengths in mm, heights in µm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PbfParams {
    /// The skin this set describes.
    pub skin: Skin,
    /// Layer thickness, mm.
    pub layer_mm: f64,
    /// Height of a layer bead or staircase step, µm (0 = none).
    pub layer_height_um: f64,
    /// Staircase (sawtooth) instead of rounded beads for the layer term.
    pub staircase: bool,
    /// Inclination of the face from the build plate, degrees (90 = vertical wall); layer
    /// lines on the face are `layer_mm / sin(inclination)` apart.
    pub inclination_deg: f64,
    /// Hatch spacing of the scan tracks, mm.
    pub hatch_mm: f64,
    /// Direction of the scan tracks from +x towards +y, degrees.
    pub hatch_angle_deg: f64,
    /// Height of a scan-track bead, µm (0 = none).
    pub track_height_um: f64,
    /// Wavelength of the solidification ripples along a track, mm.
    pub ripple_mm: f64,
    /// Amplitude of the ripples, µm.
    pub ripple_um: f64,
    /// RMS height of the waviness / dross field, µm.
    pub waviness_um: f64,
    /// Correlation length of the waviness / dross field, mm.
    pub waviness_mm: f64,
    /// Powder particle diameters: smallest and largest, µm (the standard 15-45 µm cut).
    pub powder_um: (f64, f64),
    /// Fraction of the area covered by adhered particles (0..1).
    pub powder_coverage: f64,
    /// Seed.
    pub seed: u64,
}

impl PbfParams {
    /// Literature defaults for one skin.
    pub fn preset(skin: Skin) -> Self {
        let base = Self {
            skin,
            layer_mm: 0.030,
            layer_height_um: 0.0,
            staircase: false,
            inclination_deg: 90.0,
            hatch_mm: 0.12,
            hatch_angle_deg: 30.0,
            track_height_um: 0.0,
            ripple_mm: 0.04,
            ripple_um: 0.0,
            waviness_um: 2.0,
            waviness_mm: 0.4,
            powder_um: (15.0, 45.0),
            powder_coverage: 0.05,
            seed: 1,
        };
        match skin {
            Skin::Up => Self { track_height_um: 14.0, ripple_um: 1.5, waviness_um: 3.5, powder_coverage: 0.04, ..base },
            Skin::Wall => {
                Self { layer_height_um: 14.0, waviness_um: 8.0, waviness_mm: 0.25, powder_coverage: 0.35, ..base }
            }
            Skin::Down => Self {
                layer_height_um: 28.0,
                staircase: true,
                inclination_deg: 45.0,
                waviness_um: 20.0,
                waviness_mm: 0.15,
                powder_coverage: 0.45,
                ..base
            },
        }
    }
}

/// SplitMix64, for reproducible placement.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The integer wave vector (cycles per tile) nearest to a period and direction.
fn wave(n: usize, pitch: f64, period_mm: f64, angle_deg: f64) -> (f64, f64) {
    let cycles = n as f64 * pitch / period_mm;
    let a = angle_deg.to_radians();
    let (kx, ky) = ((cycles * a.cos()).round(), (cycles * a.sin()).round());
    if kx == 0.0 && ky == 0.0 { (1.0, 0.0) } else { (kx, ky) }
}

/// A rounded bead: a circular cap over one period, zero mean, peak-to-valley 1.
fn bead(u: f64) -> f64 {
    let t = 2.0 * (u - u.floor()) - 1.0;
    (1.0 - t * t).sqrt() - std::f64::consts::FRAC_PI_4
}

impl PbfParams {
    /// Check these parameters for a synthesis of `n x n` samples at `pitch_mm`: every number
    /// finite and in its range, the tile within [`limits::MAX_TEXTURE_SIDE`], and the number of
    /// powder particles within [`limits::MAX_POWDER_PARTICLES`] (it grows with the tile area).
    pub fn validate(&self, n: usize, pitch_mm: f64) -> Result<(), SurfaceError> {
        let bad = |m: String| SurfaceError { path: format!("pbf.{}", self.skin.name()), message: m };
        crate::surface::check_tile(n, pitch_mm).map_err(|e| bad(e.message))?;
        let positive = [
            ("layer_mm", self.layer_mm),
            ("hatch_mm", self.hatch_mm),
            ("ripple_mm", self.ripple_mm),
            ("waviness_mm", self.waviness_mm),
            ("powder_um", self.powder_um.0),
            ("powder_um", self.powder_um.1),
        ];
        for (name, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad(format!("{name} = {v}: must be a positive number")));
            }
        }
        let non_negative = [
            ("layer_height_um", self.layer_height_um),
            ("track_height_um", self.track_height_um),
            ("ripple_um", self.ripple_um),
            ("waviness_um", self.waviness_um),
            ("hatch_angle_deg", self.hatch_angle_deg.abs()),
        ];
        for (name, v) in non_negative {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(bad(format!("{name} = {v}: must be a finite number, not negative")));
            }
        }
        if !(self.inclination_deg > 0.0 && self.inclination_deg <= 180.0) {
            return Err(bad(format!("inclination_deg = {}: give 0 < inclination <= 180", self.inclination_deg)));
        }
        if !(0.0..=1.0).contains(&self.powder_coverage) {
            return Err(bad(format!("powder_coverage = {}: give 0 to 1", self.powder_coverage)));
        }
        let particles = powder_count(self, n, pitch_mm);
        limits::check_limit(
            format!("powder particles on a {n} x {n} tile at {pitch_mm} mm"),
            particles as u128,
            "MAX_POWDER_PARTICLES",
        )
        .map_err(|e| bad(e.to_string()))
    }
}

/// Powder particles placed on an `n x n` tile: the covered area over the mean particle area.
fn powder_count(p: &PbfParams, n: usize, pitch_mm: f64) -> f64 {
    let tile = n as f64 * pitch_mm;
    let (dmin, dmax) = (p.powder_um.0.min(p.powder_um.1), p.powder_um.0.max(p.powder_um.1));
    let mean_area = std::f64::consts::PI / 4.0 * (dmin * dmin + dmin * dmax + dmax * dmax) / 3.0 * 1e-6; // mm^2
    (p.powder_coverage.clamp(0.0, 1.0) * tile * tile / mean_area).round()
}

/// Synthesise a tileable `n x n` height map (µm) at `pitch_mm` per sample.
///
/// # Panics
/// If [`PbfParams::validate`] refuses the parameters (check them where they are read).
pub fn synthesize_pbf(p: &PbfParams, n: usize, pitch_mm: f64) -> Surface {
    use rayon::prelude::*;
    if let Err(e) = p.validate(n, pitch_mm) {
        panic!("synthesize_pbf called with invalid parameters: {e}");
    }
    let n = n & !1;
    let tile = n as f64 * pitch_mm;
    // Waviness / dross: a Gaussian-correlated field through the spectral synthesis (a
    // Gaussian ACF of length l has amplitude spectrum exp(-(pi f l)^2 / 2)).
    let df = 1.0 / tile;
    let bins = (0.75 / pitch_mm / df).ceil() as usize + 2;
    let radial = (1..bins)
        .map(|b| {
            let f = b as f64 * df;
            (f, (-(std::f64::consts::PI * f * p.waviness_mm).powi(2) / 2.0).exp())
        })
        .collect();
    let field = Analysis { peaks: vec![], radial, sq_um: p.waviness_um, df: (df, df) };
    let mut z = synthesize(&field, &SynthParams { size: n, pitch_mm, seed: p.seed }).z_um;
    // Periodic terms on integer wave vectors so the map tiles.
    let track = (p.track_height_um > 0.0).then(|| wave(n, pitch_mm, p.hatch_mm, p.hatch_angle_deg + 90.0));
    let ripple = (p.ripple_um > 0.0).then(|| wave(n, pitch_mm, p.ripple_mm, p.hatch_angle_deg));
    let layer_period = p.layer_mm / p.inclination_deg.to_radians().sin().max(0.05);
    let layer = (p.layer_height_um > 0.0).then(|| wave(n, pitch_mm, layer_period, 90.0));
    z.par_chunks_exact_mut(n).enumerate().for_each(|(y, row)| {
        for (x, v) in row.iter_mut().enumerate() {
            let (u, w) = (x as f64 / n as f64, y as f64 / n as f64);
            if let Some((kx, ky)) = track {
                *v += p.track_height_um * bead(kx * u + ky * w);
            }
            if let Some((kx, ky)) = ripple {
                // Chevrons: ripples along the track, bent by the position across it.
                let across = track.map_or(0.0, |(tx, ty)| bead(tx * u + ty * w));
                *v += p.ripple_um * (std::f64::consts::TAU * (kx * u + ky * w + 0.5 * across)).sin();
            }
            if let Some((kx, ky)) = layer {
                let ph = kx * u + ky * w;
                *v += p.layer_height_um * if p.staircase { 0.5 - (ph - ph.floor()) } else { bead(ph) };
            }
        }
    });
    // Adhered powder: spheres of diameters uniform in the cut, embedded 30-70%, placed
    // uniformly (wrapping around the tile) until they cover the requested area.
    let mut rng = Rng(p.seed ^ 0x00b0_da5e_ed00);
    let (dmin, dmax) = (p.powder_um.0.min(p.powder_um.1), p.powder_um.0.max(p.powder_um.1));
    let count = powder_count(p, n, pitch_mm) as usize;
    let surf = z.clone();
    for _ in 0..count {
        let (cx, cy) = (rng.next() * tile, rng.next() * tile);
        let r_um = (dmin + rng.next() * (dmax - dmin)) / 2.0;
        let embed = 0.3 + 0.4 * rng.next();
        let r_mm = r_um * 1e-3;
        let (ix, iy) = ((cx / pitch_mm) as i64, (cy / pitch_mm) as i64);
        let base = surf[(iy.rem_euclid(n as i64) as usize) * n + ix.rem_euclid(n as i64) as usize];
        let centre = base + r_um * (1.0 - 2.0 * embed);
        let reach = (r_mm / pitch_mm).ceil() as i64 + 1;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let (px, py) = ((ix + dx) as f64 * pitch_mm, (iy + dy) as f64 * pitch_mm);
                let d2 = ((px - cx).powi(2) + (py - cy).powi(2)) * 1e6; // µm^2
                if d2 < r_um * r_um {
                    let top = centre + (r_um * r_um - d2).sqrt();
                    let k = ((iy + dy).rem_euclid(n as i64) as usize) * n + (ix + dx).rem_euclid(n as i64) as usize;
                    if top > z[k] {
                        z[k] = top;
                    }
                }
            }
        }
    }
    let mean = z.iter().sum::<f64>() / z.len() as f64;
    z.iter_mut().for_each(|v| *v -= mean);
    Surface::new(n, n, pitch_mm, pitch_mm, z).expect("valid size")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::iso::parameters;

    #[test]
    fn presets_fall_in_the_literature_ranges_and_are_ordered() {
        let sa: Vec<f64> =
            Skin::ALL.iter().map(|&s| parameters(&synthesize_pbf(&PbfParams::preset(s), 512, 0.004)).sa).collect();
        assert!((2.0..10.0).contains(&sa[0]), "up-skin Sa {}", sa[0]);
        assert!((6.0..18.0).contains(&sa[1]), "wall Sa {}", sa[1]);
        assert!((15.0..35.0).contains(&sa[2]), "down-skin Sa {}", sa[2]);
        assert!(sa[0] < sa[1] && sa[1] < sa[2], "{sa:?}");
    }

    #[test]
    fn walls_show_layer_lines_at_the_layer_thickness() {
        let p = PbfParams { powder_coverage: 0.0, waviness_um: 0.5, ..PbfParams::preset(Skin::Wall) };
        let s = synthesize_pbf(&p, 512, 0.002);
        let a = crate::spectrum::analyse(&s, 1, 3, 6.0);
        let top = a.peaks[0];
        // Layers stack along y (build direction): wave vector along y, period 30 µm.
        assert!((top.orientation_deg - 90.0).abs() < 1.0, "{top:?}");
        assert!((1.0 / top.freq - 0.030).abs() < 0.002, "period {} mm", 1.0 / top.freq);
    }

    #[test]
    fn tiles_and_is_reproducible() {
        let p = PbfParams::preset(Skin::Down);
        let a = synthesize_pbf(&p, 256, 0.004);
        assert_eq!(a, synthesize_pbf(&p, 256, 0.004));
        assert_ne!(a, synthesize_pbf(&PbfParams { seed: 2, ..p }, 256, 0.004));
        let n = a.nx;
        let seam: f64 = (0..n).map(|y| (a.at(0, y) - a.at(n - 1, y)).abs()).sum::<f64>() / n as f64;
        let inner: f64 = (0..n).map(|y| (a.at(n / 2, y) - a.at(n / 2 - 1, y)).abs()).sum::<f64>() / n as f64;
        assert!(seam < 1.5 * inner, "seam {seam} vs inner {inner}");
    }
}
