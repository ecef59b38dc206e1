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

/// A centre line a training input can be mirrored about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mirror {
    /// Left-right: each row reversed.
    LeftRight,
    /// Upside down: the rows in reverse order.
    UpDown,
}

/// C x H x W input bytes mirrored in place about `axis`.
pub fn mirror_input(bytes: &mut [u8], spec: &InputSpec, axis: Mirror) {
    let (w, h) = (spec.width as usize, spec.height as usize);
    match axis {
        Mirror::LeftRight => bytes.chunks_exact_mut(w).for_each(<[u8]>::reverse),
        Mirror::UpDown => {
            for plane in bytes.chunks_exact_mut(w * h) {
                for j in 0..h / 2 {
                    let (top, bottom) = plane.split_at_mut((h - 1 - j) * w);
                    top[j * w..(j + 1) * w].swap_with_slice(&mut bottom[..w]);
                }
            }
        }
    }
}

/// The translation (camera frame, mm) that puts the model origin, at `t`'s depth, where the
/// input of `camera` mirrored about `axis` shows `t`'s projection: that pixel mirrored about
/// the image's centre line, through the lens. `None` where either leaves the lens's valid
/// region.
pub fn mirrored_translation(camera: &Camera, t: glam::DVec3, axis: Mirror) -> Option<glam::DVec3> {
    let p = camera.project(t).ok()?;
    let q = match axis {
        Mirror::LeftRight => glam::DVec2::new(camera.width as f64 - 1.0 - p.x, p.y),
        Mirror::UpDown => glam::DVec2::new(p.x, camera.height as f64 - 1.0 - p.y),
    };
    let n = camera.undistort(q).ok()?;
    Some(glam::DVec3::new(n.x * t.z, n.y * t.z, t.z))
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

    /// The three normalised translation targets of sample `i`'s input as it is stored
    /// (crop-relative in crop mode).
    pub fn translation_targets(&self, i: usize) -> [f64; 3] {
        let n = &self.labels[i].normalised;
        self.crop_targets(i).unwrap_or([n[0], n[1], n[2]])
    }

    /// The translation targets of sample `i`'s input mirrored about `axis`
    /// ([`mirror_input`]) when it has the targets `now` (its own, or those of the input
    /// already mirrored about the other axis): by [`mirrored_translation`], crop-relative
    /// by [`crate::crop::mirrored_targets`]. `None` where the mirrored origin leaves the
    /// lens's valid region.
    pub fn mirrored_translation_targets(&self, now: [f64; 3], axis: Mirror) -> Option<[f64; 3]> {
        if self.crops.is_some() {
            return Some(crate::crop::mirrored_targets(now, axis));
        }
        let norm = &self.manifest.normalisation;
        let six = norm.invert(&[now[0], now[1], now[2], 0.0, 0.0, 0.0]);
        let t = mirrored_translation(&self.camera, glam::DVec3::new(six.x, six.y, six.z), axis)?;
        let n = norm.apply(&crate::sample::SixDof { x: t.x, y: t.y, z: t.z, ..six });
        Some([n[0], n[1], n[2]])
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

#[cfg(test)]
pub(crate) mod tests {
    use glam::DVec3;
    use photopose_render::Distortion;

    use super::*;

    /// The brightness centroid (x, y in pixels) of a one-channel input `width` pixels wide.
    pub(crate) fn centroid(bytes: &[u8], width: usize) -> (f64, f64) {
        let (mut sum, mut mx, mut my) = (0.0, 0.0, 0.0);
        for (k, &v) in bytes.iter().enumerate() {
            sum += v as f64;
            mx += v as f64 * (k % width) as f64;
            my += v as f64 * (k / width) as f64;
        }
        (mx / sum, my / sum)
    }

    /// A bright square where a point projects, the photograph resized to the input and
    /// mirrored both ways: the square's centroid lies where the input's camera projects
    /// the mirrored translation, through a distorting lens with its principal point off
    /// the centre.
    #[test]
    fn a_mirrored_input_shows_the_point_where_its_mirrored_translation_projects() {
        let dist = Distortion::brown_conrady(-0.15, 0.04, 0.0008, -0.0004, 0.0);
        let cam = Camera::new(320, 240, 400.0, 402.0, 171.0, 112.0, dist).unwrap();
        // The square's centre is the pixel corner (250, 60); the point that projects there.
        let mut img = image::RgbImage::new(320, 240);
        for (x, y, px) in img.enumerate_pixels_mut() {
            if (247..253).contains(&x) && (57..63).contains(&y) {
                *px = image::Rgb([255, 255, 255]);
            }
        }
        let n = cam.undistort(glam::DVec2::new(249.5, 59.5)).unwrap();
        let t = DVec3::new(n.x * 400.0, n.y * 400.0, 400.0);
        let spec = InputSpec { width: 80, height: 60, channels: 1 };
        let mut bytes = to_input_bytes(&image::DynamicImage::ImageRgb8(img), &spec);
        mirror_input(&mut bytes, &spec, Mirror::LeftRight);
        mirror_input(&mut bytes, &spec, Mirror::UpDown);
        let (cx, cy) = centroid(&bytes, 80);
        let input_cam = cam.scaled(80, 60).unwrap();
        let m = mirrored_translation(&input_cam, t, Mirror::LeftRight).unwrap();
        let m = mirrored_translation(&input_cam, m, Mirror::UpDown).unwrap();
        let want = input_cam.project(m).unwrap();
        assert!((cx - want.x).abs() < 0.05 && (cy - want.y).abs() < 0.05, "({cx}, {cy}) vs {want}");
        assert_eq!(m.z, t.z);
        // Through a centred pinhole the mirror is the sign of x (and of y).
        let pin = Camera::pinhole(320, 240, 400.0, 400.0, 159.5, 119.5).unwrap();
        let lr = mirrored_translation(&pin, t, Mirror::LeftRight).unwrap();
        let ud = mirrored_translation(&pin, t, Mirror::UpDown).unwrap();
        assert!(lr.distance(DVec3::new(-t.x, t.y, t.z)) < 1e-6 && ud.distance(DVec3::new(t.x, -t.y, t.z)) < 1e-6);
    }
}
