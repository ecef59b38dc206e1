//! What a frame draws: objects with poses and materials, lights, background, options.

use std::sync::Arc;

use glam::DVec3;
use photopose_io::Invalid;

use super::resources::{GpuMaterial, GpuMesh};
use crate::camera::Camera;
use crate::pose::Isometry3;
use crate::sensor::SensorModel;

/// A light in the world frame. Intensities are linear RGB in the renderer's radiance units:
/// point and spot lights give irradiance `intensity / d^2` at `d` mm; a directional light
/// gives `irradiance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// Isotropic point light.
    Point {
        /// Position, world frame, mm.
        position: DVec3,
        /// Radiant intensity.
        intensity: [f32; 3],
    },
    /// Spot light with a smooth edge between the inner and outer cone.
    Spot {
        /// Position, world frame, mm.
        position: DVec3,
        /// Axis (pointing away from the light), world frame.
        direction: DVec3,
        /// Half-angle of full intensity, degrees.
        inner_deg: f64,
        /// Half-angle where intensity reaches zero, degrees.
        outer_deg: f64,
        /// Radiant intensity on the axis.
        intensity: [f32; 3],
    },
    /// Light from infinitely far away.
    Directional {
        /// Direction the light travels, world frame.
        direction: DVec3,
        /// Irradiance on a surface facing the light.
        irradiance: [f32; 3],
    },
}

impl Light {
    /// A ring light: `n` point lights on a circle of `radius` mm around the camera's optical
    /// axis, `offset` mm in front of the lens, sharing `total` intensity. `world_from_cam`
    /// places the camera.
    pub fn ring(world_from_cam: &Isometry3, n: usize, radius: f64, offset: f64, total: [f32; 3]) -> Vec<Light> {
        let k = 1.0 / n.max(1) as f32;
        (0..n)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / n as f64;
                Light::Point {
                    position: world_from_cam.transform_point(DVec3::new(radius * t.cos(), radius * t.sin(), offset)),
                    intensity: [total[0] * k, total[1] * k, total[2] * k],
                }
            })
            .collect()
    }
}

impl Light {
    /// Check the light's numbers are finite and its cone is valid (names the field).
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        let finite3 = |v: [f32; 3]| v.iter().all(|c| c.is_finite() && *c >= 0.0);
        match self {
            Light::Point { position, intensity } => {
                if !position.is_finite() || !finite3(*intensity) {
                    return Err(Invalid::new(
                        "light",
                        format!(
                            "point light at {position}: position and intensity {intensity:?} must be finite, intensity not negative"
                        ),
                    ));
                }
            }
            Light::Spot { position, direction, inner_deg, outer_deg, intensity } => {
                if !(position.is_finite() && finite3(*intensity) && direction.length() > 0.0 && direction.is_finite()) {
                    return Err(Invalid::new(
                        "light",
                        format!(
                            "spot light at {position}: position, direction {direction} and intensity {intensity:?} must be finite (direction not zero, intensity not negative)"
                        ),
                    ));
                }
                if !(*inner_deg >= 0.0 && inner_deg <= outer_deg && *outer_deg <= 90.0) {
                    return Err(Invalid::new(
                        "light",
                        format!("spot light: give 0 <= inner_deg ({inner_deg}) <= outer_deg ({outer_deg}) <= 90"),
                    ));
                }
            }
            Light::Directional { direction, irradiance } => {
                if !(direction.length() > 0.0 && direction.is_finite() && finite3(*irradiance)) {
                    return Err(Invalid::new(
                        "light",
                        format!(
                            "directional light: direction {direction} and irradiance {irradiance:?} must be finite (direction not zero, irradiance not negative)"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Scene<'_> {
    /// Check everything the frame takes from its caller before any GPU work: the camera,
    /// the number of lights and every light, ambient, background and poses.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        self.camera.validate().map_err(|e| Invalid::new("camera", format!("camera: {e}")))?;
        photopose_io::limits::check_limit("lights", self.lights.len() as u64, "MAX_LIGHTS")
            .map_err(|e| Invalid::new("lights", e.to_string()))?;
        for (i, l) in self.lights.iter().enumerate() {
            l.validate().map_err(|e| e.within(&format!("lights[{i}]")))?;
        }
        if !self.ambient.iter().all(|c| c.is_finite() && *c >= 0.0) {
            return Err(Invalid::new("ambient", format!("ambient {:?} must be finite and not negative", self.ambient)));
        }
        if let Background::Color(c) = &self.background
            && !c.iter().all(|c| c.is_finite() && *c >= 0.0)
        {
            return Err(Invalid::new("background", format!("background colour {c:?} must be finite and not negative")));
        }
        if !self.cam_from_world.is_finite() {
            return Err(Invalid::new("cam_from_world", "cam_from_world is not finite"));
        }
        for o in &self.objects {
            if !o.world_from_model.is_finite() {
                return Err(Invalid::new(
                    format!("objects[{}].world_from_model", o.id),
                    format!("object {}: world_from_model is not finite", o.id),
                ));
            }
        }
        Ok(())
    }
}

/// One object of a scene.
#[derive(Clone, Copy)]
pub struct DrawObject<'a> {
    /// The uploaded mesh.
    pub mesh: &'a GpuMesh,
    /// Where the model sits in the world.
    pub world_from_model: Isometry3,
    /// A material for the whole mesh, or `None` for the mesh's own materials.
    pub material: Option<&'a GpuMaterial>,
    /// Its id in the id image and masks (1, 2, ...; 0 is the background).
    pub id: u32,
}

/// Everything one frame draws.
#[derive(Clone)]
pub struct Scene<'a> {
    /// The calibrated camera (distortion included).
    pub camera: Camera,
    /// Where the camera is: maps world points into the OpenCV camera frame.
    pub cam_from_world: Isometry3,
    /// The objects (the part, the stage, a backdrop: all ordinary meshes).
    pub objects: Vec<DrawObject<'a>>,
    /// Lights (at most 32); light 0 casts shadows when `shadows` is on, the point lights
    /// with `point_shadows`.
    pub lights: Vec<Light>,
    /// Ambient radiance (linear RGB).
    pub ambient: [f32; 3],
    /// Background.
    pub background: Background,
}

/// What shows where no object is.
#[derive(Clone, Debug)]
pub enum Background {
    /// A uniform linear-RGB radiance.
    Color([f32; 3]),
    /// An image stretched over the output frame (sRGB-encoded RGBA8), lit at radiance 1.
    Image(Arc<image::RgbaImage>),
}

/// Per-frame rendering options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Colour anti-aliasing samples per output pixel: 1 or 4. With 4 the view is drawn at
    /// (at least) twice the resolution in each axis (2 x 2 samples per output pixel, where
    /// visibility and coverage are decided). Shading then follows `sample_shading`. Depth,
    /// ids and masks are never blended: a pinhole view puts a sample on every output pixel
    /// centre, so they are exact there; through a distorting lens they are the nearest
    /// sample's.
    pub msaa: u32,
    /// With `msaa` 4: shade every sample and resolve with a tent filter (supersampling, as
    /// Vulkan's sample-rate shading), instead of shading once per 2 x 2 block and surface
    /// (MSAA's rate, a quarter of the shading work: each sample takes the shading of the
    /// nearest block that sees its object at nearly its depth). Per-sample shading keeps
    /// sub-pixel creases and grooves of one object that block-rate shading can fade, at
    /// about 1.3x the frame time.
    pub sample_shading: bool,
    /// View pixels per output pixel when the camera distorts (see
    /// [`crate::lens::UndistortedView`]); at least 2 when `msaa` is 4.
    pub supersample: f64,
    /// Shadow map for light 0.
    pub shadows: bool,
    /// A shadow map for every point light too (a ring light's lamps; light 0 also when it
    /// is one): each one more depth pass and one more lookup per shaded sample; at most
    /// `MAX_POINT_SHADOWS` point lights after light 0.
    pub point_shadows: bool,
    /// Shadow-map size, px.
    pub shadow_map_size: u32,
    /// Render one full-silhouette (occlusion-free) mask per object, as BOP's `mask`.
    pub instance_masks: bool,
    /// With `instance_masks`, only the object with this id gets one (None: every object):
    /// each mask is a pass of its own.
    pub instance_mask_only: Option<u32>,
    /// Read back camera-frame normals.
    pub normals: bool,
    /// The sensor model.
    pub sensor: SensorModel,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            msaa: 4,
            sample_shading: false,
            supersample: 2.0,
            shadows: true,
            point_shadows: false,
            shadow_map_size: 1024,
            instance_masks: false,
            instance_mask_only: None,
            normals: false,
            sensor: SensorModel::default(),
        }
    }
}

impl RenderOptions {
    /// Check every option (names the field).
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        self.sensor.validate()?;
        if self.msaa != 1 && self.msaa != 4 {
            return Err(Invalid::new("msaa", format!("msaa must be 1 or 4, got {}", self.msaa)));
        }
        let max = photopose_io::limits::MAX_SUPERSAMPLE as f64;
        if !(self.supersample >= 0.25 && self.supersample <= max) {
            return Err(Invalid::new(
                "supersample",
                format!("supersample = {}: give 0.25 to {max} (MAX_SUPERSAMPLE)", self.supersample),
            ));
        }
        if !(64..=8192).contains(&self.shadow_map_size) {
            return Err(Invalid::new(
                "shadow_map_size",
                format!("shadow_map_size = {}: give 64 to 8192 px", self.shadow_map_size),
            ));
        }
        Ok(())
    }

    /// The bare raster pass: no anti-aliasing, no shadows, no extra outputs, ideal sensor.
    pub fn bare() -> Self {
        Self {
            msaa: 1,
            shadows: false,
            instance_masks: false,
            normals: false,
            sensor: SensorModel::ideal(),
            ..Self::default()
        }
    }
}
