//! Rendering rig samples (feature `gpu`): the parts, the stage disc, the lights and the
//! sensor of a [`Rig`], uploaded once and drawn for many samples.

use std::path::Path;
use std::sync::Arc;

use glam::{DQuat, DVec3};
use photopose_render::Camera;
use photopose_render::gpu::{
    Background, DrawObject, Frame, FrameTicket, GpuMaterial, GpuMesh, Light, MaterialDesc, MaterialVariant,
    RenderOptions, Renderer, Scene, SurfaceMaps,
};
use photopose_render::mesh::Mesh;
use photopose_render::pose::Isometry3;
use photopose_render::sensor::SensorModel;
use photopose_texture::maps::{MapParams, load_maps, maps_from_height};
use photopose_texture::pbf::{PbfParams, Skin, synthesize_pbf};

use crate::DatasetError;
use crate::randomise::{Clutter, ClutterRole, ClutterShape, Randomised};
use crate::resting::{RestingPose, pick};
use crate::rig::Rig;
use crate::sample::{SamplePoses, StageSample, poses, resting_poses};

/// Object id of the part in the id buffer (the disc is 2, clutter 3 on).
pub const PART_ID: u32 = 1;
/// Id of the first piece of clutter in the id buffer.
pub const CLUTTER_ID: u32 = 3;

/// The surface maps a rig asks for (None for plain Ti-64). `rig_dir` resolves relative paths.
pub fn rig_maps(rig: &Rig, rig_dir: &Path) -> Result<Option<Vec<photopose_texture::maps::MapSet>>, DatasetError> {
    rig_maps_seeded(rig, rig_dir, rig.texture.seed)
}

/// [`rig_maps`] with PBF maps synthesised with `seed` instead of the rig's.
pub(crate) fn rig_maps_seeded(
    rig: &Rig,
    rig_dir: &Path,
    seed: u64,
) -> Result<Option<Vec<photopose_texture::maps::MapSet>>, DatasetError> {
    let t = &rig.texture;
    Ok(match t.kind.as_str() {
        "pbf" => {
            let mp = MapParams { texel_mm: t.texel_mm, ..MapParams::default() };
            let sets = Skin::ALL
                .iter()
                .map(|&skin| {
                    let h = synthesize_pbf(&PbfParams { seed, ..PbfParams::preset(skin) }, t.size, t.pitch_mm);
                    maps_from_height(&h, skin, &mp)
                })
                .collect::<Result<Vec<_>, _>>()?;
            Some(sets)
        }
        "maps" => Some(load_maps(&rig_dir.join(t.maps.as_ref().expect("validated")))?.1),
        _ => None,
    })
}

/// One plain metal with the mean colour and roughness of surface maps: the part as drawn
/// without its maps (`[randomise] part_plain_probability`, and the scene descriptions other
/// renderers draw).
pub(crate) fn plain_metal(sets: &[photopose_texture::maps::MapSet]) -> MaterialDesc {
    let (mut albedo, mut roughness, mut n) = ([0.0f64; 3], 0.0f64, 0usize);
    for set in sets {
        for (a, r) in set.albedo.iter().zip(&set.roughness) {
            for c in 0..3 {
                albedo[c] += f64::from(a[c]);
            }
            roughness += f64::from(*r);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    MaterialDesc {
        base_color: albedo.map(|a| (a / n) as f32),
        roughness: (roughness / n) as f32,
        ..MaterialDesc::ti64()
    }
}

/// What tells the part's materials apart: the maps' seed, texel and roughness draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
struct PartLook {
    texture: Option<u32>,
    texel_bits: Option<u32>,
    roughness_bits: Option<u32>,
    plain: bool,
}

impl PartLook {
    fn of(a: &Randomised) -> Self {
        Self {
            texture: a.part_texture,
            texel_bits: a.part_texel_scale.map(f32::to_bits),
            roughness_bits: a.part_roughness_scale.map(f32::to_bits),
            plain: a.part_plain == Some(true),
        }
    }
}

/// A renderer set up for one rig and its parts.
pub struct RigRenderer {
    renderer: Renderer,
    rig: Rig,
    camera: Camera,
    parts: Vec<(GpuMesh, Vec<RestingPose>)>,
    /// Each part's bounding-box centre (model frame) and half diagonal, mm.
    extents: Vec<(DVec3, f64)>,
    /// The `[randomise]` clutter meshes: (shape, size mm, mesh).
    clutter_meshes: Vec<(ClutterShape, f32, GpuMesh)>,
    /// The `[randomise]` clutter palette: (colour, material).
    clutter_mats: Vec<([f32; 3], GpuMaterial)>,
    disc: GpuMesh,
    disc_mat: GpuMaterial,
    part_mat: GpuMaterial,
    /// The part's materials with the maps of the `[randomise]` texture seeds after the
    /// rig's own (`part_texture` 1, 2, ...).
    part_textures: Vec<GpuMaterial>,
    /// The plain metal of each set of maps (the rig's, then the texture seeds'), where the
    /// `[randomise]` draws plain parts; else empty.
    plain_parts: Vec<MaterialDesc>,
    /// The part's material for each look drawn so far (maps, texel and roughness factors),
    /// sharing the textures above; made on first use.
    part_mats: std::collections::HashMap<PartLook, GpuMaterial>,
    background: Background,
    /// The `[randomise]` background photographs (file name, image at the output size).
    backgrounds: Vec<(String, Arc<image::RgbaImage>)>,
    /// The `[randomise]` procedural background textures, at the output size.
    textures: Vec<Arc<image::RgbaImage>>,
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
        let plain = rig.randomise.part_plain_probability.is_some();
        let mut plain_parts = Vec::new();
        let part_desc = match rig_maps(rig, rig_dir)? {
            Some(sets) => {
                if plain {
                    plain_parts.push(plain_metal(&sets));
                }
                MaterialDesc::textured_metal(SurfaceMaps::from_texture(&sets)?)
            }
            None => MaterialDesc::ti64(),
        };
        let part_mat = renderer.upload_material(&part_desc)?;
        let part_textures = rig
            .randomise
            .texture_seeds(rig.texture.seed)
            .into_iter()
            .skip(1)
            .map(|seed| {
                let sets = rig_maps_seeded(rig, rig_dir, seed)?.expect("validated: texture.kind = \"pbf\"");
                if plain {
                    plain_parts.push(plain_metal(&sets));
                }
                Ok(renderer.upload_material(&MaterialDesc::textured_metal(SurfaceMaps::from_texture(&sets)?))?)
            })
            .collect::<Result<Vec<_>, DatasetError>>()?;
        let extents = parts
            .iter()
            .map(|m| {
                let (lo, hi) = m.bbox();
                ((lo + hi) * 0.5, (hi - lo).length() * 0.5)
            })
            .collect();
        let mut clutter_meshes = Vec::new();
        for size in rig.randomise.clutter_sizes() {
            for shape in ClutterShape::ALL {
                clutter_meshes.push((shape, size, renderer.upload(&clutter_mesh(shape, size))?));
            }
        }
        let clutter_mats = rig
            .randomise
            .clutter_palette()
            .into_iter()
            .enumerate()
            .map(|(k, c)| {
                Ok((c, renderer.upload_material(&MaterialDesc::matte(c, if k % 2 == 0 { 0.35 } else { 0.8 }))?))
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
            point_shadows: rig.render.ring_shadows,
            // Occluders hide part of the part: its full silhouette is what `visib_fract` needs.
            instance_masks: full_masks || rig.randomise.occluders.is_some_and(|r| r[1] > 0),
            instance_mask_only: Some(PART_ID),
            normals: false,
            sensor: rig.sensor,
            ..RenderOptions::default()
        };
        Ok(Self {
            renderer,
            rig: rig.clone(),
            camera,
            parts: uploaded,
            extents,
            clutter_meshes,
            clutter_mats,
            disc,
            disc_mat,
            part_mat,
            part_textures,
            plain_parts,
            part_mats: Default::default(),
            background,
            backgrounds,
            textures: rig
                .randomise
                .background_texture_images(camera.width, camera.height)
                .into_iter()
                .map(Arc::new)
                .collect(),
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

    /// `a` with each piece of clutter's `cam_from_model` set: where part `part` at sample `s`
    /// has it drawn (see [`place_clutter`]).
    pub fn placed(&self, part: usize, s: &StageSample, a: &Randomised) -> Randomised {
        let p = self.sample_poses(part, s);
        let mut a = a.clone();
        for c in &mut a.clutter {
            c.cam_from_model = Some(place_clutter(&self.rig, self.extents[part], &p, c));
        }
        a
    }

    /// The poses of part `part` at sample `s`, its resting pose picked by `s.rest_u`.
    fn sample_poses(&self, part: usize, s: &StageSample) -> SamplePoses {
        let rests = &self.parts[part].1;
        let rest = pick(rests, s.rest_u);
        SamplePoses { rest, ..poses(&self.rig, &rests[rest].world_from_model, s) }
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
        let p = self.sample_poses(part, s);
        let mesh = &self.parts[part].0;
        let lights = sample_lights(&self.rig, &p.cam_from_world, s, a);
        let look = PartLook::of(a);
        if look.plain && !self.part_mats.contains_key(&look) {
            let k = a.part_texture.unwrap_or(0) as usize;
            let desc = self.plain_parts.get(k).ok_or_else(|| DatasetError::Config {
                path: "randomised.part_plain".into(),
                message: format!("texture {k}: this rig's [randomise] draws no plain parts from it"),
            })?;
            let desc =
                MaterialDesc { roughness: desc.roughness * a.part_roughness_scale.unwrap_or(1.0), ..desc.clone() };
            let m = self.renderer.upload_material(&desc)?;
            self.part_mats.insert(look, m);
        } else if look != PartLook::default() && !self.part_mats.contains_key(&look) {
            let base = match a.part_texture {
                Some(k) if k > 0 => self.part_textures.get(k as usize - 1).ok_or_else(|| DatasetError::Config {
                    path: "randomised.part_texture".into(),
                    message: format!(
                        "{k}: this rig's [randomise] makes {} texture seeds",
                        self.part_textures.len() + 1
                    ),
                })?,
                _ => &self.part_mat,
            };
            let v = MaterialVariant {
                roughness_scale: a.part_roughness_scale.unwrap_or(1.0),
                texel_scale: a.part_texel_scale.unwrap_or(1.0),
            };
            let m = self.renderer.material_variant(base, v)?;
            self.part_mats.insert(look, m);
        }
        let part_mat = self.part_mats.get(&look).unwrap_or(&self.part_mat);
        let stage_mat = match a.stage_color {
            Some(c) => Some(self.renderer.upload_material(&MaterialDesc::matte(c, 0.7))?),
            None => None,
        };
        let texture = a.background_texture.and_then(|k| self.textures.get(k as usize));
        let background = match (&a.background_image, texture, a.background_color) {
            (Some(name), _, _) => match self.backgrounds.iter().find(|(n, _)| n == name) {
                Some((_, img)) => Background::Image(img.clone()),
                None => self.background.clone(),
            },
            (None, Some(img), _) => Background::Image(img.clone()),
            (None, None, Some(c)) => Background::Color(c),
            (None, None, None) => self.background.clone(),
        };
        let mut objects = vec![
            DrawObject { mesh, world_from_model: p.world_from_model, material: Some(part_mat), id: PART_ID },
            DrawObject {
                mesh: &self.disc,
                world_from_model: p.world_from_stage,
                material: Some(stage_mat.as_ref().unwrap_or(&self.disc_mat)),
                id: 2,
            },
        ];
        let world_from_cam = p.cam_from_world.inverse();
        for (k, c) in a.clutter.iter().enumerate() {
            let mesh = self.clutter_meshes.iter().find(|m| m.0 == c.shape && m.1 == c.size_mm);
            let mat = self.clutter_mats.iter().find(|m| m.0 == c.color);
            let (Some((_, _, mesh)), Some((_, mat))) = (mesh, mat) else {
                return Err(DatasetError::Config {
                    path: "randomised.clutter".into(),
                    message: format!("clutter {k}: a shape, size or colour this rig's [randomise] does not make"),
                });
            };
            // Placed already where the caller recorded it (`placed`), else here.
            let cam_from_model =
                c.cam_from_model.unwrap_or_else(|| place_clutter(&self.rig, self.extents[part], &p, c));
            objects.push(DrawObject {
                mesh,
                world_from_model: world_from_cam * cam_from_model,
                material: Some(mat),
                id: CLUTTER_ID + k as u32,
            });
        }
        let scene = Scene {
            camera: a.camera(&self.camera),
            cam_from_world: p.cam_from_world,
            objects,
            lights,
            ambient: a.ambient.unwrap_or(self.rig.lights.ambient),
            background,
        };
        let sensor = sample_sensor(&self.opts.sensor, s, a);
        let point_shadows = self.opts.point_shadows || a.ring_shadows == Some(true);
        let opts = RenderOptions { sensor, point_shadows, ..self.opts };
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
        let mut d = DVec3::from(d).normalize();
        if let Some(e) = a.key_elevation_deg {
            // The same azimuth, from `e` degrees above the stage plane.
            let h = DVec3::new(d.x, d.y, 0.0).try_normalize().unwrap_or(DVec3::X);
            let e = (e as f64).to_radians();
            d = h * e.cos() - DVec3::Z * e.sin();
        }
        lights.push(Light::Directional { direction: turn * d, irradiance });
    }
    for lamp in &a.extra_lamps {
        let direction = DVec3::from(lamp.direction.map(f64::from)).normalize();
        lights.push(Light::Directional { direction, irradiance: scaled(lamp.irradiance) });
    }
    let phase = Isometry3::from_rotation(DQuat::from_rotation_z(s.ring_phase_deg.to_radians()));
    lights.extend(Light::ring(
        &(world_from_cam * phase),
        a.ring_lamps.map_or(l.ring_lamps, |n| n as usize),
        l.ring_radius_mm,
        0.0,
        scaled(l.ring_intensity * s.light_gain * a.ring_intensity_scale.unwrap_or(1.0)),
    ));
    lights
}

/// A clutter mesh centred on its origin.
fn clutter_mesh(shape: ClutterShape, size: f32) -> Mesh {
    let h = size * 0.5;
    match shape {
        ClutterShape::Box => Mesh::cuboid(glam::Vec3::splat(-h), glam::Vec3::splat(h)),
        ClutterShape::Sphere => Mesh::uv_sphere(h, 32, 16),
        ClutterShape::Cylinder => {
            let mut m = crate::artefacts::stage_disc(h as f64, size as f64);
            m.recentre(photopose_render::mesh::Origin::BboxCentre).expect("a cylinder has a bounding box");
            m
        }
    }
}

/// Where a piece of clutter is drawn, in the camera frame, for a part whose bounding-box
/// centre and half diagonal (model frame) are `extent`, at poses `p`. From `c.place`:
/// - a distractor stands on the stage top beside the part: in direction `place[0]` of a turn
///   from the part's centre (the draw gives each distractor of a sample its own sector), at a distance of the part's half diagonal plus half its own size
///   plus up to another half diagonal (`place[1]`), kept on the disc, turned about the
///   vertical by `place[2]` of a turn;
/// - an occluder floats at 60 to 90 % of the part's distance (`place[2]`), seen in direction
///   `place[0]` from the part's centre, its centre 35 to 100 % (`place[1]`) of the sum of
///   the two angular radii away (so it covers some of the silhouette, all of it never from
///   the centre outwards), turned by a uniform rotation (`place[3..6]`).
pub fn place_clutter(rig: &Rig, extent: (DVec3, f64), p: &SamplePoses, c: &Clutter) -> Isometry3 {
    let (centre, radius) = extent;
    let u = c.place.map(f64::from);
    let half = c.size_mm as f64 * 0.5;
    match c.role {
        ClutterRole::Distractor => {
            let world_centre = p.world_from_model.transform_point(centre);
            let a = u[0] * std::f64::consts::TAU;
            let d = radius + half + u[1] * radius;
            let mut xy = glam::DVec2::new(world_centre.x, world_centre.y) + d * glam::DVec2::new(a.cos(), a.sin());
            let room = (rig.rotation_stage.disc_radius_mm - half).max(0.0);
            if xy.length() > room {
                xy *= room / xy.length();
            }
            let world =
                Isometry3::new(DQuat::from_rotation_z(u[2] * std::f64::consts::TAU), DVec3::new(xy.x, xy.y, half));
            p.cam_from_world * world
        }
        ClutterRole::Occluder => {
            let cc = p.cam_from_model.transform_point(centre);
            let dist = cc.length();
            let dir = cc / dist;
            let f = 0.6 + 0.3 * u[2];
            let (alpha_part, alpha_occ) = ((radius / dist).atan(), (half / (f * dist)).atan());
            let beta = (0.35 + 0.65 * u[1]) * (alpha_part + alpha_occ);
            let e1 = dir.cross(DVec3::Y).try_normalize().unwrap_or(DVec3::X);
            let e2 = dir.cross(e1);
            let phi = u[0] * std::f64::consts::TAU;
            let side = e1 * phi.cos() + e2 * phi.sin();
            let at = (dir * beta.cos() + side * beta.sin()) * (f * dist);
            // Shoemake's uniform rotation from three uniforms.
            let (r1, r2) = ((1.0 - u[3]).sqrt(), u[3].sqrt());
            let (t1, t2) = (u[4] * std::f64::consts::TAU, u[5] * std::f64::consts::TAU);
            let q = DQuat::from_xyzw(r1 * t1.sin(), r1 * t1.cos(), r2 * t2.sin(), r2 * t2.cos()).normalize();
            Isometry3::new(q, at)
        }
    }
}

/// The sensor of sample `s` with appearance `a`: the rig's, with the sample's noise seed and
/// the exposure, read noise, blur and tone curve drawn.
pub fn sample_sensor(base: &SensorModel, s: &StageSample, a: &Randomised) -> SensorModel {
    SensorModel {
        seed: s.noise_seed,
        exposure: base.exposure * a.exposure_scale.unwrap_or(1.0),
        read_noise: a.read_noise.unwrap_or(base.read_noise),
        blur_sigma: a.blur_sigma.unwrap_or(base.blur_sigma),
        gamma: a.gamma.unwrap_or(base.gamma),
        ..*base
    }
}
