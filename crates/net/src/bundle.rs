//! The self-describing model bundle: a folder with `weights.safetensors` and `bundle.json`
//! (model config, label normalisation, camera at the input size, the rig's camera
//! orientation, the dataset's hash, the training config and how far it got).

use photopose_io::Invalid;
use std::path::Path;

use glam::DQuat;
use photopose_dataset::sample::{Normalisation, SixDof};
use photopose_dataset::store::write_atomic;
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
