//! Rendering rig samples (feature `gpu`): the parts, the stage disc, the lights and the
//! sensor of a [`Rig`], uploaded once and drawn for many samples.

use std::path::Path;
use std::sync::Arc;

use glam::{DQuat, DVec3};
use photopose_render::Camera;
use photopose_render::gpu::{
    Background, DrawObject, Frame, FrameTicket, GpuMaterial, GpuMesh, Light, MaterialDesc, RenderOptions, Renderer,
    Scene, SurfaceMaps,
};
use photopose_render::mesh::Mesh;
use photopose_render::pose::Isometry3;
use photopose_render::sensor::SensorModel;
use photopose_texture::maps::{MapParams, load_maps, maps_from_height};
use photopose_texture::pbf::{PbfParams, Skin, synthesize_pbf};

use crate::DatasetError;
use crate::randomise::Randomised;
use crate::resting::{RestingPose, pick};
use crate::rig::Rig;
use crate::sample::{SamplePoses, StageSample, poses, resting_poses};

/// Object id of the part in the id buffer (the disc is 2).
pub const PART_ID: u32 = 1;

/// The surface maps a rig asks for (None for plain Ti-64). `rig_dir` resolves relative paths.
pub fn rig_maps(rig: &Rig, rig_dir: &Path) -> Result<Option<Vec<photopose_texture::maps::MapSet>>, DatasetError> {
    let t = &rig.texture;
    Ok(match t.kind.as_str() {
        "pbf" => {
            let mp = MapParams { texel_mm: t.texel_mm, ..MapParams::default() };
            let sets = Skin::ALL
                .iter()
                .map(|&skin| {
                    let h = synthesize_pbf(&PbfParams { seed: t.seed, ..PbfParams::preset(skin) }, t.size, t.pitch_mm);
                    maps_from_height(&h, skin, &mp)
                })
                .collect::<Result<Vec<_>, _>>()?;
            Some(sets)
        }
        "maps" => Some(load_maps(&rig_dir.join(t.maps.as_ref().expect("validated")))?.1),
        _ => None,
    })
}

/// A renderer set up for one rig and its parts.
pub struct RigRenderer {
    renderer: Renderer,
    rig: Rig,
    camera: Camera,
    parts: Vec<(GpuMesh, Vec<RestingPose>)>,
    disc: GpuMesh,
    disc_mat: GpuMaterial,
    part_mat: GpuMaterial,
    /// The part's material at each `[randomise]` roughness level (factor, material).
    part_mats: Vec<(f32, GpuMaterial)>,
    background: Background,
    /// The `[randomise]` background photographs (file name, image at the output size).
    backgrounds: Vec<(String, Arc<image::RgbaImage>)>,
    opts: RenderOptions,
}

impl RigRenderer {
    /// Upload the parts (each resting on the stage as modelled), the disc and the materials.
    /// `full_masks`: also render each part's occlusion-free silhouette (BOP's `mask`).
    pub fn new(
        rig: &Rig,
        camera: Camera,
        parts: &[Mesh],
        rig_dir: &Path,
        full_masks: bool,
    ) -> Result<Self, DatasetError> {
        let renderer = Renderer::new()?;
        let uploaded = parts
            .iter()
            .map(|m| Ok((renderer.upload(m)?, resting_poses(rig, m)?)))
            .collect::<Result<Vec<_>, DatasetError>>()?;
        let rs = &rig.rotation_stage;
        let disc = renderer.upload(&crate::artefacts::stage_disc(rs.disc_radius_mm, rs.disc_height_mm))?;
        let disc_mat = renderer.upload_material(&MaterialDesc::matte(rs.disc_color, 0.7))?;
        let part_desc = match rig_maps(rig, rig_dir)? {
            Some(sets) => MaterialDesc::textured_metal(SurfaceMaps::from_texture(&sets)?),
            None => MaterialDesc::ti64(),
        };
        let part_mat = renderer.upload_material(&part_desc)?;
        let part_mats = rig
            .randomise
            .roughness_levels()
            .into_iter()
            .map(|k| {
                let desc = MaterialDesc { roughness: part_desc.roughness * k, ..part_desc.clone() };
                Ok((k, renderer.upload_material(&desc)?))
            })
            .collect::<Result<Vec<_>, DatasetError>>()?;
        let background = match &rig.background.image {
            Some(p) => {
                let path = rig_dir.join(p);
                let img = image::open(&path).map_err(|e| DatasetError::Config {
                    path: path.clone(),
                    message: format!("background image: {e}"),
                })?;
                Background::Image(Arc::new(img.to_rgba8()))
            }
            None => Background::Color(rig.background.color),
        };
        let mut backgrounds = Vec::new();
        for path in rig.randomise.background_files(rig_dir)? {
            let img = image::open(&path).map_err(|e| DatasetError::Config {
                path: path.clone(),
                message: format!("randomise.background_images: cannot read the image: {e}"),
            })?;
            let img = img.resize_exact(camera.width, camera.height, image::imageops::FilterType::Triangle).to_rgba8();
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            backgrounds.push((name, Arc::new(img)));
        }
        let opts = RenderOptions {
            msaa: rig.render.msaa,
            sample_shading: rig.render.sample_shading,
            supersample: rig.render.supersample as f64,
            shadows: rig.render.shadows && rig.lights.key_direction.is_some(),
            instance_masks: full_masks,
            normals: false,
            sensor: rig.sensor,
            ..RenderOptions::default()
        };
        Ok(Self {
            renderer,
            rig: rig.clone(),
            camera,
            parts: uploaded,
            disc,
            disc_mat,
            part_mat,
            part_mats,
            background,
            backgrounds,
            opts,
        })
    }

    /// The camera images are rendered with.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The renderer (for profiling: [`Renderer::set_pass_timing`]).
    pub fn renderer_mut(&mut self) -> &mut Renderer {
        &mut self.renderer
    }

    /// Resting poses of each part.
    pub fn rests(&self) -> Vec<Vec<RestingPose>> {
        self.parts.iter().map(|p| p.1.clone()).collect()
    }

    /// The appearance of sample `index` under `seed`, drawn from the rig's `[randomise]`.
    pub fn appearance(&self, seed: u64, index: u64) -> Randomised {
        let names: Vec<String> = self.backgrounds.iter().map(|(n, _)| n.clone()).collect();
        crate::randomise::draw(&self.rig.randomise, seed, index, &names)
    }

    /// Render part `part` at sample `s` (its resting pose picked by `s.rest_u`) with the
    /// appearance `a`.
    pub fn render(
        &mut self,
        part: usize,
        s: &StageSample,
        a: &Randomised,
    ) -> Result<(Frame, SamplePoses), DatasetError> {
        let (ticket, poses) = self.submit(part, s, a)?;
        Ok((self.collect(ticket)?, poses))
    }

    /// Read back a frame started by [`RigRenderer::submit`].
    pub fn collect(&mut self, ticket: FrameTicket) -> Result<Frame, DatasetError> {
        Ok(self.renderer.collect(ticket)?)
    }

    /// Start rendering part `part` at sample `s`; the frame renders while the caller works
    /// (see [`Renderer::submit`]).
    pub fn submit(
        &mut self,
        part: usize,
        s: &StageSample,
        a: &Randomised,
    ) -> Result<(FrameTicket, SamplePoses), DatasetError> {
        let (mesh, rests) = &self.parts[part];
        let rest = pick(rests, s.rest_u);
        let p = SamplePoses { rest, ..poses(&self.rig, &rests[rest].world_from_model, s) };
        let lights = sample_lights(&self.rig, &p.cam_from_world, s, a);
        let part_mat = match a.part_roughness_scale {
            Some(k) => self.part_mats.iter().find(|(level, _)| *level == k).map(|(_, m)| m).unwrap_or(&self.part_mat),
            None => &self.part_mat,
        };
        let stage_mat = match a.stage_color {
            Some(c) => Some(self.renderer.upload_material(&MaterialDesc::matte(c, 0.7))?),
            None => None,
        };
        let background = match (&a.background_image, a.background_color) {
            (Some(name), _) => match self.backgrounds.iter().find(|(n, _)| n == name) {
                Some((_, img)) => Background::Image(img.clone()),
                None => self.background.clone(),
            },
            (None, Some(c)) => Background::Color(c),
            (None, None) => self.background.clone(),
        };
        let scene = Scene {
            camera: self.camera,
            cam_from_world: p.cam_from_world,
            objects: vec![
                DrawObject { mesh, world_from_model: p.world_from_model, material: Some(part_mat), id: PART_ID },
                DrawObject {
                    mesh: &self.disc,
                    world_from_model: p.world_from_stage,
                    material: Some(stage_mat.as_ref().unwrap_or(&self.disc_mat)),
                    id: 2,
                },
            ],
            lights,
            ambient: a.ambient.unwrap_or(self.rig.lights.ambient),
            background,
        };
        let sensor = sample_sensor(&self.opts.sensor, s, a);
        let opts = RenderOptions { sensor, ..self.opts };
        Ok((self.renderer.submit(&scene, &opts)?, p))
    }
}

/// The lights of sample `s` with appearance `a` (world frame): the key light turned and
/// scaled as drawn, the ring around the camera at `cam_from_world`, both tinted.
pub fn sample_lights(rig: &Rig, cam_from_world: &Isometry3, s: &StageSample, a: &Randomised) -> Vec<Light> {
    let l = &rig.lights;
    let world_from_cam = cam_from_world.inverse();
    let mut lights = Vec::new();
    let tint = a.light_tint();
    let scaled = |v: f32| tint.map(|t| t * v);
    if let Some(d) = l.key_direction {
        let irradiance = scaled(l.key_irradiance * a.key_irradiance_scale.unwrap_or(1.0));
        let turn = DQuat::from_rotation_z((a.key_azimuth_deg.unwrap_or(0.0) as f64).to_radians());
        lights.push(Light::Directional { direction: turn * DVec3::from(d).normalize(), irradiance });
    }
    let phase = Isometry3::from_rotation(DQuat::from_rotation_z(s.ring_phase_deg.to_radians()));
    lights.extend(Light::ring(
        &(world_from_cam * phase),
        l.ring_lamps,
        l.ring_radius_mm,
        0.0,
        scaled(l.ring_intensity * s.light_gain * a.ring_intensity_scale.unwrap_or(1.0)),
    ));
    lights
}

/// The sensor of sample `s` with appearance `a`: the rig's, with the sample's noise seed and
/// the exposure, read noise and blur drawn.
pub fn sample_sensor(base: &SensorModel, s: &StageSample, a: &Randomised) -> SensorModel {
    SensorModel {
        seed: s.noise_seed,
        exposure: base.exposure * a.exposure_scale.unwrap_or(1.0),
        read_noise: a.read_noise.unwrap_or(base.read_noise),
        blur_sigma: a.blur_sigma.unwrap_or(base.blur_sigma),
        ..*base
    }
}
