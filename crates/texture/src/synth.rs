//! Texture-map synthesis end to end: height maps from a measured surface (its spectrum
//! matched) or from the PBF model (up, wall and down skins, presets under a config), turned
//! into albedo, roughness and normal maps at a texel size, written with their provenance,
//! and summarised by their ISO 25178 parameters.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::Surface;
use crate::formats::RasterOptions;
use crate::iso::{IsoParameters, SpatialParameters, parameters, spatial};
use crate::maps::{MapParams, maps_from_height, save_maps};
use crate::pbf::{PbfParams, Skin, synthesize_pbf};
use crate::spectrum::{SynthParams, analyse, synthesize_matched};
use crate::surface::{SurfaceError, err};

/// The PBF presets as a config file (`[up]`, `[wall]`, `[down]`), to edit and pass back.
pub fn pbf_defaults_toml() -> String {
    let mut t = toml::Table::new();
    for skin in Skin::ALL {
        t.insert(skin.name().into(), toml::Value::try_from(PbfParams::preset(skin)).expect("presets serialise"));
    }
    toml::to_string_pretty(&t).expect("a table serialises")
}

#[derive(serde::Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct PbfConfig {
    up: Option<toml::Table>,
    wall: Option<toml::Table>,
    down: Option<toml::Table>,
}

/// The PBF model's parameters of the three skins: each skin's preset with `seed`, and the
/// keys of the config file's `[up]`, `[wall]` and `[down]` tables over it.
pub fn pbf_params(config: Option<&Path>, seed: u64) -> Result<Vec<PbfParams>, SurfaceError> {
    let cfg: PbfConfig = match config {
        None => PbfConfig::default(),
        Some(p) => {
            let t = photopose_io::bounded::read_text(p).map_err(|e| err(p, e.to_string()))?;
            toml::from_str(&t).map_err(|e| err(p, format!("not a PBF model config: {e}")))?
        }
    };
    Skin::ALL
        .iter()
        .map(|&skin| {
            let over = match skin {
                Skin::Up => &cfg.up,
                Skin::Wall => &cfg.wall,
                Skin::Down => &cfg.down,
            };
            let mut table =
                toml::Table::try_from(PbfParams { seed, ..PbfParams::preset(skin) }).expect("presets serialise");
            for (k, v) in over.iter().flatten() {
                table.insert(k.clone(), v.clone());
            }
            let here = || config.map_or_else(|| format!("pbf.{}", skin.name()), |c| c.display().to_string());
            let p: PbfParams = table
                .try_into()
                .map_err(|e| SurfaceError { path: here(), message: format!("[{}]: {e}", skin.name()) })?;
            if p.skin != skin {
                let message = format!("[{}]: skin must be {}", skin.name(), skin.name());
                return Err(SurfaceError { path: here(), message });
            }
            Ok(p)
        })
        .collect()
}

/// What a synthesis wrote.
#[derive(Debug, Serialize)]
pub struct SynthReport {
    /// The maps' folder.
    pub out: String,
    /// Height-map samples per side.
    pub size: usize,
    /// Height-map pitch, mm.
    pub pitch_mm: f64,
    /// Map texel, mm.
    pub texel_mm: f64,
    /// Map texels per side.
    pub maps_size: usize,
    /// Per skin, the synthesised surface's parameters.
    pub skins: Vec<SkinReport>,
}

/// The ISO 25178 parameters of one synthesised skin.
#[derive(Debug, Serialize)]
pub struct SkinReport {
    pub skin: Skin,
    pub iso: IsoParameters,
    pub spatial: SpatialParameters,
}

/// What to synthesise.
#[derive(Debug, Clone)]
pub struct SynthSpec {
    /// Match this measured surface's spectrum (one skin for every orientation); `None`:
    /// the PBF model's up, wall and down skins.
    pub from: Option<PathBuf>,
    /// How to read `from` when it carries no sampling of its own.
    pub raster: RasterOptions,
    /// The PBF model's config (`[up]`, `[wall]`, `[down]` over the presets).
    pub pbf_config: Option<PathBuf>,
    /// Polynomial form removed from `from` before its spectrum is taken.
    pub form: usize,
    /// Height-map samples per side.
    pub size: usize,
    /// Height-map pitch, mm (default: `from`'s pitch, or 0.004 for the PBF model).
    pub pitch_mm: Option<f64>,
    /// Map texel, mm: a whole multiple of the pitch that divides the size (default: the
    /// pitch).
    pub texel_mm: Option<f64>,
    /// Seed of the synthesis.
    pub seed: u64,
}

/// Synthesise height maps as `spec` says, turn them into texture maps, write those (and
/// their provenance) into `out`, and report the skins' surface parameters.
pub fn synthesize_maps(spec: &SynthSpec, out: &Path) -> Result<SynthReport, SurfaceError> {
    let SynthSpec { from, raster, pbf_config, form, size, pitch_mm: pitch, texel_mm: texel, seed } = spec.clone();
    let config = pbf_config.as_deref();
    crate::surface::check_tile(size, pitch.unwrap_or(0.004))
        .map_err(|e| SurfaceError { path: "size/pitch".into(), message: e.message })?;
    let (heights, source) = match &from {
        Some(path) => {
            let s = Surface::load_with(path, &raster)?;
            let pitch = pitch.unwrap_or(s.dx_mm);
            let a = analyse(&s, form, 8, 6.0);
            let mut reference = s.clone();
            reference.remove_polynomial(form);
            reference.fill_missing();
            let h = synthesize_matched(&a, &SynthParams { size, pitch_mm: pitch, seed }, &reference, 8);
            let src = serde_json::json!({"from": path.display().to_string(), "form": form, "seed": seed,
                "peaks": a.peaks});
            (vec![(Skin::Up, h)], src)
        }
        None => {
            let pitch = pitch.unwrap_or(0.004);
            let params = pbf_params(config, seed)?;
            for p in &params {
                p.validate(size, pitch).map_err(|e| match config {
                    Some(c) => err(c, format!("[{}]: {}", p.skin.name(), e.message)),
                    None => SurfaceError { path: "size/pitch".into(), message: e.message },
                })?;
            }
            let hs = params.iter().map(|p| (p.skin, synthesize_pbf(p, size, pitch))).collect();
            (hs, serde_json::json!({"pbf": params}))
        }
    };
    let pitch = heights[0].1.dx_mm;
    if !(pitch > 0.0 && pitch.is_finite()) {
        return Err(SurfaceError { path: "pitch".into(), message: format!("the pitch must be positive, got {pitch}") });
    }
    let texel = texel.unwrap_or(pitch);
    let factor = (texel / pitch).round();
    if !(factor >= 1.0 && (factor * pitch - texel).abs() < 1e-6 * texel && heights[0].1.nx % factor as usize == 0) {
        let message =
            format!("texel {texel} mm must be a whole multiple of the pitch {pitch} mm that divides the size {size}");
        return Err(SurfaceError { path: "texel".into(), message });
    }
    let mp = MapParams { texel_mm: texel, ..MapParams::default() };
    let sets = heights.iter().map(|(skin, h)| maps_from_height(h, *skin, &mp)).collect::<Result<Vec<_>, _>>()?;
    save_maps(out, &sets, source)?;
    Ok(SynthReport {
        out: out.display().to_string(),
        size: heights[0].1.nx,
        pitch_mm: pitch,
        texel_mm: sets[0].texel_mm,
        maps_size: sets[0].size,
        skins: heights
            .iter()
            .map(|(skin, h)| SkinReport { skin: *skin, iso: parameters(h), spatial: spatial(h, true, 0.2) })
            .collect(),
    })
}
