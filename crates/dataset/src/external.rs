//! Images of rig samples from another renderer (Blender Cycles, `scripts/cycles-render`):
//! a scene description per sample with everything in the camera's OpenCV frame, and the
//! import that passes the other renderer's linear-light pinhole view through the rig's lens
//! and sensor into a copy of the dataset, so that every evaluation runs on it unchanged.
//!
//! The other renderer draws a pinhole view with square pixels and the principal point at
//! its centre ([`ViewCamera`]), wide enough for the lens's whole field; the import resamples
//! it through the calibration's distortion, then applies blur, vignetting, exposure, noise,
//! gain and encoding as the rasteriser's post pass does (the noise is a different draw).

use std::path::{Path, PathBuf};

use glam::DVec2;
use image::{DynamicImage, ImageBuffer};
use photopose_render::Camera;
use photopose_render::gpu::{Light, MaterialDesc};
use photopose_render::mesh::{LoadOptions, load_mesh};
use photopose_render::pose::Isometry3;
use photopose_render::sensor::SensorModel;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::DatasetError;
use crate::scene::{sample_lights, sample_sensor};
use crate::store::{Label, Manifest, Store, finalise, sample_stem, sha256_hex, write_atomic};

/// Format tag of a scene description.
pub const SCENE_FORMAT: &str = "photopose-scene/1";

/// The pinhole view another renderer draws: square pixels, principal point at the centre
/// (`cx = (width - 1) / 2`, `cy = (height - 1) / 2` in OpenCV pixel coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewCamera {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Focal length, px (both axes).
    pub f_px: f64,
}

impl ViewCamera {
    /// The view covering `camera`'s undistorted field (plus 2 px) at its larger focal
    /// length; refused beyond the image limits (`MAX_IMAGE_SIDE`, `MAX_IMAGE_PIXELS`).
    pub fn for_camera(camera: &Camera) -> Result<Self, DatasetError> {
        let (lo, hi) = camera.undistorted_bounds()?;
        let f = camera.fx.max(camera.fy);
        let side = |a: f64, b: f64| 2 * ((a.abs().max(b.abs()) * f).ceil() as u64 + 2);
        let (w, h) = (side(lo.x, hi.x), side(lo.y, hi.y));
        let refuse = |e: photopose_io::limits::Exceeded| DatasetError::Config {
            path: PathBuf::from("camera"),
            message: format!("the lens's field needs a {w} x {h} pinhole view: {e}"),
        };
        photopose_io::check_limit("view.width", w.max(h), "MAX_IMAGE_SIDE").map_err(refuse)?;
        photopose_io::check_limit("view.width x view.height", w * h, "MAX_IMAGE_PIXELS").map_err(refuse)?;
        Ok(Self { width: w as u32, height: h as u32, f_px: f })
    }

    /// View pixel (OpenCV coordinates) of the normalised undistorted point `n`.
    pub fn pixel(&self, n: DVec2) -> DVec2 {
        DVec2::new(
            self.f_px * n.x + 0.5 * (f64::from(self.width) - 1.0),
            self.f_px * n.y + 0.5 * (f64::from(self.height) - 1.0),
        )
    }
}

/// A surface's parameters (the metallic-roughness model the rasteriser shades).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurfaceDesc {
    /// Linear RGB base colour.
    pub base_color: [f32; 3],
    /// 0 dielectric, 1 metal.
    pub metallic: f32,
    /// Perceptual roughness (GGX alpha is its square).
    pub roughness: f32,
}

impl From<&MaterialDesc> for SurfaceDesc {
    fn from(m: &MaterialDesc) -> Self {
        Self { base_color: m.base_color, metallic: m.metallic, roughness: m.roughness }
    }
}

/// A mesh placed in the camera frame.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BodyDesc {
    /// STL file (mm, model frame), relative to the description.
    pub mesh: String,
    /// Camera from model.
    pub cam_from_model: Isometry3,
    /// Its surface.
    pub surface: SurfaceDesc,
}

/// A light in the camera frame, in the rasteriser's radiometric units (a point light of
/// intensity I gives irradiance I / d^2 at d mm; a Lambertian surface of albedo a under
/// irradiance E has radiance a E / pi).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LightDesc {
    /// Isotropic point light.
    Point {
        /// Position, mm.
        position_mm: [f64; 3],
        /// Radiant intensity, linear RGB.
        intensity: [f32; 3],
    },
    /// Light from far away.
    Directional {
        /// Direction the light travels.
        direction: [f64; 3],
        /// Irradiance on a surface facing it, linear RGB.
        irradiance: [f32; 3],
    },
}

/// One sample as another renderer needs it: everything in the camera's OpenCV frame
/// (x right, y down, z forward), mm.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneDescription {
    /// [`SCENE_FORMAT`].
    pub format: String,
    /// Sample id.
    pub id: u64,
    /// The view to render (linear light, no tone mapping), named `{id:06}.exr`.
    pub view: ViewCamera,
    /// The part.
    pub part: BodyDesc,
    /// The stage disc.
    pub stage: BodyDesc,
    /// The lights.
    pub lights: Vec<LightDesc>,
    /// Uniform ambient radiance reaching every surface (not seen by the camera).
    pub ambient: [f32; 3],
    /// Radiance of the background the camera sees.
    pub background: [f32; 3],
}

fn config(path: &Path, message: impl Into<String>) -> DatasetError {
    DatasetError::Config { path: path.to_path_buf(), message: message.into() }
}

fn io(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io { path: path.to_path_buf(), message: e.to_string() }
}

fn camera_of(store: &Store, m: &Manifest) -> Result<Camera, DatasetError> {
    m.camera.clone().into_camera().map_err(|e| config(&store.manifest_path(), format!("camera: {e}")))
}

/// Write a description of every sample of the dataset at `data` into `out`
/// (`scene_ID.json`, and the meshes under `meshes/`). Refuses samples whose background is
/// a photograph and rigs with defocus, which the import does not reproduce.
pub fn describe(data: &Store, out: &Path) -> Result<usize, DatasetError> {
    let m = data.manifest()?;
    let labels = data.labels()?;
    let camera = camera_of(data, &m)?;
    let view = ViewCamera::for_camera(&camera)?;
    let rig = &m.rig;
    if rig.sensor.f_number > 0.0 {
        return Err(config(&data.manifest_path(), "rig.sensor.f_number: defocus is not described for other renderers"));
    }
    let meshes = out.join("meshes");
    std::fs::create_dir_all(&meshes).map_err(|e| io(&meshes, e))?;
    for a in &m.artefacts {
        let src = data.dir.join(&a.file);
        let (mesh, _) = load_mesh(&src, &LoadOptions::default())?;
        write_atomic(&meshes.join(format!("{}.stl", a.info.name)), &crate::artefacts::stl_bytes(&mesh))?;
    }
    let rs = &rig.rotation_stage;
    let disc = crate::artefacts::stage_disc(rs.disc_radius_mm, rs.disc_height_mm);
    write_atomic(&meshes.join("stage_disc.stl"), &crate::artefacts::stl_bytes(&disc))?;
    // One averaged surface per set of maps the rig draws from (`randomised.part_texture`).
    let seeds = match rig.randomise.texture_seeds(rig.texture.seed) {
        s if s.is_empty() => vec![rig.texture.seed],
        s => s,
    };
    let surfaces = seeds.iter().map(|&seed| part_surface(data, rig, seed)).collect::<Result<Vec<_>, _>>()?;
    for l in &labels {
        let label_path = data.label_path(l.id);
        let a = &l.randomised;
        if a.calibration_offset.is_some() {
            return Err(config(&label_path, "randomised.calibration_offset: calibration jitter is not described"));
        }
        if a.background_texture.is_some() {
            return Err(config(&label_path, "randomised.background_texture: procedural backgrounds are not described"));
        }
        if a.background_image.is_some() || rig.background.image.is_some() {
            return Err(config(
                &label_path,
                "randomised.background_image: photographs as backgrounds are not described",
            ));
        }
        if !a.clutter.is_empty() {
            return Err(config(&label_path, "randomised.clutter: distractors and occluders are not described"));
        }
        let k = a.part_texture.unwrap_or(0) as usize;
        let Some(&ti64) = surfaces.get(k) else {
            return Err(config(
                &label_path,
                format!("randomised.part_texture: {k}, but the rig draws from {} sets of maps", surfaces.len()),
            ));
        };
        let cam_from_world = rig.cam_from_world(l.stage.travel_mm);
        let world_from_stage =
            Isometry3::from_rotation(glam::DQuat::from_rotation_z(l.stage.stage_angle_deg.to_radians()));
        let lights = sample_lights(rig, &cam_from_world, &l.stage, a)
            .into_iter()
            .filter_map(|light| match light {
                Light::Point { position, intensity } => Some(LightDesc::Point {
                    position_mm: cam_from_world.transform_point(position).to_array(),
                    intensity,
                }),
                Light::Directional { direction, irradiance } => Some(LightDesc::Directional {
                    direction: (cam_from_world.rotation * direction).normalize().to_array(),
                    irradiance,
                }),
                Light::Spot { .. } => None,
            })
            .collect();
        let d = SceneDescription {
            format: SCENE_FORMAT.into(),
            id: l.id,
            view,
            part: BodyDesc {
                mesh: format!("meshes/{}.stl", l.artefact),
                cam_from_model: l.cam_from_model,
                surface: SurfaceDesc { roughness: ti64.roughness * a.part_roughness_scale.unwrap_or(1.0), ..ti64 },
            },
            stage: BodyDesc {
                mesh: "meshes/stage_disc.stl".into(),
                cam_from_model: cam_from_world * world_from_stage,
                surface: SurfaceDesc {
                    base_color: a.stage_color.unwrap_or(rs.disc_color),
                    metallic: 0.0,
                    roughness: 0.7,
                },
            },
            lights,
            ambient: a.ambient.unwrap_or(rig.lights.ambient),
            background: a.background_color.unwrap_or(rig.background.color),
        };
        let path = out.join(format!("scene_{}.json", sample_stem(l.id)));
        write_atomic(&path, &serde_json::to_vec_pretty(&d).expect("serialisable"))?;
    }
    Ok(labels.len())
}

/// The part's surface as one material: the rig's surface maps (PBF maps with `seed`)
/// averaged (albedo and roughness over every texel of every skin), or plain Ti-64 without
/// maps.
fn part_surface(data: &Store, rig: &crate::rig::Rig, seed: u64) -> Result<SurfaceDesc, DatasetError> {
    let plain = match crate::scene::rig_maps_seeded(rig, &data.dir, seed)? {
        Some(sets) => crate::scene::plain_metal(&sets),
        None => MaterialDesc::ti64(),
    };
    Ok(SurfaceDesc::from(&plain))
}

/// A linear-light RGB image.
struct Radiance {
    width: u32,
    height: u32,
    data: Vec<[f32; 3]>,
}

impl Radiance {
    fn read_exr(path: &Path, want: &ViewCamera) -> Result<Self, DatasetError> {
        use exr::prelude::*;
        let meta = MetaData::read_from_file(path, false).map_err(|e| io(path, format!("not an OpenEXR file: {e}")))?;
        let size = meta.headers.first().map(|h| h.layer_size).ok_or_else(|| io(path, "no layer"))?;
        if size.0 != want.width as usize || size.1 != want.height as usize {
            return Err(config(
                path,
                format!(
                    "the render is {} x {}; the description's view is {} x {}",
                    size.0, size.1, want.width, want.height
                ),
            ));
        }
        let img = read_first_rgba_layer_from_file(
            path,
            |res, _| (res.0, vec![[0.0f32; 3]; res.0 * res.1]),
            |(w, px): &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
                px[pos.1 * *w + pos.0] = [r, g, b];
            },
        )
        .map_err(|e| io(path, e))?;
        let (_, data) = img.layer_data.channel_data.pixels;
        if data.iter().flatten().any(|v| !v.is_finite()) {
            return Err(config(path, "the render holds NaN or infinite values"));
        }
        Ok(Self { width: want.width, height: want.height, data })
    }

    /// Bilinear sample at OpenCV pixel coordinates (0 outside).
    fn sample(&self, p: DVec2) -> [f32; 3] {
        let (x0, y0) = (p.x.floor(), p.y.floor());
        let (fx, fy) = ((p.x - x0) as f32, (p.y - y0) as f32);
        let mut out = [0.0; 3];
        for (dx, dy, w) in
            [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
        {
            let (x, y) = (x0 as i64 + dx, y0 as i64 + dy);
            if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
                continue;
            }
            let v = self.data[(y as usize) * self.width as usize + x as usize];
            for c in 0..3 {
                out[c] += w * v[c];
            }
        }
        out
    }
}

/// Separable Gaussian blur of `img` (`width` wide) with standard deviation `sigma` px.
fn blur(img: &mut [[f32; 3]], width: usize, sigma: f32) {
    if sigma <= 0.0 {
        return;
    }
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r).map(|i| (-0.5 * (i * i) as f32 / (sigma * sigma)).exp()).collect();
    let height = img.len() / width;
    for horizontal in [true, false] {
        let src = img.to_vec();
        let (n, len) = if horizontal { (height, width) } else { (width, height) };
        for line in 0..n {
            for i in 0..len {
                let (mut acc, mut wsum) = ([0.0f32; 3], 0.0f32);
                for (j, w) in k.iter().enumerate() {
                    let t = (i as i64 + j as i64 - r).clamp(0, len as i64 - 1) as usize;
                    let v = if horizontal { src[line * width + t] } else { src[t * width + line] };
                    for c in 0..3 {
                        acc[c] += w * v[c];
                    }
                    wsum += w;
                }
                let o = if horizontal { line * width + i } else { i * width + line };
                img[o] = acc.map(|a| a / wsum);
            }
        }
    }
}

/// The photograph the rig's lens and sensor make of `view` (the other renderer's pinhole
/// radiance): PNG bytes.
fn develop(view: &Radiance, vc: &ViewCamera, camera: &Camera, sensor: &SensorModel, noise_seed: u64) -> Vec<u8> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let norm = camera.undistort_image();
    let mut rad: Vec<[f32; 3]> = norm.iter().map(|n| n.map_or([0.0; 3], |n| view.sample(vc.pixel(n)))).collect();
    blur(&mut rad, w, sensor.blur_sigma);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(noise_seed);
    let max_dn = sensor.max_dn() as f32;
    let mut values = Vec::with_capacity(w * h * 3);
    for (i, mut r) in rad.into_iter().enumerate() {
        let Some(n) = norm[i] else {
            values.extend([0.0f32; 3]);
            continue;
        };
        let c2 = (1.0 / (1.0 + n.length_squared())) as f32;
        let v = 1.0 + (c2 * c2 - 1.0) * sensor.vignetting;
        r = r.map(|c| c * v);
        if sensor.grey {
            r = [0.2126 * r[0] + 0.7152 * r[1] + 0.0722 * r[2]; 3];
        }
        let mut e = r.map(|c| c.max(0.0) * sensor.full_well / sensor.exposure);
        if sensor.noise {
            let g: f32 = StandardNormal.sample(&mut rng);
            for (c, ec) in e.iter_mut().enumerate() {
                let g = if sensor.grey || c == 0 { g } else { StandardNormal.sample(&mut rng) };
                *ec += (*ec + sensor.read_noise * sensor.read_noise).sqrt() * g;
            }
        }
        for ec in e {
            let mut dn = (ec / sensor.full_well * sensor.gain).clamp(0.0, 1.0);
            if sensor.srgb {
                dn = photopose_texture::maps::linear_to_srgb(dn);
            }
            values.push((dn * max_dn).round());
        }
    }
    let (w, h) = (camera.width, camera.height);
    // `values` holds three channels per pixel (equal when grey), already quantised.
    let size = "values hold width x height pixels";
    let img = match (sensor.bit_depth == 16, sensor.grey) {
        (true, false) => DynamicImage::ImageRgb16(
            ImageBuffer::from_raw(w, h, values.iter().map(|v| *v as u16).collect()).expect(size),
        ),
        (true, true) => DynamicImage::ImageLuma16(
            ImageBuffer::from_raw(w, h, values.iter().step_by(3).map(|v| *v as u16).collect()).expect(size),
        ),
        (false, false) => {
            DynamicImage::ImageRgb8(ImageBuffer::from_raw(w, h, values.iter().map(|v| *v as u8).collect()).expect(size))
        }
        (false, true) => DynamicImage::ImageLuma8(
            ImageBuffer::from_raw(w, h, values.iter().step_by(3).map(|v| *v as u8).collect()).expect(size),
        ),
    };
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).expect("PNG encoding into memory");
    bytes
}

/// Copy the files of `from` into `to` (recursively), leaving out the top-level folders
/// `skip`.
fn copy_tree(from: &Path, to: &Path, skip: &[&str]) -> Result<(), DatasetError> {
    std::fs::create_dir_all(to).map_err(|e| io(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| io(from, e))? {
        let entry = entry.map_err(|e| io(from, e))?;
        let name = entry.file_name();
        if skip.iter().any(|s| name == *s) {
            continue;
        }
        let (src, dst) = (entry.path(), to.join(&name));
        let kind = entry.file_type().map_err(|e| io(&src, e))?;
        if kind.is_dir() {
            copy_tree(&src, &dst, &[])?;
        } else if kind.is_file() {
            let bytes = std::fs::read(&src).map_err(|e| io(&src, e))?;
            write_atomic(&dst, &bytes)?;
        }
    }
    Ok(())
}

/// Build the dataset `out`: a copy of `data` whose images are the renders in `renders`
/// (`ID.exr`, linear light, each sample's [`ViewCamera`]) passed through the rig's lens and
/// sensor. Labels, masks and depth are kept (the geometry is the same). Every sample must
/// have its render; a rerun continues where it stopped. Returns the samples written.
pub fn import_renders(data: &Store, renders: &Path, out: &Path) -> Result<usize, DatasetError> {
    let m = data.manifest()?;
    let labels: Vec<Label> = data.labels()?;
    let camera = camera_of(data, &m)?;
    let view = ViewCamera::for_camera(&camera)?;
    let missing: Vec<String> = labels
        .iter()
        .map(|l| renders.join(format!("{}.exr", sample_stem(l.id))))
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    if let Some(first) = missing.first() {
        return Err(config(
            renders,
            format!("{} of {} renders are missing, first {first}", missing.len(), labels.len()),
        ));
    }
    let target = Store::new(out);
    if !target.manifest_path().is_file() {
        copy_tree(&data.dir, out, &["images", "labels", "labels.jsonl", "split.json", "manifest.json"])?;
        target.write_manifest(&Manifest { complete: false, ..m.clone() })?;
    }
    target.clean_temporaries();
    std::fs::create_dir_all(out.join("images")).map_err(|e| io(out, e))?;
    std::fs::create_dir_all(out.join("labels")).map_err(|e| io(out, e))?;
    for l in &labels {
        if target.label(l.id)?.is_some() {
            continue;
        }
        let exr = renders.join(format!("{}.exr", sample_stem(l.id)));
        let radiance = Radiance::read_exr(&exr, &view)?;
        let sensor = sample_sensor(&m.rig.sensor, &l.stage, &l.randomised);
        let png = develop(&radiance, &view, &camera, &sensor, u64::from(l.stage.noise_seed) ^ l.id);
        write_atomic(&out.join(&l.image), &png)?;
        let label = Label { image_sha256: sha256_hex(&png), ..l.clone() };
        write_atomic(&target.label_path(l.id), &serde_json::to_vec_pretty(&label).expect("serialisable"))?;
    }
    finalise(&target)?;
    Ok(labels.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_view_covers_the_lens_field_with_a_centred_principal_point() {
        let cam = Camera::new(
            640,
            480,
            500.0,
            500.0,
            330.0,
            236.0,
            photopose_render::camera::Distortion::brown_conrady(-0.3, 0.1, 0.0, 0.0, 0.0),
        )
        .unwrap();
        let v = ViewCamera::for_camera(&cam).unwrap();
        for (x, y) in [(0.0, 0.0), (639.0, 479.0), (0.0, 479.0), (639.0, 0.0), (320.0, 0.0)] {
            let p = v.pixel(cam.undistort(DVec2::new(x, y)).unwrap());
            assert!(p.x >= 0.0 && p.y >= 0.0 && p.x <= f64::from(v.width) - 1.0 && p.y <= f64::from(v.height) - 1.0);
        }
        // The principal point maps to the view's centre.
        let c = v.pixel(cam.undistort(DVec2::new(330.0, 236.0)).unwrap());
        assert!((c - DVec2::new(f64::from(v.width - 1) / 2.0, f64::from(v.height - 1) / 2.0)).length() < 1e-6);
    }

    #[test]
    fn blur_keeps_the_mean_and_spreads_a_point() {
        let mut img = vec![[0.0f32; 3]; 15 * 15];
        img[7 * 15 + 7] = [1.0, 2.0, 3.0];
        blur(&mut img, 15, 1.0);
        let sum: f32 = img.iter().map(|p| p[1]).sum();
        assert!((sum - 2.0).abs() < 1e-4, "{sum}");
        assert!(img[7 * 15 + 8][1] > 0.1 && img[7 * 15 + 7][1] < 1.0);
    }
}
