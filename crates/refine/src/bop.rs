//! Reading BOP test scenes (<https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md>):
//! `DIR/{split}/{scene:06}/{rgb/*.png, scene_camera.json, scene_gt.json, scene_gt_info.json}`
//! and `DIR/models/{obj_%06d.ply, models_info.json}`. Writing BOP lives in
//! `photopose_dataset::bop`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use photopose_render::Camera;
use photopose_render::pose::Isometry3;
use serde_json::Value;

use crate::RefineError;

/// Largest difference of an entry of a ground-truth rotation from the nearest rotation
/// (by SVD) that is accepted (and re-orthonormalised).
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-3;

/// One annotated object instance.
#[derive(Debug, Clone)]
pub struct BopGt {
    /// BOP object id.
    pub obj_id: u32,
    /// Ground-truth pose.
    pub cam_from_model: Isometry3,
    /// Visible fraction of the object (from `scene_gt_info.json`), when given.
    pub visib_fract: Option<f64>,
}

/// One image of a scene.
#[derive(Debug, Clone)]
pub struct BopImage {
    /// BOP image id.
    pub im_id: u32,
    /// The colour image.
    pub rgb: PathBuf,
    /// `cam_K`, row-major.
    pub cam_k: [f64; 9],
    /// Annotated instances, in file order.
    pub gt: Vec<BopGt>,
}

impl BopImage {
    /// The pinhole camera of this image for an image of `width` x `height` px.
    pub fn camera(&self, width: u32, height: u32) -> Result<Camera, RefineError> {
        let k = self.cam_k;
        Camera::pinhole(width, height, k[0], k[4], k[2], k[5])
            .map_err(|e| RefineError::invalid(format!("image {}: cam_K", self.im_id), e.to_string()))
    }
}

/// A scene: its images in id order.
#[derive(Debug, Clone)]
pub struct BopScene {
    /// The scene folder.
    pub dir: PathBuf,
    /// Images in id order.
    pub images: Vec<BopImage>,
    /// Instances left out because their ground-truth rotation is further than the
    /// tolerance from a rotation: each message names the file and field.
    pub refused: Vec<String>,
}

/// What `models_info.json` says of one object.
#[derive(Debug, Clone, Copy)]
pub struct BopModelInfo {
    /// Diameter, mm.
    pub diameter: f64,
    /// Whether the object has listed (discrete or continuous) symmetries.
    pub symmetric: bool,
}

fn bop_err(path: &Path, message: impl Into<String>) -> RefineError {
    RefineError::Bop { path: path.to_path_buf(), message: message.into() }
}

fn read_json(path: &Path) -> Result<Value, RefineError> {
    let text = std::fs::read_to_string(path).map_err(|e| bop_err(path, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| bop_err(path, format!("not JSON: {e}")))
}

fn numbers<const N: usize>(path: &Path, field: &str, v: Option<&Value>) -> Result<[f64; N], RefineError> {
    let arr = v.and_then(Value::as_array).ok_or_else(|| bop_err(path, format!("{field}: missing or not a list")))?;
    if arr.len() != N {
        return Err(bop_err(path, format!("{field}: {} numbers, expected {N}", arr.len())));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x
            .as_f64()
            .filter(|f| f.is_finite())
            .ok_or_else(|| bop_err(path, format!("{field}: not a finite number")))?;
    }
    Ok(out)
}

/// A rotation from BOP's row-major `cam_R_m2c`: within [`ORTHONORMAL_TOLERANCE`] of
/// the nearest rotation (by SVD) it is replaced by that rotation, beyond it refused.
pub fn rotation_from_bop(path: &Path, field: &str, r: &[f64; 9], tolerance: f64) -> Result<glam::DQuat, RefineError> {
    let m = nalgebra::Matrix3::from_row_slice(r);
    if m.determinant() <= 0.0 {
        return Err(bop_err(path, format!("{field}: determinant {:.4} is not +1", m.determinant())));
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.expect("computed"), svd.v_t.expect("computed"));
    let near = u * vt;
    let e = (m - near).abs().max();
    if !(e <= tolerance) {
        return Err(bop_err(
            path,
            format!("{field}: an entry differs from the nearest rotation by {e:.1e} (more than {tolerance:.0e})"),
        ));
    }
    if e > 1e-9 {
        tracing::debug!("{}: {field} re-orthonormalised (off by {e:.1e})", path.display());
    }
    let cols = DMat3::from_cols_array(&[
        near[(0, 0)],
        near[(1, 0)],
        near[(2, 0)],
        near[(0, 1)],
        near[(1, 1)],
        near[(2, 1)],
        near[(0, 2)],
        near[(1, 2)],
        near[(2, 2)],
    ]);
    photopose_render::pose::quat_from_matrix(cols).map_err(|e| bop_err(path, format!("{field}: {e}")))
}

/// Read scene `scene` of `split` (for example "test") under the BOP dataset root `root`.
/// Ground-truth rotations within `rotation_tolerance` (per entry) of a rotation are
/// re-orthonormalised; instances beyond it are left out and listed in
/// [`BopScene::refused`]. Any other bad value is an error naming the file and field.
pub fn read_scene(root: &Path, split: &str, scene: u32, rotation_tolerance: f64) -> Result<BopScene, RefineError> {
    let dir = root.join(split).join(format!("{scene:06}"));
    if !dir.is_dir() {
        return Err(bop_err(&dir, "no such scene folder"));
    }
    let gt_path = dir.join("scene_gt.json");
    let cam_path = dir.join("scene_camera.json");
    let info_path = dir.join("scene_gt_info.json");
    let gt = read_json(&gt_path)?;
    let cams = read_json(&cam_path)?;
    let info = if info_path.is_file() { Some(read_json(&info_path)?) } else { None };
    let gt = gt.as_object().ok_or_else(|| bop_err(&gt_path, "not an object of image ids"))?;
    let mut images = Vec::with_capacity(gt.len());
    let mut refused = Vec::new();
    for (key, list) in gt {
        let im_id: u32 = key.parse().map_err(|_| bop_err(&gt_path, format!("image id `{key}` is not a number")))?;
        let cam = cams.get(key).ok_or_else(|| bop_err(&cam_path, format!("no entry for image {key}")))?;
        let cam_k = numbers::<9>(&cam_path, &format!("\"{key}\".cam_K"), cam.get("cam_K"))?;
        let list = list.as_array().ok_or_else(|| bop_err(&gt_path, format!("\"{key}\": not a list")))?;
        let infos = info.as_ref().and_then(|i| i.get(key)).and_then(Value::as_array);
        let mut inst = Vec::with_capacity(list.len());
        for (k, g) in list.iter().enumerate() {
            let field = |f: &str| format!("\"{key}\"[{k}].{f}");
            let r = numbers::<9>(&gt_path, &field("cam_R_m2c"), g.get("cam_R_m2c"))?;
            let t = numbers::<3>(&gt_path, &field("cam_t_m2c"), g.get("cam_t_m2c"))?;
            let obj_id = g
                .get("obj_id")
                .and_then(Value::as_u64)
                .and_then(|v| u32::try_from(v).ok())
                .ok_or_else(|| bop_err(&gt_path, format!("{}: not an object id", field("obj_id"))))?;
            let q = match rotation_from_bop(&gt_path, &field("cam_R_m2c"), &r, rotation_tolerance) {
                Ok(q) => q,
                Err(e) => {
                    tracing::warn!("{e}: instance left out");
                    refused.push(e.to_string());
                    continue;
                }
            };
            let visib_fract = infos.and_then(|l| l.get(k)).and_then(|i| i.get("visib_fract")).and_then(Value::as_f64);
            inst.push(BopGt { obj_id, cam_from_model: Isometry3::new(q, DVec3::from_array(t)), visib_fract });
        }
        let rgb_dir = dir.join("rgb");
        let rgb = ["png", "jpg", "tif"]
            .iter()
            .map(|ext| rgb_dir.join(format!("{im_id:06}.{ext}")))
            .find(|p| p.is_file())
            .ok_or_else(|| bop_err(&rgb_dir, format!("no image {im_id:06}.png/.jpg/.tif")))?;
        images.push(BopImage { im_id, rgb, cam_k, gt: inst });
    }
    images.sort_by_key(|i| i.im_id);
    Ok(BopScene { dir, images, refused })
}

/// `models/models_info.json` under `root`: per object id, diameter and symmetry.
pub fn read_models_info(root: &Path) -> Result<BTreeMap<u32, BopModelInfo>, RefineError> {
    let path = root.join("models").join("models_info.json");
    let v = read_json(&path)?;
    let obj = v.as_object().ok_or_else(|| bop_err(&path, "not an object of object ids"))?;
    let mut out = BTreeMap::new();
    for (key, m) in obj {
        let id: u32 = key.parse().map_err(|_| bop_err(&path, format!("object id `{key}` is not a number")))?;
        let diameter = m
            .get("diameter")
            .and_then(Value::as_f64)
            .filter(|d| *d > 0.0 && d.is_finite())
            .ok_or_else(|| bop_err(&path, format!("\"{key}\".diameter: missing or not a positive number")))?;
        let symmetric = m.get("symmetries_discrete").is_some() || m.get("symmetries_continuous").is_some();
        out.insert(id, BopModelInfo { diameter, symmetric });
    }
    Ok(out)
}

/// Path of object `obj_id`'s mesh under `root`.
pub fn model_path(root: &Path, obj_id: u32) -> PathBuf {
    root.join("models").join(format!("obj_{obj_id:06}.ply"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_rotations_are_repaired_and_far_ones_refused_by_field() {
        let c = 0.3f64.cos();
        let s = 0.3f64.sin();
        let mut r = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0];
        r[0] += 2e-4;
        let q = rotation_from_bop(Path::new("g.json"), "x", &r, ORTHONORMAL_TOLERANCE).unwrap();
        assert!((q.to_axis_angle().1 - 0.3).abs() < 1e-3);
        r[0] += 0.01;
        let e = rotation_from_bop(Path::new("g.json"), "\"3\"[0].cam_R_m2c", &r, ORTHONORMAL_TOLERANCE)
            .unwrap_err()
            .to_string();
        assert!(e.contains("g.json") && e.contains("cam_R_m2c"), "{e}");
    }
}
