//! The self-describing model bundle: a folder with `weights.safetensors` and `bundle.json`
//! (model config, label normalisation, camera at the input size, the rig's camera
//! orientation, the dataset's hash, the training config and how far it got).

use photopose_io::Invalid;
use std::path::Path;

use glam::DQuat;
use photopose_dataset::crop::{CropBox, CropConfig};
use photopose_dataset::sample::{Normalisation, SixDof};
use photopose_dataset::store::write_atomic;
use photopose_render::Camera;
use photopose_render::camera::CameraFile;
use photopose_render::pose::{rotation_from_6d, rotation_to_6d};
use serde::{Deserialize, Serialize};
use tch::{Tensor, nn};

use crate::NetError;
use crate::config::TrainConfig;
use crate::model::{Head, ModelConfig};

/// Format tag of `bundle.json`.
pub const FORMAT: &str = "photopose-model/1";

/// `bundle.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BundleMeta {
    /// [`FORMAT`].
    pub format: String,
    /// photopose version that wrote it.
    pub photopose_version: String,
    /// The network.
    pub model: ModelConfig,
    /// Normalisation of the six values.
    pub normalisation: Normalisation,
    /// The rig's fixed cam_from_world rotation (x, y, z, w), which turns stage-frame angles
    /// into cam_from_model.
    pub cam_from_world_rotation: [f64; 4],
    /// The camera at the network's input size.
    pub camera: CameraFile,
    /// SHA-256 of the training dataset's manifest.
    pub dataset_sha256: String,
    /// Artefacts the network knows (names, in label order).
    pub artefacts: Vec<String>,
    /// Their meshes, copied into the bundle (paths relative to it), for overlays and ADD.
    pub artefact_files: Vec<String>,
    /// How it was trained.
    pub train: TrainConfig,
    /// Epoch of these weights (1-based).
    pub epoch: usize,
    /// Validation loss at that epoch.
    pub val_loss: f64,
    /// A crop network's default [`crate::PredictorOptions::rotation_shift`] (`train
    /// --rotation-shift`); absent: the centred crop's rotation alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_shift: Option<f64>,
    /// A crop network's default [`crate::PredictorOptions::recrop`] (`train --recrop`);
    /// absent: one crop, the locator's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recrop: Option<u32>,
}

/// The most [`crate::PredictorOptions::recrop`] allows.
pub const MAX_RECROP: u32 = 3;

/// Why a network of `model` cannot read the photograph again around its own estimate `n`
/// times (`Err`), if it cannot: it must be a crop network, `n` at most [`MAX_RECROP`].
pub fn check_recrop(model: &ModelConfig, n: u32) -> Result<(), String> {
    if n > MAX_RECROP {
        return Err(format!("recrop: at most {MAX_RECROP}, got {n}"));
    }
    if model.crop.is_none() && n > 0 {
        return Err("recrop: a whole-image network has no crop to move".into());
    }
    Ok(())
}

/// Why a crop network of `model` cannot read its rotation over crops shifted by `d` of
/// their side (`Err`), if it cannot: `d` must be in (0, 0.25], the network a crop network
/// with the 6D head (averaged normalised Euler angles would straddle the yaw's wrap).
pub fn check_rotation_shift(model: &ModelConfig, d: f64) -> Result<(), String> {
    if !(d > 0.0 && d <= 0.25) {
        return Err(format!("rotation_shift: in (0, 0.25], got {d}"));
    }
    if model.crop.is_none() {
        return Err("rotation_shift: a whole-image network has no crop to shift".into());
    }
    if model.head != crate::model::Head::SixD {
        return Err("rotation_shift: needs the 6D rotation head".into());
    }
    Ok(())
}

/// Record how predictions read the crop network in the bundle at `dir` by default: its
/// rotation shift and its recrops where given ([`BundleMeta::rotation_shift`],
/// [`BundleMeta::recrop`], checked as [`BundleMeta::validate`] checks a loaded bundle;
/// `bundle.json` rewritten atomically).
pub fn set_read_defaults(dir: &Path, rotation_shift: Option<f64>, recrop: Option<u32>) -> Result<(), NetError> {
    let mut meta = BundleMeta::load(dir)?;
    let p = dir.join("bundle.json");
    meta.rotation_shift = rotation_shift.or(meta.rotation_shift);
    meta.recrop = recrop.or(meta.recrop);
    meta.validate().map_err(|e| NetError::file(&p, e.to_string()))?;
    write_atomic(&p, &serde_json::to_vec_pretty(&meta).expect("serialisable"))
        .map_err(|e| NetError::file(&p, e.to_string()))
}

impl BundleMeta {
    /// The rig's camera rotation.
    pub fn cam_rotation(&self) -> DQuat {
        let [x, y, z, w] = self.cam_from_world_rotation;
        DQuat::from_xyzw(x, y, z, w)
    }
    /// Read a bundle's metadata.
    pub fn load(dir: &Path) -> Result<Self, NetError> {
        let p = dir.join("bundle.json");
        let text = photopose_io::bounded::read_text(&p).map_err(|e| NetError::file(&p, e.to_string()))?;
        let m: BundleMeta = serde_json::from_str(&text)
            .map_err(|e| NetError::file(&p, format!("not a photopose model bundle: {e}")))?;
        if m.format != FORMAT {
            return Err(NetError::file(&p, format!("format `{}`, expected `{FORMAT}`", m.format)));
        }
        m.validate().map_err(|e| NetError::file(&p, e.to_string()))?;
        Ok(m)
    }

    /// Check every field a prediction depends on (names the field).
    pub fn validate(&self) -> Result<(), Invalid> {
        self.model.validate().map_err(|e| e.within("model"))?;
        if self.artefacts.is_empty() || self.artefact_files.len() != self.artefacts.len() {
            let message = format!(
                "`artefact_files` lists {} files for {} `artefacts` (one each, at least one)",
                self.artefact_files.len(),
                self.artefacts.len()
            );
            return Err(Invalid::new("artefact_files", message));
        }
        for (i, f) in self.artefact_files.iter().enumerate() {
            photopose_io::paths::join_inside(Path::new(""), f)
                .map_err(|e| Invalid::new(format!("artefact_files[{i}]"), format!("`artefact_files[{i}]`: {e}")))?;
        }
        let n = &self.normalisation;
        for k in 0..6 {
            if !(n.min[k].is_finite() && n.max[k].is_finite() && n.max[k] > n.min[k]) {
                let message = format!(
                    "`normalisation`: {} maps [{}, {}]; min must be below max, both finite",
                    SixDof::NAMES[k],
                    n.min[k],
                    n.max[k]
                );
                return Err(Invalid::new(format!("normalisation.{}", SixDof::NAMES[k]), message));
            }
        }
        let q = self.cam_from_world_rotation;
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !((norm - 1.0).abs() < 1e-6) {
            let message = format!("`cam_from_world_rotation` {q:?} is not a unit quaternion (norm {norm})");
            return Err(Invalid::new("cam_from_world_rotation", message));
        }
        self.camera.clone().into_camera().map_err(|e| Invalid::new("camera", format!("`camera`: {e}")))?;
        if let Some(d) = self.rotation_shift {
            check_rotation_shift(&self.model, d).map_err(|e| Invalid::new("rotation_shift", format!("`{e}`")))?;
        }
        if let Some(n) = self.recrop {
            check_recrop(&self.model, n).map_err(|e| Invalid::new("recrop", format!("`{e}`")))?;
        }
        Ok(())
    }
}

/// The regression target of a label for a head.
pub fn target(head: Head, normalised: &[f64; 6], six: &SixDof) -> Vec<f32> {
    match head {
        Head::Euler => normalised.iter().map(|&v| v as f32).collect(),
        Head::SixD => {
            let rel = photopose_render::pose::EulerAngles::from_degrees(six.pitch, six.roll, six.yaw).to_quat();
            let r6 = rotation_to_6d(rel);
            normalised[..3].iter().map(|&v| v as f32).chain(r6.iter().map(|&v| v as f32)).collect()
        }
    }
}

/// The six values a network output row means.
pub fn decode(head: Head, out: &[f32], norm: &Normalisation) -> SixDof {
    match head {
        Head::Euler => norm.invert(&std::array::from_fn(|k| out[k] as f64)),
        Head::SixD => {
            let t = norm.invert(&[out[0] as f64, out[1] as f64, out[2] as f64, 0.0, 0.0, 0.0]);
            let r6: [f64; 6] = std::array::from_fn(|k| out[3 + k] as f64);
            let q = rotation_from_6d(&r6).unwrap_or(DQuat::IDENTITY);
            let [pitch, roll, yaw] = photopose_render::pose::EulerAngles::from_quat(q).to_degrees();
            SixDof { pitch, roll, yaw, ..t }
        }
    }
}

/// The six values a crop network's output row means: the rotation as [`decode`] reads it,
/// the translation from the three crop-relative outputs in `crop` of a photograph taken
/// through `camera` (see [`photopose_dataset::crop`]).
pub fn decode_in_crop(
    head: Head,
    out: &[f32],
    norm: &Normalisation,
    crop: &CropBox,
    camera: &Camera,
    cfg: &CropConfig,
) -> SixDof {
    let six = decode(head, out, norm);
    let o = [out[0] as f64, out[1] as f64, out[2] as f64];
    // Off the lens's invertible region: the pinhole reading of the same offsets.
    let t = crop.translation(camera, o, cfg).unwrap_or_else(|| {
        let pin = Camera { distortion: Default::default(), ..*camera };
        crop.translation(&pin, o, cfg).unwrap_or(glam::DVec3::new(0.0, 0.0, crop.z))
    });
    SixDof { x: t.x, y: t.y, z: t.z, ..six }
}

/// Write every variable of `vs` to a safetensors file, in standard (NCHW) layout whatever
/// the layout the variables have in memory.
pub fn save_weights(vs: &nn::VarStore, path: &Path) -> Result<(), NetError> {
    let named: Vec<(String, Tensor)> = vs.variables().into_iter().map(|(k, v)| (k, v.contiguous())).collect();
    Tensor::write_safetensors(&named, path)?;
    Ok(())
}

/// [`save_weights`] through a temporary sibling and a rename.
pub(crate) fn save_weights_atomic(vs: &nn::VarStore, path: &Path) -> Result<(), NetError> {
    photopose_io::atomic::write_with(path, |tmp| save_weights(vs, tmp)).map_err(|e| NetError::file(path, e.to_string()))
}

/// Write a bundle of `vs` at `dir` (weights first, then the metadata, each atomically).
pub fn save_bundle(vs: &nn::VarStore, meta: &BundleMeta, dir: &Path) -> Result<(), NetError> {
    save_weights_atomic(vs, &dir.join("weights.safetensors"))?;
    write_atomic(&dir.join("bundle.json"), &serde_json::to_vec_pretty(meta).expect("serialisable"))
        .map_err(|e| NetError::file(dir, e.to_string()))
}

/// Folder of a crop bundle that holds its locator (a whole-image bundle).
pub const LOCATOR_DIR: &str = "locator";

/// Copy the whole-image bundle `locator` into the crop bundle `dir` (as `dir/locator/`,
/// its weights and meshes first and its `bundle.json` last, each atomically), after checking
/// that it is a whole-image bundle of the same camera.
pub fn attach_locator(dir: &Path, locator: &Path) -> Result<(), NetError> {
    let meta = BundleMeta::load(dir)?;
    let loc = BundleMeta::load(locator)?;
    check_locator(&meta, &loc).map_err(|e| NetError::file(locator.join("bundle.json"), e))?;
    let to = dir.join(LOCATOR_DIR);
    let mut files: Vec<&str> = vec!["weights.safetensors"];
    files.extend(loc.artefact_files.iter().map(String::as_str));
    files.push("bundle.json");
    for f in files {
        let src = photopose_io::paths::join_inside(locator, f).map_err(|e| NetError::file(locator, e.to_string()))?;
        let bytes = std::fs::read(&src).map_err(|e| NetError::file(&src, e.to_string()))?;
        let dst = photopose_io::paths::join_inside(&to, f).map_err(|e| NetError::file(&to, e.to_string()))?;
        write_atomic(&dst, &bytes).map_err(|e| NetError::file(&dst, e.to_string()))?;
    }
    Ok(())
}

/// Why `loc` cannot locate parts for the crop network `meta` (`Err`), if it cannot: it must
/// be a whole-image network of the same camera (see [`check_locator_for`]).
pub fn check_locator(meta: &BundleMeta, loc: &BundleMeta) -> Result<(), String> {
    if meta.model.crop.is_none() {
        return Err("a locator belongs to a crop network; this bundle sees whole images".into());
    }
    check_locator_for(&meta.camera, loc)
}

/// Why `loc` cannot locate parts in images of `camera` (`Err`), if it cannot: it must be a
/// whole-image network of the same camera (intrinsics relative to the image size and the
/// lens, see [`same_geometry`]).
pub fn check_locator_for(camera: &CameraFile, loc: &BundleMeta) -> Result<(), String> {
    if loc.model.crop.is_some() {
        return Err("the locator must be a whole-image network, not another crop network".into());
    }
    if !same_geometry(camera, &loc.camera) {
        return Err("the locator was trained for another camera".into());
    }
    Ok(())
}

/// The crop configuration of a crop network to train on the dataset `data_dir` behind
/// `locator`, after checking that the locator fits the dataset's camera: `extent_mm` if
/// given, else `configured`'s, else 2.2 times the farthest vertex of the dataset's
/// artefacts from their origin ([`photopose_dataset::crop::extent_for`]); the jitter of
/// `configured` or the default. A bad extent is [`NetError::Invalid`] on `extent_mm`.
pub fn crop_config_for(
    data_dir: &Path,
    locator: &Path,
    extent_mm: Option<f64>,
    configured: Option<CropConfig>,
) -> Result<CropConfig, NetError> {
    let loc = BundleMeta::load(locator)?;
    let manifest = photopose_dataset::store::Store::new(data_dir).manifest()?;
    let camera = manifest.camera.clone().into_camera().map_err(photopose_dataset::DatasetError::from)?;
    check_locator_for(&CameraFile::from(&camera), &loc).map_err(|e| NetError::file(locator.join("bundle.json"), e))?;
    let extent = match (extent_mm, configured) {
        (Some(e), _) => e,
        (None, Some(c)) => c.extent_mm,
        (None, None) => {
            let meshes = manifest
                .artefacts
                .iter()
                .map(|a| photopose_render::mesh::load_mesh(&data_dir.join(&a.file), &Default::default()).map(|m| m.0))
                .collect::<Result<Vec<_>, _>>()
                .map_err(photopose_dataset::DatasetError::from)?;
            photopose_dataset::crop::extent_for(&meshes.iter().collect::<Vec<_>>())
        }
    };
    let c = CropConfig { extent_mm: extent, ..configured.unwrap_or(CropConfig::new(extent)) };
    c.validate()?;
    Ok(c)
}

/// Whether two cameras are one camera at two image sizes: intrinsics relative to the image
/// size and the lens agree within 1e-6.
pub fn same_geometry(a: &CameraFile, b: &CameraFile) -> bool {
    let rel = |c: &CameraFile| {
        let (w, h) = (c.width as f64, c.height as f64);
        [c.fx / w, c.fy / h, (c.cx + 0.5) / w, (c.cy + 0.5) / h]
    };
    let (x, y) = (rel(a), rel(b));
    a.model == b.model
        && a.distortion.len() == b.distortion.len()
        && a.distortion.iter().zip(&b.distortion).all(|(p, q)| (p - q).abs() <= 1e-9)
        && x.iter().zip(&y).all(|(p, q)| (p - q).abs() <= 1e-6)
}
