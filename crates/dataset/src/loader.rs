//! Feeding a network: images decoded once, resized (antialiased) to the network's input,
//! cached in memory as bytes, with normalised labels; and an on-the-fly source that renders
//! fresh samples while a network trains (feature `gpu`).
//!
//! Tensors here are plain `f32` buffers, channel-major (C x H x W), values in [0, 1], so this
//! crate needs no libtorch; `photopose-net` wraps them.

use std::path::Path;

use photopose_render::Camera;
use rayon::prelude::*;

use crate::DatasetError;
use crate::store::{Label, Manifest, Split, Store};

/// The network's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct InputSpec {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// 1 (grey) or 3 (RGB).
    pub channels: u32,
}

impl InputSpec {
    /// Values per image.
    pub fn len(&self) -> usize {
        (self.width * self.height * self.channels) as usize
    }
    /// Whether the spec is empty (never, for a valid spec).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Resize an image to the input (Catmull-Rom, which low-passes when shrinking) and lay it
/// out as C x H x W bytes.
pub fn to_input_bytes(img: &image::DynamicImage, spec: &InputSpec) -> Vec<u8> {
    let resized = img.resize_exact(spec.width, spec.height, image::imageops::FilterType::CatmullRom);
    let (w, h) = (spec.width as usize, spec.height as usize);
    if spec.channels == 1 {
        resized.to_luma8().into_raw()
    } else {
        let rgb = resized.to_rgb8();
        let mut out = vec![0u8; 3 * w * h];
        for (i, p) in rgb.pixels().enumerate() {
            for c in 0..3 {
                out[c * w * h + i] = p[c];
            }
        }
        out
    }
}

/// A dataset in memory at the network's input size.
pub struct CachedDataset {
    /// The manifest.
    pub manifest: Manifest,
    /// The input layout.
    pub spec: InputSpec,
    /// The camera of the resized images (intrinsics scaled with the resize).
    pub camera: Camera,
    /// Labels, in id order.
    pub labels: Vec<Label>,
    /// Crop mode: the configuration, the photographs' camera and each sample's crop.
    pub crops: Option<Crops>,
    images: Vec<Vec<u8>>,
}

/// The crops a [`CachedDataset`] holds instead of whole images.
pub struct Crops {
    /// How they were made.
    pub config: crate::crop::CropConfig,
    /// The camera of the photographs (the dataset's, at its image size).
    pub camera: Camera,
    /// Each sample's crop, in label order (its training jitter drawn from its id).
    pub boxes: Vec<crate::crop::CropBox>,
}

impl CachedDataset {
    /// Decode and resize every image of a complete dataset once (in parallel).
    pub fn load(dir: &Path, spec: InputSpec) -> Result<Self, DatasetError> {
        Self::load_with(dir, spec, None)
    }

    /// [`Self::load`], or with `crop` each sample's training crop (the truth's, jittered
    /// from its id) at the input size instead of the whole image.
    pub fn load_with(dir: &Path, spec: InputSpec, crop: Option<crate::crop::CropConfig>) -> Result<Self, DatasetError> {
        Self::open(dir, spec, crop, true)
    }

    /// The manifest and labels of a complete dataset without its images (each
    /// [`Self::image_bytes`] is empty), for a predictor that reads the photographs itself
    /// (a crop network).
    pub fn labels_only(dir: &Path, spec: InputSpec) -> Result<Self, DatasetError> {
        Self::open(dir, spec, None, false)
    }

    fn open(
        dir: &Path,
        spec: InputSpec,
        crop: Option<crate::crop::CropConfig>,
        with_images: bool,
    ) -> Result<Self, DatasetError> {
        if let Some(c) = &crop {
            c.validate()
                .map_err(|e| DatasetError::Config { path: dir.to_path_buf(), message: format!("crop: {e}") })?;
            if spec.width != spec.height {
                let message = format!("crop input {}x{}: crops are square", spec.width, spec.height);
                return Err(DatasetError::Config { path: dir.to_path_buf(), message });
            }
        }
        if spec.channels != 1 && spec.channels != 3 || spec.width == 0 || spec.height == 0 {
            return Err(DatasetError::Config {
                path: dir.to_path_buf(),
                message: format!("input {}x{}x{}: channels must be 1 or 3", spec.width, spec.height, spec.channels),
            });
        }
        let store = Store::new(dir);
        let manifest = store.manifest()?;
        if !manifest.complete {
            return Err(DatasetError::Config {
                path: store.manifest_path(),
                message: "the dataset is not complete".into(),
            });
        }
        let labels = store.labels()?;
        let full = manifest
            .camera
            .clone()
            .into_camera()
            .map_err(|e| DatasetError::Config { path: store.manifest_path(), message: e.to_string() })?;
        let crops = match crop {
            None => None,
            Some(config) => {
                let boxes = labels
                    .iter()
                    .map(|l| {
                        crate::crop::CropBox::jittered(&full, &l.cam_from_model, &config, l.id).ok_or_else(|| {
                            let message = format!("sample {}: the part's origin does not project into the image", l.id);
                            DatasetError::Config { path: dir.join("labels.jsonl"), message }
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                Some(Crops { config, camera: full, boxes })
            }
        };
        let images = labels[..if with_images { labels.len() } else { 0 }]
            .par_iter()
            .enumerate()
            .map(|(i, l)| {
                let p = dir.join(&l.image);
                let img = image::open(&p).map_err(|e| DatasetError::Io { path: p.clone(), message: e.to_string() })?;
                if crops.is_some() && (img.width(), img.height()) != (full.width, full.height) {
                    let message = format!(
                        "{}x{} px; the manifest's camera is {}x{}",
                        img.width(),
                        img.height(),
                        full.width,
                        full.height
                    );
                    return Err(DatasetError::Config { path: p, message });
                }
                Ok(match &crops {
                    Some(c) => c.boxes[i].input_bytes(&img, &spec),
                    None => to_input_bytes(&img, &spec),
                })
            })
            .collect::<Result<Vec<_>, DatasetError>>()?;
        let camera = full
            .scaled(spec.width, spec.height)
            .map_err(|e| DatasetError::Config { path: store.manifest_path(), message: e.to_string() })?;
        Ok(Self { manifest, spec, camera, labels, crops, images })
    }

    /// The three crop-relative translation targets of sample `i` (crop mode only).
    pub fn crop_targets(&self, i: usize) -> Option<[f64; 3]> {
        let c = self.crops.as_ref()?;
        c.boxes[i].targets(&c.camera, &self.labels[i].cam_from_model, &c.config)
    }

    /// Indices (into [`Self::labels`]) of a split.
    pub fn split(&self, split: Split) -> Vec<usize> {
        (0..self.labels.len()).filter(|&i| self.labels[i].split == split).collect()
    }

    /// Image `i` as C x H x W floats in [0, 1] appended to `out` (nothing if loaded
    /// [`Self::labels_only`]).
    pub fn image_into(&self, i: usize, out: &mut Vec<f32>) {
        out.extend(self.image_bytes(i).iter().map(|&b| b as f32 / 255.0));
    }

    /// Image `i` as cached bytes (empty if loaded [`Self::labels_only`]).
    pub fn image_bytes(&self, i: usize) -> &[u8] {
        self.images.get(i).map_or(&[], Vec::as_slice)
    }

    /// Normalised label of sample `i`.
    pub fn target(&self, i: usize) -> [f32; 6] {
        self.labels[i].normalised.map(|v| v as f32)
    }

    /// Mean normalised label of a split (the "predict the mean" baseline).
    pub fn mean_target(&self, idx: &[usize]) -> [f64; 6] {
        let mut m = [0.0; 6];
        for &i in idx {
            for (k, v) in self.labels[i].normalised.iter().enumerate() {
                m[k] += v / idx.len() as f64;
            }
        }
        m
    }
}

/// Renders fresh labelled samples on demand (ids from `start` upwards under `seed`), for
/// training on data never seen twice.
#[cfg(feature = "gpu")]
pub struct OnTheFly {
    rr: crate::scene::RigRenderer,
    rig: crate::rig::Rig,
    normalisation: crate::sample::Normalisation,
    seed: u64,
    next: u64,
    parts: usize,
    spec: InputSpec,
}

#[cfg(feature = "gpu")]
impl OnTheFly {
    /// A source for `parts` on `rig`, normalised like `normalisation` (use the training
    /// dataset's, so the targets mean the same).
    pub fn new(
        rig: &crate::rig::Rig,
        camera: Camera,
        parts: &[photopose_render::mesh::Mesh],
        rig_dir: &Path,
        normalisation: crate::sample::Normalisation,
        seed: u64,
        start: u64,
        spec: InputSpec,
    ) -> Result<Self, DatasetError> {
        let rr = crate::scene::RigRenderer::new(rig, camera, parts, rig_dir, false)?;
        Ok(Self { rr, rig: rig.clone(), normalisation, seed, next: start, parts: parts.len(), spec })
    }

    /// The next sample: (C x H x W bytes, normalised six values, cam_from_model).
    pub fn next_sample(&mut self) -> Result<(Vec<u8>, [f32; 6], photopose_render::pose::Isometry3), DatasetError> {
        let id = self.next;
        self.next += 1;
        let s = crate::sample::draw(&self.rig, self.seed, id);
        let a = self.rr.appearance(self.seed, id);
        let (frame, poses) = self.rr.render((id % self.parts as u64) as usize, &s, &a)?;
        let six = crate::sample::SixDof::from_pose(&poses.cam_from_model, self.rig.cam_from_world_rotation());
        let t = self.normalisation.apply(&six).map(|v| v as f32);
        Ok((to_input_bytes(&frame.color, &self.spec), t, poses.cam_from_model))
    }
}
