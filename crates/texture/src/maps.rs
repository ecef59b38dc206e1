//! Texture maps for the renderer from a height map: tangent-space normals, roughness and
//! albedo at a chosen physical texel size, and their files.
//!
//! Tangent space: x along the map's columns, y along its rows, z out of the surface (the
//! renderer's triplanar projection maps columns to +u and rows to +v), so the normal of a
//! height map h is normalize(-dh/dx, -dh/dy, 1), stored as (n + 1) / 2 in 8-bit RGB.
//!
//! When the texel is coarser than the height map's pitch, each texel averages the slopes
//! below it, and the slope variance it cannot resolve goes into roughness (the unresolved
//! facets widen the specular lobe): alpha^2 = alpha_0^2 + var(slope), perceptual roughness
//! sqrt(alpha). Albedo is the Ti-6Al-4V base colour darkened in concave places (valleys
//! between tracks and particles hold oxide and see less light).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::Surface;
use crate::pbf::Skin;
use crate::surface::{SurfaceError, err};

/// Linear F0 of polished Ti-6Al-4V (about 0.54, 0.50, 0.45).
pub const TI64_F0: [f32; 3] = [0.54, 0.50, 0.45];

/// How to turn heights into maps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapParams {
    /// Physical texel size, mm (a whole multiple of the height map's pitch; rounded).
    pub texel_mm: f64,
    /// Linear base colour.
    pub base_color: [f32; 3],
    /// GGX alpha of the micro-roughness below the height map's resolution.
    pub alpha0: f32,
    /// How much concave places darken the albedo (0..1).
    pub cavity_darkening: f32,
}

impl Default for MapParams {
    fn default() -> Self {
        Self { texel_mm: 0.02, base_color: TI64_F0, alpha0: 0.25, cavity_darkening: 0.35 }
    }
}

/// The maps of one skin, `size x size` texels, tileable.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSet {
    /// Which skin.
    pub skin: Skin,
    /// Texels per side.
    pub size: usize,
    /// Texel size, mm.
    pub texel_mm: f64,
    /// Heights, µm, at the texel size (mean of the samples below each texel).
    pub height_um: Vec<f32>,
    /// Unit tangent-space normals.
    pub normal: Vec<[f32; 3]>,
    /// Perceptual roughness 0..1.
    pub roughness: Vec<f32>,
    /// Linear base colour.
    pub albedo: Vec<[f32; 3]>,
}

/// Derive the maps of a tileable height map (the synthesis or PBF model output).
pub fn maps_from_height(s: &Surface, skin: Skin, p: &MapParams) -> Result<MapSet, SurfaceError> {
    let bad = |m: String| SurfaceError { path: "maps".into(), message: m };
    let f = (p.texel_mm / s.dx_mm).round().max(1.0) as usize;
    if s.nx != s.ny || !s.nx.is_multiple_of(f) || (s.dx_mm - s.dy_mm).abs() > 1e-9 * s.dx_mm {
        return Err(bad(format!(
            "maps need a square, square-pitched height map whose side ({} x {}) divides by the texel factor {f}",
            s.nx, s.ny
        )));
    }
    if s.valid_points() != s.z_um.len() {
        return Err(bad("height map has missing points: fill them first".into()));
    }
    let n = s.nx;
    let m = n / f;
    let wrap = |i: i64| i.rem_euclid(n as i64) as usize;
    // Fine slopes (dimensionless: µm over µm).
    let step = 2.0 * s.dx_mm * 1000.0;
    let slope = |x: usize, y: usize| -> (f64, f64) {
        let (x, y) = (x as i64, y as i64);
        let gx = (s.z_um[y as usize * n + wrap(x + 1)] - s.z_um[y as usize * n + wrap(x - 1)]) / step;
        let gy = (s.z_um[wrap(y + 1) * n + x as usize] - s.z_um[wrap(y - 1) * n + x as usize]) / step;
        (gx, gy)
    };
    let win = f.max(3) as i64; // at least a 3x3 neighbourhood for the unresolved variance
    let mut height = vec![0f32; m * m];
    let mut normal = vec![[0f32; 3]; m * m];
    let mut roughness = vec![0f32; m * m];
    for ty in 0..m {
        for tx in 0..m {
            let (mut sh, mut sx, mut sy, mut sxx, mut syy, mut k) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            let off = (win - f as i64) / 2;
            for dy in 0..win {
                for dx in 0..win {
                    let (x, y) = (wrap((tx * f) as i64 + dx - off), wrap((ty * f) as i64 + dy - off));
                    let (gx, gy) = slope(x, y);
                    sx += gx;
                    sy += gy;
                    sxx += gx * gx;
                    syy += gy * gy;
                    k += 1.0;
                }
            }
            for dy in 0..f {
                for dx in 0..f {
                    sh += s.z_um[(ty * f + dy) * n + tx * f + dx];
                }
            }
            let (mx, my) = (sx / k, sy / k);
            let var = (sxx / k - mx * mx) + (syy / k - my * my);
            let nz = (mx * mx + my * my + 1.0).sqrt();
            let i = ty * m + tx;
            height[i] = (sh / (f * f) as f64) as f32;
            normal[i] = [(-mx / nz) as f32, (-my / nz) as f32, (1.0 / nz) as f32];
            let alpha = ((p.alpha0 as f64).powi(2) + var.max(0.0)).sqrt().min(1.0);
            roughness[i] = alpha.sqrt() as f32;
        }
    }
    // Cavities: the Laplacian of the texel heights, in units of its own RMS.
    let h = |x: i64, y: i64| height[(y.rem_euclid(m as i64) as usize) * m + x.rem_euclid(m as i64) as usize] as f64;
    let lap: Vec<f64> = (0..m * m)
        .map(|i| {
            let (x, y) = ((i % m) as i64, (i / m) as i64);
            h(x - 1, y) + h(x + 1, y) + h(x, y - 1) + h(x, y + 1) - 4.0 * h(x, y)
        })
        .collect();
    let rms = (lap.iter().map(|v| v * v).sum::<f64>() / lap.len() as f64).sqrt().max(1e-12);
    let albedo = lap
        .iter()
        .map(|l| {
            let cavity = (l / (2.0 * rms)).clamp(0.0, 1.0) as f32;
            let k = 1.0 - p.cavity_darkening * cavity;
            [p.base_color[0] * k, p.base_color[1] * k, p.base_color[2] * k]
        })
        .collect();
    Ok(MapSet { skin, size: m, texel_mm: s.dx_mm * f as f64, height_um: height, normal, roughness, albedo })
}

/// sRGB encoding of a linear value in 0..1.
pub fn linear_to_srgb(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 }
}

/// Description of a folder of maps (`maps.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapsManifest {
    /// Texels per side.
    pub size: usize,
    /// Texel size, mm.
    pub texel_mm: f64,
    /// The skins present, in file-name order (`{skin}_normal.png`, ...).
    pub skins: Vec<Skin>,
    /// How the maps were made (free-form: source file or model parameters).
    pub source: serde_json::Value,
}

impl MapSet {
    /// Normal map as 8-bit RGBA: (n + 1) / 2.
    pub fn normal_image(&self) -> image::RgbaImage {
        let s = self.size as u32;
        image::RgbaImage::from_fn(s, s, |x, y| {
            let n = self.normal[(y * s + x) as usize];
            let q = |v: f32| ((v * 0.5 + 0.5) * 255.0).round().clamp(0.0, 255.0) as u8;
            image::Rgba([q(n[0]), q(n[1]), q(n[2]), 255])
        })
    }
    /// Albedo as sRGB RGBA8.
    pub fn albedo_image(&self) -> image::RgbaImage {
        let s = self.size as u32;
        image::RgbaImage::from_fn(s, s, |x, y| {
            let a = self.albedo[(y * s + x) as usize];
            let q = |v: f32| (linear_to_srgb(v) * 255.0).round() as u8;
            image::Rgba([q(a[0]), q(a[1]), q(a[2]), 255])
        })
    }
    /// Roughness as linear 8-bit grey.
    pub fn roughness_image(&self) -> image::GrayImage {
        let s = self.size as u32;
        image::GrayImage::from_fn(s, s, |x, y| {
            image::Luma([(self.roughness[(y * s + x) as usize] * 255.0).round().clamp(0.0, 255.0) as u8])
        })
    }

    /// Write `{skin}_height.exr` (µm, f32), `{skin}_height.png` (16-bit, full range),
    /// `{skin}_normal.png`, `{skin}_albedo.png` and `{skin}_roughness.png` into `dir`, each
    /// atomically.
    pub fn save(&self, dir: &Path) -> Result<(), SurfaceError> {
        let name = |k: &str| dir.join(format!("{}_{k}", self.skin.name()));
        let png = |path: &Path, img: image::DynamicImage| {
            let mut buf = std::io::Cursor::new(Vec::new());
            img.write_to(&mut buf, image::ImageFormat::Png).map_err(|e| err(path, e.to_string()))?;
            write_bytes_atomic(path, buf.get_ref())
        };
        png(&name("normal.png"), self.normal_image().into())?;
        png(&name("albedo.png"), self.albedo_image().into())?;
        png(&name("roughness.png"), self.roughness_image().into())?;
        let (lo, hi) =
            self.height_um.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let s = self.size as u32;
        let h16 = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(s, s, |x, y| {
            let v = (self.height_um[(y * s + x) as usize] - lo) / (hi - lo).max(1e-12);
            image::Luma([(v * 65535.0).round() as u16])
        });
        png(&name("height.png"), image::DynamicImage::ImageLuma16(h16))?;
        let exr_path = name("height.exr");
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            use exr::prelude::*;
            let size = self.size;
            let channels = SpecificChannels::build()
                .with_channel("Z")
                .with_pixel_fn(|pos: Vec2<usize>| (self.height_um[pos.y() * size + pos.x()],));
            Image::from_channels((size, size), channels)
                .write()
                .non_parallel() // blocks in a fixed order: the same map gives the same bytes
                .to_buffered(&mut buf)
                .map_err(|e| err(&exr_path, e.to_string()))?;
        }
        write_bytes_atomic(&exr_path, buf.get_ref())
    }

    /// Read one skin's normal, albedo and roughness PNGs back (heights from the EXR).
    pub fn load(dir: &Path, skin: Skin, texel_mm: f64) -> Result<Self, SurfaceError> {
        let name = |k: &str| dir.join(format!("{}_{k}", skin.name()));
        let open = |p: &Path| image::open(p).map_err(|e| err(p, format!("cannot read map: {e}")));
        let normal = open(&name("normal.png"))?.to_rgba8();
        let albedo = open(&name("albedo.png"))?.to_rgba8();
        let rough = open(&name("roughness.png"))?.to_luma8();
        let size = normal.width() as usize;
        for (p, img) in [("albedo.png", albedo.dimensions()), ("roughness.png", rough.dimensions())] {
            if img != normal.dimensions() || normal.width() != normal.height() {
                return Err(err(&name(p), format!("{img:?}: maps must be square and all the same size")));
            }
        }
        let h = crate::formats::read_exr(
            &name("height.exr"),
            &crate::formats::RasterOptions { pitch_mm: Some((texel_mm, texel_mm)), ..Default::default() },
        )?;
        let srgb_to_linear = |v: u8| {
            let c = v as f32 / 255.0;
            if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
        };
        Ok(Self {
            skin,
            size,
            texel_mm,
            height_um: h.z_um.iter().map(|&v| v as f32).collect(),
            normal: normal
                .pixels()
                .map(|p| {
                    let v = [p[0], p[1], p[2]].map(|c| c as f32 / 255.0 * 2.0 - 1.0);
                    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-6);
                    v.map(|c| c / l)
                })
                .collect(),
            roughness: rough.pixels().map(|p| p[0] as f32 / 255.0).collect(),
            albedo: albedo.pixels().map(|p| [p[0], p[1], p[2]].map(srgb_to_linear)).collect(),
        })
    }
}

/// Write a set of skins and their `maps.json` into `dir` (created if needed).
pub fn save_maps(dir: &Path, sets: &[MapSet], source: serde_json::Value) -> Result<(), SurfaceError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, format!("cannot create folder: {e}")))?;
    photopose_io::atomic::remove_temporaries(dir, false); // left by an interrupted run
    let first = sets.first().ok_or_else(|| err(dir, "no maps to write"))?;
    for s in sets {
        s.save(dir)?;
    }
    let manifest = MapsManifest {
        size: first.size,
        texel_mm: first.texel_mm,
        skins: sets.iter().map(|s| s.skin).collect(),
        source,
    };
    let json = serde_json::to_vec_pretty(&manifest).expect("serialisable");
    write_bytes_atomic(&dir.join("maps.json"), &json)
}

/// Read a folder written by [`save_maps`].
pub fn load_maps(dir: &Path) -> Result<(MapsManifest, Vec<MapSet>), SurfaceError> {
    let path = dir.join("maps.json");
    let text = std::fs::read_to_string(&path).map_err(|e| err(&path, format!("cannot read: {e}")))?;
    let m: MapsManifest = serde_json::from_str(&text).map_err(|e| err(&path, e.to_string()))?;
    if m.skins.is_empty() || m.texel_mm.is_nan() || m.texel_mm <= 0.0 {
        return Err(err(&path, "needs at least one skin and a positive texel_mm"));
    }
    let sets = m.skins.iter().map(|&s| MapSet::load(dir, s, m.texel_mm)).collect::<Result<Vec<_>, _>>()?;
    Ok((m, sets))
}

/// Write bytes atomically ([`photopose_io::atomic::write_bytes`]), naming the file in errors.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), SurfaceError> {
    photopose_io::atomic::write_bytes(path, bytes).map_err(|e| err(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pbf::{PbfParams, synthesize_pbf};

    #[test]
    fn normals_follow_the_slope_with_the_documented_signs() {
        // h = 5 µm * x / 0.1 mm: slope 0.05 along +x, so the normal leans towards -x.
        let s = Surface::from_fn(32, 32, 0.01, 0.01, |x, y| 50.0 * (x - 0.16) + 0.0 * y).unwrap();
        // Not periodic at the seam: look inside.
        let m = maps_from_height(&s, Skin::Up, &MapParams { texel_mm: 0.01, ..Default::default() }).unwrap();
        let n = m.normal[10 * 32 + 10];
        let want = [-0.05 / (1.0f32 + 0.0025).sqrt(), 0.0, 1.0 / (1.0f32 + 0.0025).sqrt()];
        assert!(n.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-4), "{n:?} vs {want:?}");
        // A planar map has no unresolved slope: roughness is the micro-roughness alone.
        assert!((m.roughness[10 * 32 + 10] - 0.25f32.sqrt()).abs() < 1e-4);
    }

    #[test]
    fn coarse_texels_turn_unresolved_slopes_into_roughness() {
        let s = synthesize_pbf(&PbfParams::preset(Skin::Down), 512, 0.004);
        let fine = maps_from_height(&s, Skin::Down, &MapParams { texel_mm: 0.004, ..Default::default() }).unwrap();
        let coarse = maps_from_height(&s, Skin::Down, &MapParams { texel_mm: 0.032, ..Default::default() }).unwrap();
        assert_eq!((fine.size, coarse.size), (512, 64));
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!(mean(&coarse.roughness) > mean(&fine.roughness) + 0.05);
        // Up-skin is smoother than down-skin at the same texel.
        let up = maps_from_height(
            &synthesize_pbf(&PbfParams::preset(Skin::Up), 512, 0.004),
            Skin::Up,
            &MapParams { texel_mm: 0.032, ..Default::default() },
        )
        .unwrap();
        assert!(mean(&up.roughness) < mean(&coarse.roughness));
        // Albedo stays within the Ti-64 colour, darker in cavities.
        assert!(coarse.albedo.iter().all(|a| a[0] <= TI64_F0[0] + 1e-6 && a[0] >= TI64_F0[0] * 0.64));
        assert!(coarse.albedo.iter().any(|a| a[0] < TI64_F0[0] * 0.9));
    }

    #[test]
    fn maps_round_trip_through_files() {
        let s = synthesize_pbf(&PbfParams::preset(Skin::Wall), 128, 0.004);
        let m = maps_from_height(&s, Skin::Wall, &MapParams { texel_mm: 0.008, ..Default::default() }).unwrap();
        let dir = tempfile::tempdir().unwrap();
        save_maps(dir.path(), std::slice::from_ref(&m), serde_json::json!({"test": true})).unwrap();
        let (man, back) = load_maps(dir.path()).unwrap();
        assert_eq!((man.size, man.texel_mm, man.skins.clone()), (64, 0.008, vec![Skin::Wall]));
        let b = &back[0];
        assert_eq!(b.height_um, m.height_um);
        for (a, b) in m.roughness.iter().zip(&b.roughness) {
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6);
        }
        for (a, b) in m.normal.iter().zip(&b.normal) {
            assert!(a.iter().zip(b).all(|(a, b)| (a - b).abs() < 0.01), "{a:?} {b:?}");
        }
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left.len(), 6, "{left:?}");
    }
}
