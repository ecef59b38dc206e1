//! Domain randomisation: per-sample appearance drawn from the rig's `[randomise]` ranges
//! (background colour or photograph, stage disc colour, light intensities, directions and
//! extra lamps, ambient, colour temperature, exposure, read noise, optical blur, the part's
//! roughness and surface maps or a plain metal in their place, the ring lamps' shadows,
//! distractors and occluders), so that a network learns the part and not one
//! rig's look. Each sample draws from its own stream keyed by (seed, index), apart
//! from the stage sampling's, so a rig without `[randomise]` renders exactly what it did
//! before, and the values drawn are recorded in the sample's label.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::DatasetError;

mod clutter;
mod colour;
mod draw;
pub use clutter::{Clutter, ClutterRole, ClutterShape, Lamp};
pub use colour::{procedural_background, tint};
pub(crate) use draw::stream;
pub use draw::{Randomised, draw};

/// The `[randomise]` section of a rig: each range is `[min, max]` (colours: `[[r, g, b],
/// [r, g, b]]`, linear); a missing entry keeps the rig's own value.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomise {
    /// Background colour, per channel uniform in the range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_color: Option<[[f32; 3]; 2]>,
    /// A folder of background photographs (`.png`, `.jpg`, `.jpeg`, `.tif`, `.tiff`),
    /// relative to the rig file; a sample shows one, stretched over the frame, with
    /// probability `background_image_probability`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_images: Option<PathBuf>,
    /// Probability of a photograph rather than a colour (default 0.5 with a folder).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_image_probability: Option<f64>,
    /// How many procedural background textures the rig makes (at most
    /// [`MAX_BACKGROUND_TEXTURES`]; see [`procedural_background`]): value noise, stripes and
    /// checks in two colours from `background_color`'s range (default [0, 0.5]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_textures: Option<u32>,
    /// Probability of a texture for a sample that shows no photograph (default 0.5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_texture_probability: Option<f64>,
    /// Stage disc colour, per channel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage_color: Option<[[f32; 3]; 2]>,
    /// Factor on the ring light's intensity.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ring_intensity_scale: Option<[f32; 2]>,
    /// Factor on the key light's irradiance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_irradiance_scale: Option<[f32; 2]>,
    /// Turn of the key light's direction about the world's vertical, degrees (within
    /// -180 to 180): the key light comes from another side.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_azimuth_deg: Option<[f32; 2]>,
    /// Ambient radiance, per channel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ambient: Option<[[f32; 3]; 2]>,
    /// Colour temperature of every lamp, K (1,000 to 40,000): tints the lights at equal
    /// luminance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub color_temperature_k: Option<[f32; 2]>,
    /// Factor on the sensor's exposure.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure_scale: Option<[f32; 2]>,
    /// Read noise, electrons.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub read_noise: Option<[f32; 2]>,
    /// Optical blur, px (at most 16).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blur_sigma: Option<[f32; 2]>,
    /// Calibration error: the camera that takes each picture has its focal lengths scaled by
    /// a factor uniform in [1 - j, 1 + j] (j at most 0.05) while the dataset keeps the
    /// calibration, so a network learns to tolerate a calibration that is off by that much.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub focal_jitter: Option<f32>,
    /// Calibration error of the principal point: each axis moved by up to this many output
    /// pixels (at most 50), uniform.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub principal_point_jitter_px: Option<f32>,
    /// The sensor's tone curve exponent (`sensor.gamma`, 0.2 to 5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<[f32; 2]>,
    /// Factor on the part's roughness (0.05 to 4; on its surface maps' roughness where it
    /// has maps), from the machined-looking to the matt as-built; drawn from
    /// [`ROUGHNESS_LEVELS`] evenly spaced values across the range (each is a material of its
    /// own on the GPU).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_roughness_scale: Option<[f32; 2]>,
    /// How many seeds the part's PBF surface maps are synthesised with (the rig's
    /// `texture.seed` and the next ones, at most [`MAX_TEXTURE_SEEDS`]): each sample shows
    /// the part with one of them. Needs `texture.kind = "pbf"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_texture_seeds: Option<u32>,
    /// Factor on the physical size of the part's surface map texels (0.25 to 4: finer or
    /// coarser scan tracks and powder), drawn from [`TEXEL_LEVELS`] evenly spaced values
    /// across the range. Needs surface maps (`texture.kind` "pbf" or "maps").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_texel_scale: Option<[f32; 2]>,
    /// Probability (0 to 1) that a sample shows the part as one plain metal, its surface
    /// maps' mean colour and roughness without the maps (no scan tracks, powder or normal
    /// detail; the roughness still scaled by `part_roughness_scale`): a finish other than
    /// the synthesised one, as a machined or blasted part, or another renderer that does not
    /// carry the maps, shows. Needs surface maps (`texture.kind` "pbf" or "maps").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_plain_probability: Option<f64>,
    /// Probability (0 to 1) that a sample is rendered with every ring lamp casting a shadow
    /// (as `[render] ring_shadows = true` renders all of them, and a path tracer draws
    /// them): the ring's soft shadows on the stage and in the part's concave corners. At
    /// most [`photopose_render::MAX_POINT_SHADOWS`] ring lamps; such a frame costs
    /// about 1.4 times one without.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ring_shadows_probability: Option<f64>,
    /// How many lamps the ring light has (1 to 24; its total intensity is kept), evenly
    /// spaced around the lens.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ring_lamps: Option<[u32; 2]>,
    /// Elevation of the key light above the stage plane, degrees (5 to 90); its azimuth is
    /// kept (then turned by `key_azimuth_deg`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_elevation_deg: Option<[f32; 2]>,
    /// How many extra lamps light the scene beside the ring and key lights (at most
    /// [`MAX_EXTRA_LAMPS`]): directional, each from a direction uniform in azimuth and in
    /// elevation from 15 to 90 degrees, without shadows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extra_lamps: Option<[u32; 2]>,
    /// Irradiance of each extra lamp, in the units of `lights.key_irradiance` (default
    /// [0.05, 0.35]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extra_lamp_irradiance: Option<[f32; 2]>,
    /// How many distractors stand on the stage beside the part (at most [`MAX_CLUTTER`]):
    /// boxes, cylinders and spheres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distractors: Option<[u32; 2]>,
    /// How many occluders float between the camera and the part, each covering part of its
    /// silhouette (at most [`MAX_CLUTTER`]); the labels' `visib_fract` and `mask_visib`
    /// count what they hide.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub occluders: Option<[u32; 2]>,
    /// Size of distractors and occluders (edge, height and diameter), mm (default [10, 40]);
    /// drawn from [`CLUTTER_SIZES`] evenly spaced values across the range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clutter_size_mm: Option<[f32; 2]>,
    /// Their colours, per channel (default [[0.02, 0.02, 0.02], [0.6, 0.6, 0.6]]): drawn from
    /// a palette of [`CLUTTER_COLOURS`] spread over the range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clutter_color: Option<[[f32; 3]; 2]>,
    /// Probability that a sample keeps the rig's own appearance (default 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unchanged_probability: Option<f64>,
}

/// Most procedural background textures a rig can make.
pub const MAX_BACKGROUND_TEXTURES: u32 = 64;
/// Most extra lamps a sample can have.
pub const MAX_EXTRA_LAMPS: u32 = 8;
/// Most distractors, and most occluders, a sample can have.
pub const MAX_CLUTTER: u32 = 8;
/// How many sizes clutter is drawn from (each shape and size is a mesh of its own on the GPU).
pub const CLUTTER_SIZES: usize = 3;
/// How many colours clutter is drawn from (each a material of its own on the GPU).
pub const CLUTTER_COLOURS: usize = 8;
const DEFAULT_EXTRA_LAMP_IRRADIANCE: [f32; 2] = [0.05, 0.35];
const DEFAULT_CLUTTER_SIZE_MM: [f32; 2] = [10.0, 40.0];
const DEFAULT_CLUTTER_COLOR: [[f32; 3]; 2] = [[0.02; 3], [0.6; 3]];

/// How many values `part_roughness_scale` is drawn from.
pub const ROUGHNESS_LEVELS: usize = 4;
/// How many values `part_texel_scale` is drawn from.
pub const TEXEL_LEVELS: usize = 4;
/// Most seeds `part_texture_seeds` synthesises maps with (each set is uploaded once).
pub const MAX_TEXTURE_SEEDS: u32 = 8;

impl Randomise {
    /// Check every range (the error names `randomise.<field>`); `rig` is the rig file, for
    /// the message and the background folder.
    pub fn validate(&self, rig: &Path) -> Result<(), DatasetError> {
        let bad = |field: &str, m: String| DatasetError::Config {
            path: rig.to_path_buf(),
            message: format!("randomise.{field}: {m}"),
        };
        let range = |field: &str, r: [f32; 2], lo: f32, hi: f32| {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] && r[0] >= lo && r[1] <= hi) {
                return Err(bad(field, format!("{r:?}: give [min, max] with {lo} <= min <= max <= {hi}")));
            }
            Ok(())
        };
        let colour = |field: &str, r: [[f32; 3]; 2]| {
            for (lo, hi) in r[0].into_iter().zip(r[1]) {
                range(field, [lo, hi], 0.0, 1.0e6)?;
            }
            Ok::<(), DatasetError>(())
        };
        let big = f32::MAX;
        if let Some(r) = self.background_color {
            colour("background_color", r)?;
        }
        if let Some(r) = self.stage_color {
            colour("stage_color", r)?;
        }
        if let Some(r) = self.ambient {
            colour("ambient", r)?;
        }
        for (field, r) in [
            ("ring_intensity_scale", self.ring_intensity_scale),
            ("key_irradiance_scale", self.key_irradiance_scale),
            ("read_noise", self.read_noise),
        ] {
            if let Some(r) = r {
                range(field, r, 0.0, big)?;
            }
        }
        if let Some(r) = self.exposure_scale {
            range("exposure_scale", r, 1e-6, big)?;
        }
        if let Some(r) = self.blur_sigma {
            range("blur_sigma", r, 0.0, 16.0)?;
        }
        if let Some(r) = self.key_azimuth_deg {
            range("key_azimuth_deg", r, -180.0, 180.0)?;
        }
        if let Some(r) = self.color_temperature_k {
            range("color_temperature_k", r, 1000.0, 40000.0)?;
        }
        if let Some(r) = self.part_roughness_scale {
            range("part_roughness_scale", r, 0.05, 4.0)?;
        }
        if let Some(r) = self.key_elevation_deg {
            range("key_elevation_deg", r, 5.0, 90.0)?;
        }
        if let Some(r) = self.part_texel_scale {
            range("part_texel_scale", r, 0.25, 4.0)?;
        }
        if let Some(n) = self.part_texture_seeds
            && !(1..=MAX_TEXTURE_SEEDS).contains(&n)
        {
            return Err(bad("part_texture_seeds", format!("{n}: give 1 to {MAX_TEXTURE_SEEDS}")));
        }
        if let Some(r) = self.gamma {
            range("gamma", r, 0.2, 5.0)?;
        }
        if let Some(j) = self.focal_jitter
            && !(0.0..=0.05).contains(&j)
        {
            return Err(bad("focal_jitter", format!("{j}: give 0 to 0.05")));
        }
        if let Some(j) = self.principal_point_jitter_px
            && !(0.0..=50.0).contains(&j)
        {
            return Err(bad("principal_point_jitter_px", format!("{j}: give 0 to 50 px")));
        }
        if let Some(r) = self.extra_lamp_irradiance {
            range("extra_lamp_irradiance", r, 0.0, big)?;
        }
        if let Some(r) = self.clutter_size_mm {
            range("clutter_size_mm", r, 0.1, 10_000.0)?;
        }
        if let Some(r) = self.clutter_color {
            colour("clutter_color", r)?;
        }
        if let Some([a, b]) = self.ring_lamps
            && !(1 <= a && a <= b && b <= 24)
        {
            return Err(bad("ring_lamps", format!("[{a}, {b}]: give [min, max] counts with 1 <= min <= max <= 24")));
        }
        for (field, r, most) in [
            ("extra_lamps", self.extra_lamps, MAX_EXTRA_LAMPS),
            ("distractors", self.distractors, MAX_CLUTTER),
            ("occluders", self.occluders, MAX_CLUTTER),
        ] {
            if let Some([a, b]) = r
                && !(a <= b && b <= most)
            {
                return Err(bad(field, format!("[{a}, {b}]: give [min, max] counts with min <= max <= {most}")));
            }
        }
        if self.extra_lamp_irradiance.is_some() && self.extra_lamps.is_none() {
            return Err(bad("extra_lamp_irradiance", "needs randomise.extra_lamps".into()));
        }
        if (self.clutter_size_mm.is_some() || self.clutter_color.is_some())
            && self.distractors.is_none()
            && self.occluders.is_none()
        {
            let field = if self.clutter_size_mm.is_some() { "clutter_size_mm" } else { "clutter_color" };
            return Err(bad(field, "needs randomise.distractors or randomise.occluders".into()));
        }
        for (field, p) in [
            ("unchanged_probability", self.unchanged_probability),
            ("part_plain_probability", self.part_plain_probability),
            ("ring_shadows_probability", self.ring_shadows_probability),
        ] {
            if let Some(p) = p
                && !(0.0..=1.0).contains(&p)
            {
                return Err(bad(field, format!("{p}: give 0 to 1")));
            }
        }
        if let Some(n) = self.background_textures
            && !(1..=MAX_BACKGROUND_TEXTURES).contains(&n)
        {
            return Err(bad("background_textures", format!("{n}: give 1 to {MAX_BACKGROUND_TEXTURES}")));
        }
        if let Some(p) = self.background_texture_probability {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad("background_texture_probability", format!("{p}: give 0 to 1")));
            }
            if self.background_textures.is_none() {
                return Err(bad("background_texture_probability", "needs randomise.background_textures".into()));
            }
        }
        if let Some(p) = self.background_image_probability {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad("background_image_probability", format!("{p}: give 0 to 1")));
            }
            if self.background_images.is_none() {
                return Err(bad("background_image_probability", "needs randomise.background_images".into()));
            }
        }
        if self.background_images.is_some() {
            self.background_files(rig.parent().unwrap_or(Path::new(".")))?;
        }
        Ok(())
    }

    /// The background photographs of the folder (relative to `rig_dir`), sorted by name;
    /// empty without a folder. Refuses a folder that cannot be listed or holds no image.
    pub fn background_files(&self, rig_dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
        let Some(dir) = &self.background_images else { return Ok(Vec::new()) };
        let dir = rig_dir.join(dir);
        let field = |m: String| DatasetError::Config {
            path: dir.clone(),
            message: format!("randomise.background_images: {m}"),
        };
        let entries = std::fs::read_dir(&dir).map_err(|e| field(format!("cannot list the folder: {e}")))?;
        let mut files = Vec::new();
        for e in entries {
            let p = e.map_err(|e| field(e.to_string()))?.path();
            let ext = p.extension().map(|x| x.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
            if p.is_file() && ["png", "jpg", "jpeg", "tif", "tiff"].contains(&ext.as_str()) {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(field("the folder holds no .png, .jpg or .tif image".into()));
        }
        photopose_io::check_limit("randomise.background_images", files.len() as u64, "MAX_BACKGROUND_IMAGES")
            .map_err(|e| field(e.to_string()))?;
        Ok(files)
    }

    /// Whether anything is randomised.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// Only what a new user changes first, the background, the stage disc, the lights and
    /// the part's finish: 30 % of the samples as the rig draws them; the rest with
    /// background and stage colours (0 to 0.5 grey), ring and key intensities, the key
    /// light's side and height, and the ambient drawn, half of them with the part as one
    /// plain metal instead of its surface maps. What the quick demo trains on: at its 2,000
    /// images it holds up on a lighter background, and the plain parts lower its error on
    /// Cycles renders and under other lighting (docs/robustness.md, "The demo" and "What
    /// in the Cycles images moves the networks"), where the recommended ranges need more
    /// images.
    pub fn background_and_lights() -> Self {
        Self {
            unchanged_probability: Some(0.3),
            background_color: Some([[0.0; 3], [0.5; 3]]),
            stage_color: Some([[0.0; 3], [0.5; 3]]),
            ring_intensity_scale: Some([0.4, 1.6]),
            key_irradiance_scale: Some([0.2, 2.5]),
            key_azimuth_deg: Some([-180.0, 180.0]),
            key_elevation_deg: Some([20.0, 80.0]),
            ambient: Some([[0.0; 3], [0.08; 3]]),
            part_plain_probability: Some(0.5),
            ..Self::default()
        }
    }

    /// The randomisation measured to serve best on the default rig (docs/robustness.md): 30 %
    /// of the samples as the rig draws them; the rest with background and stage colours,
    /// light intensities, the key light's side and height, up to two extra lamps, ambient,
    /// colour temperature, exposure, read noise and blur drawn ([`Self::background_and_lights`]
    /// and the rest). What `photopose demo --randomise` trains on, and what `photopose
    /// dataset rig --randomise` turns on.
    pub fn recommended() -> Self {
        Self {
            extra_lamps: Some([0, 2]),
            color_temperature_k: Some([3000.0, 8000.0]),
            exposure_scale: Some([0.6, 1.5]),
            read_noise: Some([2.0, 14.0]),
            blur_sigma: Some([0.0, 1.0]),
            ..Self::background_and_lights()
        }
    }

    /// The rig's procedural background textures at `width` x `height` (empty without them).
    pub fn background_texture_images(&self, width: u32, height: u32) -> Vec<image::RgbaImage> {
        let colours = self.background_color.unwrap_or([[0.0; 3], [0.5; 3]]);
        (0..self.background_textures.unwrap_or(0)).map(|k| procedural_background(k, width, height, colours)).collect()
    }

    /// Whether samples can hold clutter (a renderer prepares its meshes and materials).
    pub fn has_clutter(&self) -> bool {
        self.distractors.is_some_and(|r| r[1] > 0) || self.occluders.is_some_and(|r| r[1] > 0)
    }

    /// The clutter sizes a renderer prepares, mm (empty without clutter).
    pub fn clutter_sizes(&self) -> Vec<f32> {
        if !self.has_clutter() {
            return Vec::new();
        }
        levels(self.clutter_size_mm.unwrap_or(DEFAULT_CLUTTER_SIZE_MM), CLUTTER_SIZES)
    }

    /// The clutter palette a renderer prepares (empty without clutter): points of an
    /// additive recurrence (R3 sequence) spread over the colour range.
    pub fn clutter_palette(&self) -> Vec<[f32; 3]> {
        if !self.has_clutter() {
            return Vec::new();
        }
        let [lo, hi] = self.clutter_color.unwrap_or(DEFAULT_CLUTTER_COLOR);
        // Powers of the inverse of the plastic-number generalisation for 3 dimensions.
        const G: f64 = 1.220_744_084_605_759_5;
        let alpha = [1.0 / G, 1.0 / (G * G), 1.0 / (G * G * G)];
        (0..CLUTTER_COLOURS)
            .map(|k| {
                std::array::from_fn(|c| {
                    let u = (0.5 + alpha[c] * k as f64).fract() as f32;
                    lo[c] + (hi[c] - lo[c]) * u
                })
            })
            .collect()
    }

    /// The part roughness factors a renderer prepares (empty without the range).
    pub fn roughness_levels(&self) -> Vec<f32> {
        self.part_roughness_scale.map_or(Vec::new(), |r| levels(r, ROUGHNESS_LEVELS))
    }

    /// The map texel factors a renderer prepares (empty without the range).
    pub fn texel_levels(&self) -> Vec<f32> {
        self.part_texel_scale.map_or(Vec::new(), |r| levels(r, TEXEL_LEVELS))
    }

    /// The PBF map seeds a renderer prepares for a rig whose `texture.seed` is `first`
    /// (empty without `part_texture_seeds`).
    pub fn texture_seeds(&self, first: u64) -> Vec<u64> {
        (0..self.part_texture_seeds.unwrap_or(0)).map(|k| first.wrapping_add(u64::from(k))).collect()
    }
}

/// `n` (at least 2) evenly spaced values from `a` to `b`.
fn levels([a, b]: [f32; 2], n: usize) -> Vec<f32> {
    (0..n).map(|k| a + (b - a) * k as f32 / (n - 1) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn full() -> Randomise {
        Randomise {
            background_color: Some([[0.0; 3], [0.5; 3]]),
            stage_color: Some([[0.1; 3], [0.3; 3]]),
            ring_intensity_scale: Some([0.5, 1.5]),
            key_irradiance_scale: Some([0.0, 2.0]),
            ambient: Some([[0.0; 3], [0.05; 3]]),
            color_temperature_k: Some([3000.0, 6500.0]),
            exposure_scale: Some([0.7, 1.4]),
            read_noise: Some([2.0, 12.0]),
            blur_sigma: Some([0.0, 1.0]),
            part_roughness_scale: Some([0.3, 1.5]),
            ..Randomise::default()
        }
    }

    #[test]
    fn draws_are_pure_functions_of_seed_and_index_within_their_ranges() {
        let r = full();
        let a = draw(&r, 7, 3, &[]);
        assert_eq!(a, draw(&r, 7, 3, &[]));
        assert_ne!(a, draw(&r, 7, 4, &[]));
        assert_ne!(a, draw(&r, 8, 3, &[]));
        for i in 0..200 {
            let d = draw(&r, 1, i, &[]);
            let s = d.ring_intensity_scale.unwrap();
            assert!((0.5..=1.5).contains(&s));
            assert!(d.background_color.unwrap().iter().all(|c| (0.0..=0.5).contains(c)));
            assert!((3000.0..=6500.0).contains(&d.color_temperature_k.unwrap()));
            assert!(r.roughness_levels().contains(&d.part_roughness_scale.unwrap()));
        }
        assert!(draw(&Randomise::default(), 1, 0, &[]).is_empty());
    }

    #[test]
    fn adding_a_range_leaves_the_other_draws_unchanged() {
        let mut r = full();
        r.blur_sigma = None;
        let (a, b) = (draw(&r, 1, 5, &[]), draw(&full(), 1, 5, &[]));
        assert_eq!(a.ring_intensity_scale, b.ring_intensity_scale);
        assert_eq!(a.background_color, b.background_color);
        assert_eq!(a.blur_sigma, None);
    }

    #[test]
    fn lamps_and_clutter_draw_from_their_own_streams_within_their_sets() {
        let r = Randomise {
            extra_lamps: Some([1, 3]),
            key_elevation_deg: Some([20.0, 70.0]),
            distractors: Some([0, 4]),
            occluders: Some([1, 1]),
            clutter_size_mm: Some([5.0, 25.0]),
            gamma: Some([0.8, 1.6]),
            ring_lamps: Some([2, 5]),
            ..full()
        };
        let (sizes, palette) = (r.clutter_sizes(), r.clutter_palette());
        assert_eq!((sizes, palette.len()), (vec![5.0, 15.0, 25.0], CLUTTER_COLOURS));
        assert!(palette.iter().all(|c| c.iter().all(|v| (0.02..=0.6).contains(v))));
        let mut seen_counts = std::collections::BTreeSet::new();
        for i in 0..300 {
            let d = draw(&r, 4, i, &[]);
            // Adding these ranges left every other draw as it was.
            let plain = draw(&full(), 4, i, &[]);
            assert_eq!(
                Randomised {
                    extra_lamps: vec![],
                    clutter: vec![],
                    key_elevation_deg: None,
                    gamma: None,
                    ring_lamps: None,
                    ..d.clone()
                },
                plain
            );
            assert!((1..=3).contains(&d.extra_lamps.len()));
            for l in &d.extra_lamps {
                let norm = l.direction.iter().map(|v| v * v).sum::<f32>().sqrt();
                assert!((norm - 1.0).abs() < 1e-5 && l.direction[2] < -0.25, "{l:?}");
                assert!((0.05..=0.35).contains(&l.irradiance));
            }
            assert!((20.0..=70.0).contains(&d.key_elevation_deg.unwrap()));
            assert!((0.8..=1.6).contains(&d.gamma.unwrap()));
            assert!((2..=5).contains(&d.ring_lamps.unwrap()));
            let n = d.clutter.iter().filter(|c| c.role == ClutterRole::Distractor).count();
            seen_counts.insert(n);
            assert_eq!(d.clutter.iter().filter(|c| c.role == ClutterRole::Occluder).count(), 1);
            assert!(d.clutter.iter().all(|c| r.clutter_sizes().contains(&c.size_mm) && palette.contains(&c.color)));
            // Distractors sit in sectors of their own.
            let mut turns: Vec<f32> = d.clutter[..n].iter().map(|c| c.place[0]).collect();
            turns.sort_by(f32::total_cmp);
            for w in turns.windows(2) {
                assert!(w[1] - w[0] >= 0.2 / n as f32 - 1e-6, "{turns:?}");
            }
        }
        assert_eq!(seen_counts.into_iter().collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
        assert_eq!(draw(&r, 4, 9, &[]), draw(&r, 4, 9, &[]));
        assert!(Randomise::default().clutter_palette().is_empty() && full().clutter_sizes().is_empty());
    }

    #[test]
    fn surface_map_draws_come_from_their_own_stream_within_their_sets() {
        let r = Randomise { part_texture_seeds: Some(3), part_texel_scale: Some([0.5, 2.0]), ..full() };
        assert_eq!(r.texel_levels(), vec![0.5, 1.0, 1.5, 2.0]);
        assert_eq!(r.texture_seeds(7), vec![7, 8, 9]);
        let (mut textures, mut texels) = (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
        for i in 0..200 {
            let d = draw(&r, 2, i, &[]);
            assert_eq!(
                Randomised { part_texture: None, part_texel_scale: None, ..d.clone() },
                draw(&full(), 2, i, &[])
            );
            textures.insert(d.part_texture.unwrap());
            texels.insert(d.part_texel_scale.unwrap().to_bits());
        }
        assert_eq!(textures.into_iter().collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(texels.len(), 4);
        assert!(Randomise::default().texture_seeds(1).is_empty() && full().texel_levels().is_empty());
    }

    #[test]
    fn plain_parts_come_from_their_own_stream_with_their_probability_and_show_no_texels() {
        let r = Randomise { part_texel_scale: Some([0.5, 2.0]), part_plain_probability: Some(0.4), ..full() };
        let plain = (0..1000)
            .filter(|&i| {
                let d = draw(&r, 3, i, &[]);
                let without = draw(&Randomise { part_plain_probability: None, ..r.clone() }, 3, i, &[]);
                match d.part_plain {
                    // A plain part has no texels to scale; everything else is drawn as without.
                    Some(true) => assert_eq!(
                        Randomised { part_plain: None, part_texel_scale: without.part_texel_scale, ..d },
                        without
                    ),
                    _ => assert_eq!(d, without),
                }
                d.part_plain == Some(true)
            })
            .count();
        assert!((350..450).contains(&plain), "{plain} of 1000 plain at probability 0.4");
        assert!(
            (0..50).all(|i| draw(&Randomise { part_plain_probability: Some(0.0), ..full() }, 3, i, &[])
                .part_plain
                .is_none())
        );
    }

    #[test]
    fn ring_shadows_come_from_their_own_stream_with_their_probability() {
        let r = Randomise { ring_shadows_probability: Some(0.3), ..full() };
        let shadowed = (0..1000)
            .filter(|&i| {
                let d = draw(&r, 5, i, &[]);
                assert_eq!(Randomised { ring_shadows: None, ..d.clone() }, draw(&full(), 5, i, &[]));
                d.ring_shadows == Some(true)
            })
            .count();
        assert!((250..350).contains(&shadowed), "{shadowed} of 1000 shadowed at probability 0.3");
        let unchanged = Randomise { unchanged_probability: Some(1.0), ..r };
        assert!((0..50).all(|i| draw(&unchanged, 5, i, &[]).is_empty()));
    }

    #[test]
    fn background_textures_are_drawn_with_their_probability() {
        let r = Randomise { background_textures: Some(5), background_texture_probability: Some(0.4), ..full() };
        let drawn: Vec<_> = (0..2000).map(|i| draw(&r, 1, i, &[])).collect();
        let shown: Vec<u32> = drawn.iter().filter_map(|d| d.background_texture).collect();
        assert!((shown.len() as f64 / 2000.0 - 0.4).abs() < 0.04, "{}", shown.len());
        assert!((0..5).all(|k| shown.contains(&k)) && shown.iter().all(|k| *k < 5));
        assert!(drawn.iter().all(|d| d.background_texture.is_some() != d.background_color.is_some()));
        assert_eq!(r.background_texture_images(8, 8).len(), 5);
    }

    #[test]
    fn calibration_offsets_stay_within_their_jitter_and_move_the_camera() {
        let r = Randomise { focal_jitter: Some(0.01), principal_point_jitter_px: Some(3.0), ..full() };
        let cam = photopose_render::Camera::pinhole(640, 480, 800.0, 790.0, 320.0, 240.0).unwrap();
        let mut seen = [false; 4];
        for i in 0..500 {
            let d = draw(&r, 2, i, &[]);
            let [k, dx, dy] = d.calibration_offset.unwrap();
            assert!((0.99..=1.01).contains(&k) && dx.abs() <= 3.0 && dy.abs() <= 3.0, "{k} {dx} {dy}");
            seen = [seen[0] || k < 0.995, seen[1] || k > 1.005, seen[2] || dx < -2.0, seen[3] || dy > 2.0];
            let c = d.camera(&cam);
            assert!((c.fx - 800.0 * k as f64).abs() < 1e-9 && (c.fy - 790.0 * k as f64).abs() < 1e-9);
            assert!((c.cx - 320.0 - dx as f64).abs() < 1e-9 && (c.cy - 240.0 - dy as f64).abs() < 1e-9);
            assert_eq!(Randomised { calibration_offset: None, ..d }, draw(&full(), 2, i, &[]));
        }
        assert_eq!(seen, [true; 4]);
        assert_eq!(Randomised::default().camera(&cam), cam);
    }

    #[test]
    fn a_share_of_samples_keeps_the_rig_appearance() {
        let r = Randomise { unchanged_probability: Some(0.3), ..full() };
        let kept = (0..2000).filter(|&i| draw(&r, 3, i, &[]).is_empty()).count() as f64 / 2000.0;
        assert!((kept - 0.3).abs() < 0.04, "{kept}");
        let changed = (0..50).find(|&i| !draw(&r, 3, i, &[]).is_empty()).unwrap();
        assert_eq!(draw(&r, 3, changed, &[]), draw(&full(), 3, changed, &[]));
    }

    #[test]
    fn backgrounds_are_drawn_with_their_probability() {
        let names: Vec<String> = (0..4).map(|k| format!("bg{k}.png")).collect();
        let r = Randomise { background_images: Some("bg".into()), background_image_probability: Some(0.25), ..full() };
        let shown: Vec<_> = (0..2000).filter_map(|i| draw(&r, 2, i, &names).background_image).collect();
        let share = shown.len() as f64 / 2000.0;
        assert!((share - 0.25).abs() < 0.04, "{share}");
        assert!(names.iter().all(|n| shown.contains(n)));
    }

    #[test]
    fn bad_ranges_and_folders_name_the_field() {
        let rig = Path::new("/tmp/rig.toml");
        let cases: Vec<(Randomise, &str)> = vec![
            (Randomise { ring_intensity_scale: Some([2.0, 1.0]), ..Default::default() }, "ring_intensity_scale"),
            (Randomise { read_noise: Some([-1.0, 1.0]), ..Default::default() }, "read_noise"),
            (Randomise { exposure_scale: Some([f32::NAN, 1.0]), ..Default::default() }, "exposure_scale"),
            (Randomise { background_color: Some([[0.5; 3], [0.1; 3]]), ..Default::default() }, "background_color"),
            (Randomise { blur_sigma: Some([0.0, 40.0]), ..Default::default() }, "blur_sigma"),
            (Randomise { key_azimuth_deg: Some([0.0, 270.0]), ..Default::default() }, "key_azimuth_deg"),
            (
                Randomise { background_image_probability: Some(0.5), ..Default::default() },
                "background_image_probability",
            ),
            (Randomise { distractors: Some([3, 1]), ..Default::default() }, "distractors"),
            (Randomise { occluders: Some([0, 9]), ..Default::default() }, "occluders"),
            (Randomise { extra_lamps: Some([0, 20]), ..Default::default() }, "extra_lamps"),
            (Randomise { clutter_size_mm: Some([10.0, 20.0]), ..Default::default() }, "clutter_size_mm"),
            (
                Randomise { occluders: Some([1, 1]), clutter_size_mm: Some([-1.0, 20.0]), ..Default::default() },
                "clutter_size_mm",
            ),
            (
                Randomise {
                    extra_lamps: Some([1, 1]),
                    extra_lamp_irradiance: Some([f32::NAN, 1.0]),
                    ..Default::default()
                },
                "extra_lamp_irradiance",
            ),
            (Randomise { key_elevation_deg: Some([10.0, 100.0]), ..Default::default() }, "key_elevation_deg"),
            (Randomise { background_textures: Some(0), ..Default::default() }, "background_textures"),
            (Randomise { gamma: Some([0.1, 1.0]), ..Default::default() }, "gamma"),
            (Randomise { focal_jitter: Some(0.2), ..Default::default() }, "focal_jitter"),
            (Randomise { ring_lamps: Some([0, 4]), ..Default::default() }, "ring_lamps"),
            (Randomise { ring_lamps: Some([4, 30]), ..Default::default() }, "ring_lamps"),
            (Randomise { focal_jitter: Some(f32::NAN), ..Default::default() }, "focal_jitter"),
            (Randomise { principal_point_jitter_px: Some(-1.0), ..Default::default() }, "principal_point_jitter_px"),
            (Randomise { background_textures: Some(65), ..Default::default() }, "background_textures"),
            (
                Randomise { background_texture_probability: Some(0.5), ..Default::default() },
                "background_texture_probability",
            ),
            (Randomise { part_plain_probability: Some(1.5), ..Default::default() }, "part_plain_probability"),
            (Randomise { part_plain_probability: Some(f64::NAN), ..Default::default() }, "part_plain_probability"),
            (Randomise { ring_shadows_probability: Some(-0.1), ..Default::default() }, "ring_shadows_probability"),
        ];
        for (r, field) in cases {
            let e = r.validate(rig).unwrap_err().to_string();
            assert!(e.contains(&format!("randomise.{field}")) && e.contains("rig.toml"), "{e}");
        }
        let empty = tempfile::tempdir().unwrap();
        std::fs::write(empty.path().join("notes.txt"), "x").unwrap();
        let r = Randomise { background_images: Some(empty.path().to_path_buf()), ..Default::default() };
        let e = r.validate(rig).unwrap_err().to_string();
        assert!(e.contains("background_images") && e.contains("no .png"), "{e}");
        assert!(full().validate(rig).is_ok());
    }
}
