//! One sample's draw from the `[randomise]` ranges: what it drew ([`Randomised`], recorded in
//! its label) and the per-field-group random streams keyed by (seed, index, tag).

use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::{
    Clutter, ClutterRole, ClutterShape, DEFAULT_EXTRA_LAMP_IRRADIANCE, Lamp, MAX_CLUTTER, MAX_EXTRA_LAMPS, Randomise,
    tint,
};

/// What one sample drew (its label's `randomised`); `None`: the rig's own value.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomised {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_color: Option<[f32; 3]>,
    /// The photograph's file name in the background folder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_image: Option<String>,
    /// The procedural background texture's index (see [`procedural_background`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background_texture: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage_color: Option<[f32; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ring_intensity_scale: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_irradiance_scale: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_azimuth_deg: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ambient: Option<[f32; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub color_temperature_k: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure_scale: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub read_noise: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blur_sigma: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_roughness_scale: Option<f32>,
    /// Which maps the part shows: those synthesised with seed `texture.seed` + this.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_texture: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_texel_scale: Option<f32>,
    /// `Some(true)`: the part is drawn as one plain metal, the mean of the maps of
    /// `part_texture` (see [`Randomise::part_plain_probability`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part_plain: Option<bool>,
    /// `Some(true)`: every ring lamp casts a shadow (see
    /// [`Randomise::ring_shadows_probability`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ring_shadows: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_elevation_deg: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ring_lamps: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f32>,
    /// How the camera that took the picture differs from the calibration: focal length
    /// factor, principal point shift x and y in output pixels (see [`Randomised::camera`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration_offset: Option<[f32; 3]>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_lamps: Vec<Lamp>,
    /// Distractors, then occluders.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clutter: Vec<Clutter>,
}

impl Randomised {
    /// Whether nothing was drawn (a rig without `[randomise]`).
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// The camera that takes the picture: `calibrated` with the drawn calibration offset
    /// (itself without one).
    pub fn camera(&self, calibrated: &photopose_render::Camera) -> photopose_render::Camera {
        let mut c = *calibrated;
        if let Some([k, dx, dy]) = self.calibration_offset {
            c.fx *= k as f64;
            c.fy *= k as f64;
            c.cx += dx as f64;
            c.cy += dy as f64;
        }
        c
    }

    /// The linear RGB tint of the drawn colour temperature (white without one).
    pub fn light_tint(&self) -> [f32; 3] {
        self.color_temperature_k.map_or([1.0; 3], tint)
    }
}

/// The random stream of one sample for one group of fields (`tag`): groups added later draw
/// from streams of their own, so earlier fields' draws stay as they were.
pub(crate) fn stream(seed: u64, index: u64, tag: &[u8; 8]) -> rand_chacha::ChaCha8Rng {
    crate::seeded::stream(seed, index, tag, 0)
}

/// A count uniform over `[min, max]` from the uniform `u`.
fn count([a, b]: [u32; 2], u: f32) -> usize {
    (a + ((u * (b - a + 1) as f32) as u32).min(b - a)) as usize
}

/// The appearance of sample `index` of a dataset with `seed`; `backgrounds` are the names of
/// the background photographs (see [`Randomise::background_files`]).
pub fn draw(r: &Randomise, seed: u64, index: u64, backgrounds: &[String]) -> Randomised {
    if r.is_empty() {
        return Randomised::default();
    }
    let mut rng = stream(seed, index, b"randomis");
    // Every field has its own uniforms whether or not it is set, so that adding one range to
    // a rig leaves the others' draws as they were: background colour 0..3, stage colour
    // 3..6, ambient 6..9, photograph or not 9, which photograph 10, unchanged or not 11,
    // then the scalars in field order (the part's roughness last, 19).
    let t: [f32; 20] = std::array::from_fn(|_| rng.random::<f32>());
    let scalar = |r: Option<[f32; 2]>, k: usize| r.map(|[a, b]| a + (b - a) * t[k]);
    let colour =
        |r: Option<[[f32; 3]; 2]>, k: usize| r.map(|[a, b]| [0, 1, 2].map(|c| a[c] + (b[c] - a[c]) * t[k + c]));
    if t[11] < r.unchanged_probability.unwrap_or(0.0) as f32 {
        return Randomised::default();
    }
    let p = r.background_image_probability.unwrap_or(0.5) as f32;
    let background_image = (!backgrounds.is_empty() && t[9] < p)
        .then(|| backgrounds[((t[10] * backgrounds.len() as f32) as usize).min(backgrounds.len() - 1)].clone());
    let mut textures = stream(seed, index, b"bgtextur");
    let (shown, which) = (textures.random::<f32>(), textures.random::<f32>());
    let background_texture = match r.background_textures {
        Some(n) if background_image.is_none() && shown < r.background_texture_probability.unwrap_or(0.5) as f32 => {
            Some(((which * n as f32) as u32).min(n - 1))
        }
        _ => None,
    };
    let calibration_offset = (r.focal_jitter.is_some() || r.principal_point_jitter_px.is_some()).then(|| {
        let mut rng = stream(seed, index, b"calibrat");
        let u: [f32; 3] = std::array::from_fn(|_| 2.0 * rng.random::<f32>() - 1.0);
        let (j, p) = (r.focal_jitter.unwrap_or(0.0), r.principal_point_jitter_px.unwrap_or(0.0));
        [1.0 + j * u[0], p * u[1], p * u[2]]
    });
    let mut surface = stream(seed, index, b"texture\0");
    let (which_seed, which_texel) = (surface.random::<f32>(), surface.random::<f32>());
    let pick = |u: f32, v: &[f32]| v[((u * v.len() as f32) as usize).min(v.len() - 1)];
    let part_texture = r.part_texture_seeds.map(|n| ((which_seed * n as f32) as u32).min(n - 1));
    let part_plain = r
        .part_plain_probability
        .is_some_and(|p| stream(seed, index, b"plainmtl").random::<f32>() < p as f32)
        .then_some(true);
    let ring_shadows = r
        .ring_shadows_probability
        .is_some_and(|p| stream(seed, index, b"ringshad").random::<f32>() < p as f32)
        .then_some(true);
    // A plain part shows no map texels.
    let part_texel_scale =
        r.part_texel_scale.filter(|_| part_plain.is_none()).map(|_| pick(which_texel, &r.texel_levels()));
    let gamma = r.gamma.map(|[a, b]| a + (b - a) * stream(seed, index, b"sensor\0\0").random::<f32>());
    let mut lamps = stream(seed, index, b"lamps\0\0\0");
    let key_elevation_deg = r.key_elevation_deg.map(|[a, b]| a + (b - a) * lamps.random::<f32>());
    let ring_lamps = r.ring_lamps.map(|counts| count(counts, stream(seed, index, b"ringlamp").random::<f32>()) as u32);
    let extra_lamps = match r.extra_lamps {
        Some(counts) => {
            let n = count(counts, lamps.random::<f32>());
            let [lo, hi] = r.extra_lamp_irradiance.unwrap_or(DEFAULT_EXTRA_LAMP_IRRADIANCE);
            (0..MAX_EXTRA_LAMPS)
                .map(|_| {
                    let u: [f32; 3] = std::array::from_fn(|_| lamps.random::<f32>());
                    let (az, el) = (u[0] * std::f32::consts::TAU, (15.0 + 75.0 * u[1]).to_radians());
                    Lamp {
                        direction: [-el.cos() * az.cos(), -el.cos() * az.sin(), -el.sin()],
                        irradiance: lo + (hi - lo) * u[2],
                    }
                })
                .take(n)
                .collect()
        }
        None => Vec::new(),
    };
    let mut clutter = Vec::new();
    let (sizes, palette) = (r.clutter_sizes(), r.clutter_palette());
    for (role, counts, tag) in
        [(ClutterRole::Distractor, r.distractors, b"distract"), (ClutterRole::Occluder, r.occluders, b"occluder")]
    {
        let Some(counts) = counts else { continue };
        let mut rng = stream(seed, index, tag);
        let n = count(counts, rng.random::<f32>());
        let turn = rng.random::<f32>();
        for k in 0..MAX_CLUTTER as usize {
            let mut u: [f32; 9] = std::array::from_fn(|_| rng.random::<f32>());
            if k < n {
                let pick = |u: f32, len: usize| ((u * len as f32) as usize).min(len - 1);
                if role == ClutterRole::Distractor {
                    // Each in its own sector around the part, so that they do not meet.
                    u[3] = (turn + (k as f32 + 0.8 * u[3]) / n as f32).fract();
                }
                clutter.push(Clutter {
                    role,
                    shape: ClutterShape::ALL[pick(u[0], ClutterShape::ALL.len())],
                    size_mm: sizes[pick(u[1], sizes.len())],
                    color: palette[pick(u[2], palette.len())],
                    place: [u[3], u[4], u[5], u[6], u[7], u[8]],
                    cam_from_model: None,
                });
            }
        }
    }
    Randomised {
        part_texture,
        part_texel_scale,
        part_plain,
        ring_shadows,
        ring_lamps,
        calibration_offset,
        gamma,
        key_elevation_deg,
        extra_lamps,
        clutter,
        background_color: if background_image.is_some() || background_texture.is_some() {
            None
        } else {
            colour(r.background_color, 0)
        },
        background_image,
        background_texture,
        stage_color: colour(r.stage_color, 3),
        ring_intensity_scale: scalar(r.ring_intensity_scale, 12),
        key_irradiance_scale: scalar(r.key_irradiance_scale, 13),
        ambient: colour(r.ambient, 6),
        color_temperature_k: scalar(r.color_temperature_k, 14),
        exposure_scale: scalar(r.exposure_scale, 15),
        read_noise: scalar(r.read_noise, 16),
        blur_sigma: scalar(r.blur_sigma, 17),
        key_azimuth_deg: scalar(r.key_azimuth_deg, 18),
        part_roughness_scale: r.part_roughness_scale.map(|_| {
            let levels = r.roughness_levels();
            levels[((t[19] * levels.len() as f32) as usize).min(levels.len() - 1)]
        }),
    }
}
