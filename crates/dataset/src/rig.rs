//! The rig: a camera on a linear stage looking at a part placed on a rotation stage, as a
//! close-range photogrammetry setup is built, described in TOML.
//!
//! **Frames.** The world (stage) frame has its origin at the centre of the rotation stage's
//! top face, +z up along the stage axis (the part's build direction), millimetres. The
//! camera frame is OpenCV's (x right, y down, z forward). The camera rides the rail without
//! turning: at travel `s` its centre is `origin_mm + s * axis`, and its orientation is the
//! one that, from `origin_mm`, points the optical axis at `look_at_mm` with image-up towards
//! +z, rolled by `roll_deg` about the optical axis.
//!
//! **Placement.** `world_from_model = Rz(stage angle) * T(offset) * Rz(part yaw) * rest`,
//! where `rest` is the resting pose (as modelled, or a stable face of the convex hull, lifted
//! so the lowest point touches z = 0; see [`crate::resting`]) and the offset is uniform in a
//! disc of `offset_radius_mm`.

use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};
use photopose_render::Camera;
use photopose_render::camera::CameraFile;
use photopose_render::pose::Isometry3;
use photopose_render::sensor::SensorModel;
use serde::{Deserialize, Serialize};

use crate::DatasetError;

/// The whole rig (TOML; unknown keys are rejected).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    /// The camera and the output image size.
    pub camera: CameraConfig,
    /// The camera's linear stage.
    pub linear_stage: LinearStage,
    /// The rotation stage the part sits on.
    pub rotation_stage: RotationStage,
    /// Where and how the part is placed on the stage.
    pub placement: Placement,
    /// Lights.
    pub lights: Lights,
    /// Background behind the stage.
    #[serde(default)]
    pub background: BackgroundConfig,
    /// The sensor model (exposure, gain, noise, vignetting, blur, bit depth, grey).
    #[serde(default)]
    pub sensor: SensorModel,
    /// Surface texture of the part.
    #[serde(default)]
    pub texture: TextureConfig,
    /// Renderer settings.
    #[serde(default)]
    pub render: RenderConfig,
    /// Domain randomisation: per-sample appearance ranges (none by default).
    #[serde(default, skip_serializing_if = "crate::randomise::Randomise::is_empty")]
    pub randomise: crate::randomise::Randomise,
}

/// The camera: a calibration file (any format photopose reads) or an inline calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Calibration file, relative to the rig file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Inline calibration (photopose's camera TOML table).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inline: Option<InlineCamera>,
    /// Output image size [width, height]: the calibration is scaled to it (same aspect).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_size: Option<[u32; 2]>,
}

/// An inline calibration (the fields of photopose's camera TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InlineCamera {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px (OpenCV convention).
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Distortion model: pinhole, brown_conrady or rational.
    pub model: String,
    /// Distortion parameters in OpenCV order.
    #[serde(default)]
    pub distortion: Vec<f64>,
}

/// The linear stage carrying the camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearStage {
    /// Camera centre at travel 0, world mm.
    pub origin_mm: [f64; 3],
    /// Rail direction (normalised on load).
    pub axis: [f64; 3],
    /// Travel range sampled uniformly, mm.
    pub travel_mm: [f64; 2],
    /// The optical axis at travel 0 passes through this point, world mm.
    pub look_at_mm: [f64; 3],
    /// Camera roll about its optical axis, degrees (0: image up towards +z).
    #[serde(default)]
    pub roll_deg: f64,
}

/// The rotation stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationStage {
    /// Radius of the disc, mm (drawn as a dark cylinder below z = 0).
    pub disc_radius_mm: f64,
    /// Thickness of the disc, mm.
    pub disc_height_mm: f64,
    /// Linear RGB colour of the disc.
    pub disc_color: [f32; 3],
    /// Stage angle range sampled uniformly, degrees.
    pub angle_deg: [f64; 2],
}

/// Placement of the part on the stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// The part's origin lands uniformly within this radius of the stage centre, mm.
    pub offset_radius_mm: f64,
    /// The part's own rotation on the stage, degrees, sampled uniformly.
    pub yaw_deg: [f64; 2],
    /// `as_modelled` (upright, +z up) or `stable` (any statically stable face of the convex
    /// hull, drawn by its quasi-static probability).
    #[serde(default)]
    pub resting: crate::resting::Resting,
    /// With `stable`: ignore poses less likely than this.
    #[serde(default = "default_min_resting")]
    pub min_resting_probability: f64,
}

fn default_min_resting() -> f64 {
    0.02
}

/// Lights: a ring light around the lens, ambient, and optional extra lights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lights {
    /// Lamps on the ring.
    pub ring_lamps: usize,
    /// Ring radius, mm.
    pub ring_radius_mm: f64,
    /// Total ring intensity (W/sr-like units of the renderer) at 1 mm; scales as 1/d^2.
    pub ring_intensity: f32,
    /// Each sample scales the intensity by a factor uniform in [1 - j, 1 + j].
    #[serde(default)]
    pub intensity_jitter: f32,
    /// Ambient linear RGB.
    #[serde(default)]
    pub ambient: [f32; 3],
    /// A key light for shadows: direction it travels, world frame (none if absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key_direction: Option<[f64; 3]>,
    /// Irradiance of the key light.
    #[serde(default)]
    pub key_irradiance: f32,
}

/// What is behind the stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackgroundConfig {
    /// Uniform linear RGB.
    pub color: [f32; 3],
    /// An image instead (relative to the rig file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<PathBuf>,
}

impl Default for BackgroundConfig {
    fn default() -> Self {
        Self { color: [0.01, 0.01, 0.012], image: None }
    }
}

/// Surface texture of the part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TextureConfig {
    /// `none` (plain Ti-64), `pbf` (the parametric PBF model's three skins) or `maps` (a
    /// folder from `photopose texture synth`).
    pub kind: String,
    /// With `maps`: the folder, relative to the rig file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maps: Option<PathBuf>,
    /// With `pbf`: height-map samples per side.
    pub size: usize,
    /// With `pbf`: height-map pitch, mm.
    pub pitch_mm: f64,
    /// With `pbf`: texel of the maps, mm.
    pub texel_mm: f64,
    /// With `pbf`: seed.
    pub seed: u64,
}

impl Default for TextureConfig {
    fn default() -> Self {
        Self { kind: "pbf".into(), maps: None, size: 1024, pitch_mm: 0.004, texel_mm: 0.016, seed: 1 }
    }
}

/// Renderer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Anti-aliasing samples per pixel for colour (1 or 4: 2 x 2 samples, shaded once per
    /// pixel and surface unless `sample_shading`).
    pub msaa: u32,
    /// With `msaa` 4, shade every sample (supersampling; see `RenderOptions::sample_shading`).
    pub sample_shading: bool,
    /// Shadow map for the key light.
    pub shadows: bool,
    /// Every ring lamp casts a shadow too, as a path tracer draws them (one more shadow
    /// pass per lamp; at most 16 lamps).
    pub ring_shadows: bool,
    /// View pixels per output pixel for distorted cameras (at least 2 with `msaa` 4).
    pub supersample: u32,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self { msaa: 4, sample_shading: false, shadows: true, ring_shadows: false, supersample: 2 }
    }
}

fn bad(path: &Path, m: impl Into<String>) -> DatasetError {
    DatasetError::Config { path: path.to_path_buf(), message: m.into() }
}

impl Rig {
    /// Read and validate a rig file.
    pub fn load(path: &Path) -> Result<(Self, Camera), DatasetError> {
        let text = photopose_io::bounded::read_text(path).map_err(|e| bad(path, e.to_string()))?;
        let rig: Rig = toml::from_str(&text).map_err(|e| bad(path, e.to_string()))?;
        let cam = rig.validate(path)?;
        Ok((rig, cam))
    }

    /// The bundled default rig (`assets/rig/default.toml`, compiled in).
    pub fn default_rig() -> Self {
        toml::from_str(DEFAULT_RIG).expect("the bundled rig parses")
    }

    /// The rig of `path` (validated), or the bundled default; with its camera and the folder
    /// its relative paths are resolved in.
    pub fn load_or_default(path: Option<&Path>) -> Result<(Self, Camera, PathBuf), DatasetError> {
        match path {
            Some(p) => {
                let (rig, cam) = Rig::load(p)?;
                Ok((rig, cam, p.parent().map(Path::to_path_buf).unwrap_or_default()))
            }
            None => {
                let rig = Rig::default_rig();
                let cam = rig.validate(Path::new("default.toml"))?;
                Ok((rig, cam, PathBuf::from(".")))
            }
        }
    }

    /// The bundled rig's text with [`Randomise::recommended`] turned on (appended as an
    /// active `[randomise]` table after the commented reference block).
    ///
    /// [`Randomise::recommended`]: crate::randomise::Randomise::recommended
    pub fn default_randomised_toml() -> String {
        #[derive(Serialize)]
        struct Section {
            randomise: crate::randomise::Randomise,
        }
        let table = toml::to_string_pretty(&Section { randomise: crate::randomise::Randomise::recommended() })
            .expect("the ranges serialise");
        format!(
            "{DEFAULT_RIG}
# The recommended randomisation (`photopose dataset rig --randomise`).
{table}"
        )
    }

    /// The rig as a TOML file (reads back equal).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a rig serialises")
    }

    /// Check ranges and resolve the camera (files relative to `path`'s folder).
    pub fn validate(&self, path: &Path) -> Result<Camera, DatasetError> {
        // Every number finite first: NaN passes every `<` and `>` check below.
        let tree = toml::Value::try_from(self).map_err(|e| bad(path, e.to_string()))?;
        if let Some((key, v)) = first_non_finite(&tree, "") {
            return Err(bad(path, format!("{key} = {v}: must be a finite number")));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let cam = match (&self.camera.file, &self.camera.inline) {
            (Some(f), None) => photopose_render::camera::load_camera(&base.join(f))?,
            (None, Some(c)) => {
                let model = toml::Value::String(c.model.clone()).try_into().map_err(|_| {
                    bad(path, format!("camera.inline.model `{}` is not pinhole, brown_conrady or rational", c.model))
                })?;
                CameraFile {
                    width: c.width,
                    height: c.height,
                    fx: c.fx,
                    fy: c.fy,
                    cx: c.cx,
                    cy: c.cy,
                    model,
                    distortion: c.distortion.clone(),
                }
                .into_camera()
                .map_err(|e| bad(path, format!("camera.inline: {e}")))?
            }
            _ => return Err(bad(path, "[camera] needs exactly one of `file` and `inline`")),
        };
        let cam = match self.camera.image_size {
            Some([w, h]) => cam.scaled(w, h).map_err(|e| bad(path, format!("camera.image_size: {e}")))?,
            None => cam,
        };
        let ls = &self.linear_stage;
        let axis = DVec3::from(ls.axis);
        if !(axis.length() > 1e-9) || ls.travel_mm[0] > ls.travel_mm[1] {
            return Err(bad(path, "linear_stage: axis must be non-zero and travel_mm ordered [min, max]"));
        }
        let look = DVec3::from(ls.look_at_mm) - DVec3::from(ls.origin_mm);
        if look.length() < 1.0 || look.normalize().cross(DVec3::Z).length() < 1e-6 {
            return Err(bad(
                path,
                "linear_stage: look_at_mm must differ from origin_mm and not be straight below or above it",
            ));
        }
        let rs = &self.rotation_stage;
        if rs.angle_deg[0] > rs.angle_deg[1] || rs.disc_radius_mm <= 0.0 || rs.disc_height_mm <= 0.0 {
            return Err(bad(path, "rotation_stage: disc sizes must be positive and angle_deg ordered"));
        }
        if rs.disc_color.iter().any(|c| *c < 0.0) || self.background.color.iter().any(|c| *c < 0.0) {
            return Err(bad(path, "rotation_stage.disc_color and background.color must not be negative"));
        }
        let p = &self.placement;
        if p.offset_radius_mm < 0.0 || p.yaw_deg[0] > p.yaw_deg[1] {
            return Err(bad(path, "placement: offset_radius_mm must be >= 0 and yaw_deg ordered"));
        }
        if p.offset_radius_mm > rs.disc_radius_mm {
            return Err(bad(
                path,
                format!(
                    "placement.offset_radius_mm = {} is larger than rotation_stage.disc_radius_mm = {}: the part \
                     would stand beside the stage",
                    p.offset_radius_mm, rs.disc_radius_mm
                ),
            ));
        }
        if !(0.0..=1.0).contains(&p.min_resting_probability) {
            return Err(bad(path, "placement.min_resting_probability must be in [0, 1]"));
        }
        self.randomise.validate(path)?;
        if self.randomise.part_texture_seeds.is_some() && self.texture.kind != "pbf" {
            return Err(bad(
                path,
                "randomise.part_texture_seeds: needs texture.kind = \"pbf\" (maps synthesised per seed)",
            ));
        }
        for (field, set) in [
            ("part_texel_scale", self.randomise.part_texel_scale.is_some()),
            ("part_plain_probability", self.randomise.part_plain_probability.is_some()),
        ] {
            if set && !["pbf", "maps"].contains(&self.texture.kind.as_str()) {
                return Err(bad(
                    path,
                    format!("randomise.{field}: needs surface maps (texture.kind \"pbf\" or \"maps\")"),
                ));
            }
        }
        let l = &self.lights;
        if l.ring_lamps == 0 || !(0.0..1.0).contains(&l.intensity_jitter) {
            return Err(bad(path, "lights: ring_lamps must be >= 1 and intensity_jitter in [0, 1)"));
        }
        let extra = self.randomise.extra_lamps.map_or(0, |[_, most]| most as u64);
        let ring = self.randomise.ring_lamps.map_or(l.ring_lamps as u64, |[_, most]| most as u64);
        let lights = ring + l.key_direction.is_some() as u64 + extra;
        photopose_io::check_limit(
            "lights.ring_lamps or the most of randomise.ring_lamps (+ 1 for the key light, + the most of \
             randomise.extra_lamps)",
            lights,
            "MAX_LIGHTS",
        )
        .map_err(|e| bad(path, e.to_string()))?;
        let most_shadowed = photopose_render::MAX_POINT_SHADOWS as u64;
        let shadowing = if self.render.ring_shadows {
            Some("render.ring_shadows")
        } else {
            self.randomise.ring_shadows_probability.filter(|p| *p > 0.0).map(|_| "randomise.ring_shadows_probability")
        };
        if let Some(field) = shadowing
            && ring > most_shadowed
        {
            return Err(bad(
                path,
                format!(
                    "{field}: {ring} ring lamps (lights.ring_lamps or the most of randomise.ring_lamps); \
                     at most {most_shadowed} cast shadows (MAX_SHADOW_MAPS)"
                ),
            ));
        }
        if l.ring_radius_mm < 0.0
            || l.ring_intensity < 0.0
            || l.key_irradiance < 0.0
            || l.ambient.iter().any(|a| *a < 0.0)
        {
            return Err(bad(path, "lights: radius, intensities and ambient must not be negative"));
        }
        if l.key_direction.is_some_and(|d| DVec3::from(d).length() < 1e-9) {
            return Err(bad(path, "lights.key_direction must not be zero"));
        }
        if !matches!(self.texture.kind.as_str(), "none" | "pbf" | "maps")
            || (self.texture.kind == "maps") != self.texture.maps.is_some()
        {
            return Err(bad(path, "texture: kind is none, pbf or maps (maps needs `maps = \"folder\"`)"));
        }
        if self.texture.kind == "pbf" {
            use photopose_texture::pbf::{PbfParams, Skin};
            let t = &self.texture;
            for skin in Skin::ALL {
                PbfParams { seed: t.seed, ..PbfParams::preset(skin) }
                    .validate(t.size, t.pitch_mm)
                    .map_err(|e| bad(path, format!("texture.size/pitch_mm: {}", e.message)))?;
            }
            let factor = t.texel_mm / t.pitch_mm;
            if !(factor >= 1.0
                && (factor - factor.round()).abs() < 1e-6
                && t.size.is_multiple_of(factor.round() as usize))
            {
                return Err(bad(
                    path,
                    format!(
                        "texture.texel_mm = {} must be a whole multiple of pitch_mm = {} that divides size = {}",
                        t.texel_mm, t.pitch_mm, t.size
                    ),
                ));
            }
        }
        if self.render.msaa != 1 && self.render.msaa != 4 {
            return Err(bad(path, "render.msaa must be 1 or 4"));
        }
        photopose_io::check_limit("render.supersample", self.render.supersample as u64, "MAX_SUPERSAMPLE")
            .map_err(|e| bad(path, e.to_string()))?;
        if self.render.supersample == 0 {
            return Err(bad(path, "render.supersample must be at least 1"));
        }
        self.sensor.validate().map_err(|e| bad(path, format!("sensor: {e}")))?;
        self.check_stage_in_view(path, &cam)?;
        Ok(cam)
    }

    /// Refuse a rig whose camera sees the stage centre at no travel: every image would show
    /// no part.
    fn check_stage_in_view(&self, path: &Path, cam: &Camera) -> Result<(), DatasetError> {
        let [t0, t1] = self.linear_stage.travel_mm;
        let margin = self.placement.offset_radius_mm;
        let seen = (0..=8).any(|i| {
            let travel = t0 + (t1 - t0) * i as f64 / 8.0;
            let p = self.cam_from_world(travel).transform_point(DVec3::ZERO);
            if p.z <= 1e-3 {
                return false;
            }
            // Pinhole projection with the placement radius as slack (the part may sit off centre).
            let slack = margin / p.z;
            let (x, y) = (p.x / p.z, p.y / p.z);
            let (u0, u1) = ((-0.5 - cam.cx) / cam.fx - slack, (cam.width as f64 - 0.5 - cam.cx) / cam.fx + slack);
            let (v0, v1) = ((-0.5 - cam.cy) / cam.fy - slack, (cam.height as f64 - 0.5 - cam.cy) / cam.fy + slack);
            (u0..=u1).contains(&x) && (v0..=v1).contains(&y)
        });
        if !seen {
            return Err(bad(
                path,
                format!(
                    "the camera sees the stage centre at no travel in linear_stage.travel_mm = [{t0}, {t1}]: every \
                     image would show no part (check origin_mm, axis, travel_mm and look_at_mm)"
                ),
            ));
        }
        Ok(())
    }

    /// The camera's fixed orientation: cam_from_world rotation.
    pub fn cam_from_world_rotation(&self) -> DQuat {
        let ls = &self.linear_stage;
        let z = (DVec3::from(ls.look_at_mm) - DVec3::from(ls.origin_mm)).normalize();
        let x = z.cross(DVec3::Z).normalize();
        let y = z.cross(x);
        // Columns of world_from_cam are the camera axes in the world.
        let world_from_cam = DMat3::from_cols(x, y, z) * DMat3::from_rotation_z(ls.roll_deg.to_radians());
        DQuat::from_mat3(&world_from_cam).inverse()
    }

    /// cam_from_world at a travel position.
    pub fn cam_from_world(&self, travel_mm: f64) -> Isometry3 {
        let ls = &self.linear_stage;
        let centre = DVec3::from(ls.origin_mm) + travel_mm * DVec3::from(ls.axis).normalize();
        let r = self.cam_from_world_rotation();
        Isometry3::new(r, -(r * centre))
    }
}

/// The dotted key and value of the first float in `v` that is NaN or infinite.
fn first_non_finite(v: &toml::Value, key: &str) -> Option<(String, f64)> {
    let join = |k: &str| if key.is_empty() { k.to_string() } else { format!("{key}.{k}") };
    match v {
        toml::Value::Float(f) if !f.is_finite() => Some((key.to_string(), *f)),
        toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, x)| first_non_finite(x, &format!("{key}[{i}]"))),
        toml::Value::Table(t) => t.iter().find_map(|(k, x)| first_non_finite(x, &join(k))),
        _ => None,
    }
}

/// The bundled default rig.
pub const DEFAULT_RIG: &str = include_str!("../../../assets/rig/default.toml");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rig_reads_back_equal_from_its_toml() {
        let mut rig = Rig::default_rig();
        rig.camera.image_size = Some([128, 96]);
        rig.texture.size = 64;
        let back: Rig = toml::from_str(&rig.to_toml()).unwrap();
        assert_eq!(back, rig);
        assert_ne!(back, Rig::default_rig());
    }

    #[test]
    fn the_randomised_default_is_the_default_with_the_recommended_ranges() {
        let text = Rig::default_randomised_toml();
        let rig: Rig = toml::from_str(&text).unwrap();
        assert!(rig.validate(Path::new("randomised.toml")).is_ok());
        let want = Rig { randomise: crate::randomise::Randomise::recommended(), ..Rig::default_rig() };
        assert_eq!(rig, want);
        assert!(Rig::default_rig().randomise.is_empty());
    }

    #[test]
    fn extra_lamps_count_towards_the_light_limit() {
        let mut rig = Rig::default_rig();
        rig.camera.image_size = Some([64, 48]);
        rig.lights.ring_lamps = 24;
        rig.randomise.extra_lamps = Some([0, 7]);
        assert!(rig.validate(Path::new("r.toml")).is_ok(), "24 + 1 + 7 lights fit");
        rig.randomise.extra_lamps = Some([0, 8]);
        let e = rig.validate(Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("randomise.extra_lamps") && e.contains("MAX_LIGHTS") && e.contains("r.toml"), "{e}");
        rig.lights.ring_lamps = 8;
        rig.randomise.ring_lamps = Some([4, 24]);
        let e = rig.validate(Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("randomise.ring_lamps") && e.contains("MAX_LIGHTS"), "{e}");
        rig.randomise.ring_lamps = Some([4, 23]);
        assert!(rig.validate(Path::new("r.toml")).is_ok());
        // Shadows for at most 16 ring lamps.
        rig.render.ring_shadows = true;
        let e = rig.validate(Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("render.ring_shadows") && e.contains("MAX_SHADOW_MAPS") && e.contains("r.toml"), "{e}");
        rig.randomise.ring_lamps = Some([4, 16]);
        assert!(rig.validate(Path::new("r.toml")).is_ok());
        // The same limit when only some samples draw the shadows.
        rig.render.ring_shadows = false;
        rig.randomise.ring_lamps = Some([4, 23]);
        rig.randomise.ring_shadows_probability = Some(0.5);
        let e = rig.validate(Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("randomise.ring_shadows_probability") && e.contains("MAX_SHADOW_MAPS"), "{e}");
        rig.randomise.ring_shadows_probability = Some(0.0);
        assert!(rig.validate(Path::new("r.toml")).is_ok());
    }
}
