//! Export to the BOP format (<https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md>):
//!
//! ```text
//! OUT/camera.json                      cx, cy, fx, fy, width, height, depth_scale
//! OUT/models/models_info.json          per obj_id: diameter, min_x.., size_x.. (mm), symmetries
//! OUT/models/obj_000001.ply            the meshes in mm (binary PLY: vertices, normals, faces)
//! OUT/{train,val}/SCENE/scene_camera.json   per image: cam_K, depth_scale
//! OUT/{train,val}/SCENE/scene_gt.json       per image: [{cam_R_m2c, cam_t_m2c, obj_id}]
//! OUT/{train,val}/SCENE/scene_gt_info.json  per image: [{bbox_obj, bbox_visib, px_count_*, visib_fract}]
//! OUT/{train,val}/SCENE/rgb/IMID.png, depth/IMID.png, mask/IMID_000000.png, mask_visib/IMID_000000.png
//! ```
//! One scene per artefact (scene id = obj id), image ids as in the dataset. Depth is BOP's
//! 16-bit PNG at `depth_scale` mm per unit. BOP cameras are pinhole: a distorting camera's
//! coefficients do not fit `cam_K`, so the export refuses a distorted dataset unless told
//! to record K only (`allow_distortion`).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};

use crate::DatasetError;
use crate::store::{Split, Store, write_atomic};

/// Options of the export.
#[derive(Debug, Clone, Copy)]
pub struct BopOptions {
    /// mm per depth unit in the 16-bit depth PNGs (BOP's usual 0.1).
    pub depth_scale: f64,
    /// Export a distorting camera's K alone (the images stay distorted).
    pub allow_distortion: bool,
}

impl Default for BopOptions {
    fn default() -> Self {
        Self { depth_scale: 0.1, allow_distortion: false }
    }
}

fn jwrite(path: &Path, v: &Value) -> Result<(), DatasetError> {
    write_atomic(path, &serde_json::to_vec_pretty(v).expect("serialisable"))
}

fn ply_bytes(mesh: &photopose_render::mesh::Mesh) -> Vec<u8> {
    let mut m = mesh.clone();
    if m.normals.is_none() {
        m.compute_normals(30.0);
    }
    let normals = m.normals.clone().unwrap_or_default();
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment photopose export, mm\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        m.positions.len(),
        m.triangles.len()
    )
    .into_bytes();
    for (p, n) in m.positions.iter().zip(normals.iter().chain(std::iter::repeat(&glam::Vec3::Z))) {
        for v in [p.x, p.y, p.z, n.x, n.y, n.z] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for t in &m.triangles {
        out.push(3);
        for i in t {
            out.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    out
}

/// Export a complete dataset to `out`.
pub fn export_bop(store: &Store, out: &Path, opts: &BopOptions) -> Result<u64, DatasetError> {
    let m = store.manifest()?;
    if !m.complete {
        return Err(DatasetError::Config {
            path: store.manifest_path(),
            message: "the dataset is not complete yet".into(),
        });
    }
    photopose_io::atomic::remove_temporaries(out, true); // left by an interrupted export
    let cam = m.camera.clone();
    if cam.distortion.iter().any(|&d| d != 0.0) && !opts.allow_distortion {
        return Err(DatasetError::Config {
            path: store.manifest_path(),
            message: "the camera distorts; BOP's cam_K cannot hold that (pass --allow-distortion to export K alone)"
                .into(),
        });
    }
    let k = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0];
    jwrite(
        &out.join("camera.json"),
        &json!({"cx": cam.cx, "cy": cam.cy, "fx": cam.fx, "fy": cam.fy, "width": cam.width, "height": cam.height,
                "depth_scale": opts.depth_scale}),
    )?;
    let mut info = BTreeMap::new();
    for (i, a) in m.artefacts.iter().enumerate() {
        let path = store.dir.join(&a.file);
        let (mesh, _) = photopose_render::mesh::load_mesh(&path, &Default::default())?;
        let p = mesh.properties();
        write_atomic(&out.join(format!("models/obj_{:06}.ply", i + 1)), &ply_bytes(&mesh))?;
        let mut e = json!({"diameter": p.diameter, "min_x": p.bbox_min[0], "min_y": p.bbox_min[1], "min_z": p.bbox_min[2],
            "size_x": p.size[0], "size_y": p.size[1], "size_z": p.size[2]});
        if !a.info.symmetries_discrete.is_empty() {
            e["symmetries_discrete"] = json!(a.info.symmetries_discrete);
        }
        info.insert((i + 1).to_string(), e);
    }
    jwrite(&out.join("models/models_info.json"), &json!(info))?;
    let labels = store.labels()?;
    // scene (split, obj) -> im_id -> entries
    type Scene = (BTreeMap<String, Value>, BTreeMap<String, Value>, BTreeMap<String, Value>);
    let mut scenes: BTreeMap<(String, usize), Scene> = BTreeMap::new();
    for l in &labels {
        let (ai, _) = m.locate(l.id);
        let split = match l.split {
            Split::Train => "train",
            Split::Val => "val",
        };
        let dir = out.join(split).join(format!("{:06}", ai + 1));
        let im = format!("{:06}", l.id);
        // Copy a PNG only if it is what generation wrote: the image by its hash, masks by
        // decoding (a truncated file must not reach the export).
        let copy = |from: &str, to: &str, sha256: Option<&str>| -> Result<(), DatasetError> {
            let src = store.dir.join(from);
            let bad = |message: String| DatasetError::Io { path: src.clone(), message };
            let bytes = std::fs::read(&src).map_err(|e| bad(e.to_string()))?;
            match sha256 {
                Some(h) if crate::store::sha256_hex(&bytes) != h => {
                    return Err(bad("differs from the hash in its label (truncated or changed since generation; \
                                    run `photopose dataset verify`)"
                        .into()));
                }
                Some(_) => {}
                None => {
                    image::load_from_memory(&bytes).map_err(|e| bad(format!("does not decode: {e}")))?;
                }
            }
            write_atomic(&dir.join(to), &bytes)
        };
        copy(&l.image, &format!("rgb/{im}.png"), Some(&l.image_sha256))?;
        if let Some(d) = &l.depth {
            let (w, h, z) = photopose_render::output::read_depth_exr(&store.dir.join(d))
                .map_err(|e| DatasetError::Io { path: e.path, message: e.message })?;
            photopose_render::output::write_depth_png_bop(
                &dir.join(format!("depth/{im}.png")),
                w,
                h,
                &z,
                opts.depth_scale,
            )
            .map_err(|e| DatasetError::Io { path: e.path, message: e.message })?;
        }
        if let Some(f) = &l.mask {
            copy(f, &format!("mask/{im}_000000.png"), None)?;
        }
        if let Some(f) = &l.mask_visib {
            copy(f, &format!("mask_visib/{im}_000000.png"), None)?;
        }
        let s = scenes.entry((split.to_string(), ai + 1)).or_default();
        s.0.insert(l.id.to_string(), json!({"cam_K": k, "depth_scale": opts.depth_scale}));
        let r = l.cam_from_model.rotation_row_major();
        let t = l.cam_from_model.translation;
        s.1.insert(l.id.to_string(), json!([{"cam_R_m2c": r, "cam_t_m2c": [t.x, t.y, t.z], "obj_id": ai + 1}]));
        s.2.insert(
            l.id.to_string(),
            json!([{"bbox_obj": l.bbox_obj, "bbox_visib": l.bbox_visib, "px_count_all": l.px_count_all,
                    "px_count_valid": l.px_count_visib, "px_count_visib": l.px_count_visib, "visib_fract": l.visib_fract}]),
        );
    }
    for ((split, obj), (cams, gt, gt_info)) in &scenes {
        let dir = out.join(split).join(format!("{obj:06}"));
        jwrite(&dir.join("scene_camera.json"), &json!(cams))?;
        jwrite(&dir.join("scene_gt.json"), &json!(gt))?;
        jwrite(&dir.join("scene_gt_info.json"), &json!(gt_info))?;
    }
    Ok(labels.len() as u64)
}
