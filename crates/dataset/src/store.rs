//! A dataset on disk: its layout, manifest, labels, finalisation and verification.
//!
//! ```text
//! D/manifest.json          rig, camera, artefacts with hashes, seed, counts, normalisation, version
//! D/artefacts/NAME.stl     the meshes the images show (hashed in the manifest)
//! D/images/000123.png      colour (8 or 16 bit, grey or RGB, as the rig's sensor says)
//! D/depth/000123.exr       optional: depth in mm (f32)
//! D/mask/000123.png        optional: full silhouette; mask_visib/ the visible part (BOP's)
//! D/labels/000123.json     one label per sample, written last: a sample is complete iff it exists
//! D/labels.jsonl           all labels in id order, written when every sample is complete
//! D/split.json             {"train": [ids], "val": [ids]}: 90/10 per artefact, seeded
//! ```
//! Every file is written under a temporary name and renamed into place.

use std::path::{Path, PathBuf};

use photopose_render::camera::CameraFile;
use photopose_render::pose::Isometry3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::DatasetError;
use crate::artefacts::ArtefactInfo;
use crate::rig::Rig;
use crate::sample::{Normalisation, SixDof, StageSample};

/// Format tag of `manifest.json`.
pub const FORMAT: &str = "photopose-dataset/1";

/// One artefact of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArtefactEntry {
    /// Its metadata (name, description, symmetries).
    pub info: ArtefactInfo,
    /// The mesh, relative to the dataset folder.
    pub file: String,
    /// SHA-256 of the mesh file.
    pub sha256: String,
    /// BOP diameter, mm.
    pub diameter_mm: f64,
    /// Its resting poses on the stage (labels refer to them by index).
    pub resting: Vec<crate::resting::RestingPose>,
}

/// What each sample writes besides colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outputs {
    /// Depth EXR in mm.
    pub depth: bool,
    /// Full and visible masks.
    pub masks: bool,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// photopose version that wrote it.
    pub photopose_version: String,
    /// The rig, resolved.
    pub rig: Rig,
    /// The camera the images were rendered with (scaled to the image size).
    pub camera: CameraFile,
    /// The artefacts, in id order.
    pub artefacts: Vec<ArtefactEntry>,
    /// Seed of the sampler.
    pub seed: u64,
    /// Samples per artefact.
    pub count_per_artefact: u64,
    /// Percentage of each artefact's samples in the validation split.
    pub val_percent: u32,
    /// Extra outputs.
    pub outputs: Outputs,
    /// Normalisation of the six values (from the rig's ranges).
    pub normalisation: Normalisation,
    /// True once every sample is written and labels.jsonl / split.json exist.
    pub complete: bool,
}

impl Manifest {
    /// Total samples (the manifest's count is checked against the limit when it is read).
    pub fn total(&self) -> u64 {
        self.count_per_artefact.saturating_mul(self.artefacts.len() as u64)
    }
    /// Check what reading cannot: the sample count within [`photopose_io::limits::MAX_SAMPLES`],
    /// at least one artefact, every artefact file inside the dataset, a percentage.
    fn validate(&self) -> Result<(), String> {
        if self.artefacts.is_empty() {
            return Err("`artefacts` is empty: the manifest lists no artefact".into());
        }
        let total = self.count_per_artefact as u128 * self.artefacts.len() as u128;
        photopose_io::check_limit("`count_per_artefact` x artefacts", total, "MAX_SAMPLES")
            .map_err(|e| e.to_string())?;
        if self.count_per_artefact == 0 {
            return Err("`count_per_artefact` is 0".into());
        }
        if self.val_percent > 100 {
            return Err(format!("`val_percent` = {}: give 0 to 100", self.val_percent));
        }
        for (i, a) in self.artefacts.iter().enumerate() {
            photopose_io::paths::join_inside(Path::new(""), &a.file)
                .map_err(|e| format!("`artefacts[{i}].file`: {e}"))?;
        }
        Ok(())
    }
}

impl Label {
    /// Refuse a label whose files (image, depth, masks) are not relative paths inside the
    /// dataset, naming the field.
    fn check_paths(&self) -> Result<(), String> {
        let fields = [
            ("image", Some(&self.image)),
            ("depth", self.depth.as_ref()),
            ("mask", self.mask.as_ref()),
            ("mask_visib", self.mask_visib.as_ref()),
        ];
        for (name, v) in fields {
            if let Some(v) = v {
                photopose_io::paths::join_inside(Path::new(""), v).map_err(|e| format!("`{name}`: {e}"))?;
            }
        }
        Ok(())
    }
}

impl Manifest {
    /// (artefact index, index within the artefact) of a sample id.
    pub fn locate(&self, id: u64) -> (usize, u64) {
        ((id / self.count_per_artefact) as usize, id % self.count_per_artefact)
    }
    /// The settings that must agree for a run to resume this dataset.
    pub fn same_job(&self, other: &Manifest) -> bool {
        let strip = |m: &Manifest| Manifest { complete: false, photopose_version: String::new(), ..m.clone() };
        strip(self) == strip(other)
    }
}

/// Which split a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training.
    Train,
    /// Validation.
    Val,
}

/// One sample's label (`labels/ID.json`, one line of `labels.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Label {
    /// Sample id.
    pub id: u64,
    /// Artefact name.
    pub artefact: String,
    /// Split.
    pub split: Split,
    /// Colour image, relative to the dataset.
    pub image: String,
    /// SHA-256 of the image file.
    pub image_sha256: String,
    /// Depth EXR, if written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<String>,
    /// Full-silhouette mask, if written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
    /// Visible mask, if written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask_visib: Option<String>,
    /// The pose: model mm to the OpenCV camera frame (BOP's cam_R_m2c, cam_t_m2c).
    pub cam_from_model: Isometry3,
    /// The paper's six values (mm, degrees; see [`SixDof`]).
    pub six: SixDof,
    /// The six values normalised to [0, 1] by the manifest's normalisation.
    pub normalised: [f64; 6],
    /// The stage settings that produced it.
    pub stage: StageSample,
    /// Index of the resting pose (into the manifest's artefact entry).
    pub rest: usize,
    /// Box of the projected model, [x, y, w, h] px (may extend past the image).
    pub bbox_obj: [i64; 4],
    /// Box of the visible pixels, [x, y, w, h] px ([-1, -1, 0, 0] if none).
    pub bbox_visib: [i64; 4],
    /// Pixels of the full silhouette inside the image (datasets without masks: the visible
    /// pixels, since the stage is below the part).
    pub px_count_all: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// px_count_visib / px_count_all (0 if not in view).
    pub visib_fract: f64,
    /// The appearance drawn by the rig's `[randomise]` (absent without one).
    #[serde(default, skip_serializing_if = "crate::randomise::Randomised::is_empty")]
    pub randomised: crate::randomise::Randomised,
}

/// File names of a sample.
pub fn sample_stem(id: u64) -> String {
    format!("{id:06}")
}

/// Path helpers for a dataset folder.
#[derive(Debug, Clone)]
pub struct Store {
    /// The folder.
    pub dir: PathBuf,
}

fn io(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io { path: path.to_path_buf(), message: e.to_string() }
}

/// SHA-256 as lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Write bytes atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    photopose_texture::maps::write_bytes_atomic(path, bytes).map_err(|e| io(path, e.message))
}

impl Store {
    /// A dataset folder (not read yet).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }
    /// manifest.json.
    pub fn manifest_path(&self) -> PathBuf {
        self.dir.join("manifest.json")
    }
    /// labels/ID.json.
    pub fn label_path(&self, id: u64) -> PathBuf {
        self.dir.join("labels").join(format!("{}.json", sample_stem(id)))
    }
    /// Read the manifest.
    pub fn manifest(&self) -> Result<Manifest, DatasetError> {
        let p = self.manifest_path();
        let text = photopose_io::bounded::read_text(&p).map_err(|e| io(&p, e))?;
        let m: Manifest = serde_json::from_str(&text)
            .map_err(|e| DatasetError::Config { path: p.clone(), message: format!("not a photopose manifest: {e}") })?;
        if m.format != FORMAT {
            return Err(DatasetError::Config {
                path: p,
                message: format!("format `{}`, expected `{FORMAT}`", m.format),
            });
        }
        m.validate().map_err(|message| DatasetError::Config { path: p.clone(), message })?;
        Ok(m)
    }
    /// Write the manifest.
    pub fn write_manifest(&self, m: &Manifest) -> Result<(), DatasetError> {
        write_atomic(&self.manifest_path(), &serde_json::to_vec_pretty(m).expect("serialisable"))
    }
    /// A sample's label, if it is complete.
    pub fn label(&self, id: u64) -> Result<Option<Label>, DatasetError> {
        let p = self.label_path(id);
        match photopose_io::bounded::read_file(&p, photopose_io::limits::MAX_TEXT_BYTES) {
            Ok(b) => {
                let l: Label = serde_json::from_slice(&b)
                    .map_err(|e| DatasetError::Config { path: p.clone(), message: format!("bad label: {e}") })?;
                l.check_paths().map_err(|message| DatasetError::Config { path: p, message })?;
                Ok(Some(l))
            }
            Err(photopose_io::bounded::ReadError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io(&p, e)),
        }
    }
    /// All labels in id order (from labels.jsonl when complete, else the label files).
    pub fn labels(&self) -> Result<Vec<Label>, DatasetError> {
        let m = self.manifest()?;
        let jsonl = self.dir.join("labels.jsonl");
        if m.complete && jsonl.is_file() {
            let text = photopose_io::bounded::read_text(&jsonl).map_err(|e| io(&jsonl, e))?;
            let labels: Vec<Label> = text
                .lines()
                .enumerate()
                .map(|(i, line)| {
                    let bad = |message: String| DatasetError::Config {
                        path: jsonl.clone(),
                        message: format!("line {}: {message}", i + 1),
                    };
                    let l: Label = serde_json::from_str(line).map_err(|e| bad(e.to_string()))?;
                    l.check_paths().map_err(bad)?;
                    if l.id != i as u64 {
                        return Err(bad(format!("label of sample {} where sample {i} belongs", l.id)));
                    }
                    Ok(l)
                })
                .collect::<Result<_, _>>()?;
            if labels.len() as u64 != m.total() {
                return Err(DatasetError::Config {
                    path: jsonl,
                    message: format!("{} labels; the manifest promises {}", labels.len(), m.total()),
                });
            }
            return Ok(labels);
        }
        (0..m.total()).filter_map(|id| self.label(id).transpose()).collect()
    }
    /// Remove temporary files an interrupted run left behind.
    pub fn clean_temporaries(&self) {
        photopose_io::atomic::remove_temporaries(&self.dir, true);
    }
}

/// The validation ids: per artefact, the first `val_percent`% of a permutation seeded by the
/// dataset seed and the artefact index (an exact 90/10 split at the default).
pub fn val_ids(m: &Manifest) -> std::collections::BTreeSet<u64> {
    let mut out = std::collections::BTreeSet::new();
    for a in 0..m.artefacts.len() as u64 {
        let mut idx: Vec<u64> = (0..m.count_per_artefact).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(m.seed ^ (a + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        idx.shuffle(&mut rng);
        let n_val =
            ((m.count_per_artefact as f64 * m.val_percent as f64 / 100.0).round() as u64).min(m.count_per_artefact);
        out.extend(idx[..n_val as usize].iter().map(|i| a * m.count_per_artefact + i));
    }
    out
}

/// If every sample is complete: write labels.jsonl and split.json, mark the manifest
/// complete. Returns whether the dataset is complete.
pub fn finalise(store: &Store) -> Result<bool, DatasetError> {
    let mut m = store.manifest()?;
    let mut labels = Vec::with_capacity(m.total() as usize);
    for id in 0..m.total() {
        match store.label(id)? {
            Some(l) => labels.push(l),
            None => return Ok(false),
        }
    }
    let mut jsonl = Vec::new();
    for l in &labels {
        serde_json::to_writer(&mut jsonl, l).expect("serialisable");
        jsonl.push(b'\n');
    }
    write_atomic(&store.dir.join("labels.jsonl"), &jsonl)?;
    let (val, train): (Vec<&Label>, Vec<&Label>) = labels.iter().partition(|l| l.split == Split::Val);
    let split = serde_json::json!({
        "train": train.iter().map(|l| l.id).collect::<Vec<_>>(),
        "val": val.iter().map(|l| l.id).collect::<Vec<_>>(),
    });
    write_atomic(&store.dir.join("split.json"), &serde_json::to_vec(&split).expect("serialisable"))?;
    m.complete = true;
    store.write_manifest(&m)?;
    Ok(true)
}

/// Whether two JSON values are equal, numbers to 1e-9 (a pose read back from its rotation
/// matrix re-serialises with different last bits).
fn json_close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => match (x.as_f64(), y.as_f64()) {
            (Some(x), Some(y)) => (x - y).abs() <= 1e-9 * (1.0 + x.abs().max(y.abs())),
            _ => x == y,
        },
        (V::Array(x), V::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(x, y)| json_close(x, y)),
        (V::Object(x), V::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| json_close(v, w)))
        }
        _ => a == b,
    }
}

/// What `verify` found.
#[derive(Debug, Clone, Default, Serialize)]
pub struct VerifyReport {
    /// Samples the manifest promises.
    pub expected: u64,
    /// Samples with a label.
    pub complete: u64,
    /// Training / validation counts.
    pub train: u64,
    /// Validation count.
    pub val: u64,
    /// Everything wrong, one line each (empty: the dataset is sound).
    pub problems: Vec<String>,
}

/// Check counts, file hashes and label sanity of a dataset.
pub fn verify(store: &Store) -> Result<VerifyReport, DatasetError> {
    let m = store.manifest()?;
    let mut r = VerifyReport { expected: m.total(), ..Default::default() };
    if !m.complete {
        r.problems.push(
            "not finalised (`complete` is false in manifest.json): generation has not finished; rerun \
             `dataset generate` with the same settings to resume"
                .into(),
        );
    }
    // Label files beyond the manifest's samples: a manifest that does not describe the labels.
    if let Ok(rd) = std::fs::read_dir(store.dir.join("labels")) {
        let stray = rd
            .flatten()
            .filter_map(|e| {
                e.file_name().to_str().and_then(|n| n.strip_suffix(".json")).and_then(|n| n.parse::<u64>().ok())
            })
            .filter(|&id| id >= m.total())
            .count();
        if stray > 0 {
            r.problems.push(format!("labels/: {stray} label files for samples the manifest does not list"));
        }
    }
    let (cam_w, cam_h) = (m.camera.width, m.camera.height);
    let val = val_ids(&m);
    let rot = m.rig.cam_from_world_rotation();
    for a in &m.artefacts {
        let p = store.dir.join(&a.file);
        match std::fs::read(&p) {
            Ok(b) if sha256_hex(&b) == a.sha256 => {}
            Ok(_) => r.problems.push(format!("{}: hash differs from the manifest", a.file)),
            Err(e) => r.problems.push(format!("{}: {e}", a.file)),
        }
    }
    for id in 0..m.total() {
        let l = match store.label(id) {
            Ok(Some(l)) => l,
            Ok(None) => {
                r.problems.push(format!("sample {id}: missing (no label)"));
                continue;
            }
            Err(e) => {
                r.problems.push(e.to_string());
                continue;
            }
        };
        r.complete += 1;
        let mut bad = |what: String| r.problems.push(format!("sample {id}: {what}"));
        let (ai, _) = m.locate(id);
        if l.id != id || l.artefact != m.artefacts[ai].info.name {
            bad(format!("label says id {} artefact {}", l.id, l.artefact));
        }
        if (l.split == Split::Val) != val.contains(&id) {
            bad("split disagrees with the seeded split".into());
        }
        // Paths were checked to stay inside the dataset when the label was read.
        match std::fs::read(store.dir.join(&l.image)) {
            Ok(b) if sha256_hex(&b) == l.image_sha256 => match image::load_from_memory(&b) {
                Ok(img) if (img.width(), img.height()) == (cam_w, cam_h) => {}
                Ok(img) => {
                    bad(format!("{}: {}x{} image; the camera is {cam_w}x{cam_h}", l.image, img.width(), img.height()))
                }
                Err(e) => bad(format!("{}: does not decode: {e}", l.image)),
            },
            Ok(_) => bad(format!("{}: hash differs from the label", l.image)),
            Err(e) => bad(format!("{}: {e}", l.image)),
        }
        for f in [&l.mask, &l.mask_visib].into_iter().flatten() {
            match image::open(store.dir.join(f)) {
                Ok(img) if (img.width(), img.height()) == (cam_w, cam_h) => {}
                Ok(img) => bad(format!("{f}: {}x{} mask; the camera is {cam_w}x{cam_h}", img.width(), img.height())),
                Err(e) => bad(format!("{f}: {e}")),
            }
        }
        if let Some(f) = &l.depth
            && let Err(e) = exr::prelude::read_first_flat_layer_from_file(store.dir.join(f))
        {
            bad(format!("{f}: {e}"));
        }
        let r3 = l.cam_from_model.rotation;
        if (r3.length() - 1.0).abs() > 1e-6 || !(l.cam_from_model.translation.z > 0.0) {
            bad("pose is not a rotation with the part in front of the camera".into());
        }
        let six = SixDof::from_pose(&l.cam_from_model, rot);
        let d = six.to_array().iter().zip(l.six.to_array()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        if d > 1e-6 {
            bad(format!("six values disagree with the pose by {d}"));
        }
        let n = m.normalisation.apply(&l.six);
        if n.iter().zip(&l.normalised).any(|(a, b)| (a - b).abs() > 1e-9)
            || n.iter().any(|v| !(-0.01..=1.01).contains(v))
        {
            bad(format!("normalised values {:?} wrong or outside [0, 1]", l.normalised));
        }
        if !(0.0..=1.0).contains(&l.visib_fract) || l.px_count_visib > l.px_count_all {
            bad("visible fraction outside [0, 1]".into());
        }
        match l.split {
            Split::Train => r.train += 1,
            Split::Val => r.val += 1,
        }
    }
    if m.complete {
        match store.labels() {
            Ok(all) => {
                // labels.jsonl must say what the label files say.
                for l in &all {
                    if let Ok(Some(one)) = store.label(l.id)
                        && !json_close(
                            &serde_json::to_value(&one).unwrap_or_default(),
                            &serde_json::to_value(l).unwrap_or_default(),
                        )
                    {
                        r.problems.push(format!(
                            "labels.jsonl: sample {} differs from labels/{}.json",
                            l.id,
                            sample_stem(l.id)
                        ));
                    }
                }
            }
            Err(e) if !store.dir.join("labels.jsonl").is_file() => {
                r.problems.push(format!("manifest says complete but labels.jsonl is missing ({e})"))
            }
            Err(e) => r.problems.push(e.to_string()),
        }
    }
    Ok(r)
}
