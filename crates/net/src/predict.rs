//! The embeddable predictor: load a bundle, give it photographs, get poses. Thread-safe
//! (one network behind a mutex), batch API, no Vulkan needed. The network runs with
//! BatchNorm folded into its convolutions and channels-last activations. A crop network's
//! bundle carries its locator: the locator predicts from the whole image, the crop network
//! from the crop around the locator's translation.

use std::path::Path;
use std::sync::Mutex;

use photopose_dataset::loader::{Mirror, mirror_input, to_input_bytes};
use photopose_dataset::sample::SixDof;
use photopose_io::Invalid;
use photopose_render::Camera;
use photopose_render::pose::Isometry3;
use serde::Serialize;
use tch::nn;
use tch::{Device, Kind};

use crate::NetError;
use crate::bundle::{BundleMeta, LOCATOR_DIR, check_locator, decode, decode_in_crop};
use crate::model::{FusedPoseNet, PoseNet, input_tensor};
use photopose_dataset::crop::{CropBox, CropConfig};

/// One prediction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Prediction {
    /// Model mm to the OpenCV camera frame of the rig's camera.
    pub cam_from_model: Isometry3,
    /// The six values (mm; degrees in the stage frame, see [`SixDof`]).
    pub six: SixDof,
    /// The six values normalised as in training.
    pub normalised: [f64; 6],
    /// Seconds spent on this image (a batch's time divided by its size).
    pub seconds: f64,
    /// A crop network's crop: where in the photograph it saw the part (`None`: the whole
    /// image). With the photograph's camera, [`photopose_dataset::crop::CropBox::camera`]
    /// gives the crop's intrinsics.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crop: Option<CropBox>,
}

/// Arithmetic the predictor runs in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 32-bit floats, as trained.
    #[default]
    F32,
    /// bfloat16 weights and activations: faster on CPUs with AMX or AVX-512-BF16 (about
    /// 0.7x the f32 latency here), outputs within about 1e-3 of f32 in normalised units.
    /// Elsewhere it still runs, but emulated and slower.
    Bf16,
}

/// How to load a [`Predictor`].
#[derive(Debug, Clone, Copy, Default)]
pub struct PredictorOptions {
    /// Arithmetic.
    pub precision: Precision,
    /// Whether the network also predicts from each input's mirror image (a crop's, or a
    /// whole image's) and averages the two translations (the mirror's read back through
    /// the mirror): twice the network's work, and a light from one side pulls the two
    /// readings opposite ways. `None` (the default): where the network was trained on
    /// mirrored inputs (`train.augment.mirror` above 0), which is what lets it read a
    /// mirror image. A crop network's locator always follows its own training.
    pub mirror_average: Option<bool>,
    /// A crop network only: its rotation averaged over the outputs of the locator's crop
    /// and of four crops shifted left, right, up and down by this fraction of the crop's
    /// side (in (0, 0.25]; the translation stays the centred crop's; 6D rotation head only).
    /// Four more crops through the network per photograph. `None` (the default): the
    /// bundle's own ([`BundleMeta::rotation_shift`], absent: the centred crop's rotation
    /// alone); `Some(0.0)`: the centred crop's rotation alone, whatever the bundle says.
    pub rotation_shift: Option<f64>,
    /// A crop network only: after the crop around the locator's estimate, this many more
    /// crops, each centred on (and scaled by the depth of) the previous crop's estimate,
    /// the last one's pose returned (at most [`crate::bundle::MAX_RECROP`]). One more crop
    /// pass (with the mirror average, two) each. `None` (the default): the bundle's own
    /// ([`BundleMeta::recrop`], absent: 0).
    pub recrop: Option<u32>,
}

/// A loaded model.
pub struct Predictor {
    net: Mutex<FusedPoseNet>,
    device: Device,
    kind: Kind,
    meta: BundleMeta,
    /// A crop network's locator (the whole-image network of `locator/`).
    locator: Option<Box<Predictor>>,
    /// [`PredictorOptions::mirror_average`] as it applies.
    mirror_average: bool,
    /// [`PredictorOptions::rotation_shift`] as it applies.
    rotation_shift: Option<f64>,
    /// [`PredictorOptions::recrop`] as it applies.
    recrop: u32,
}

/// Check a safetensors file in Rust before libtorch reads it: a well-formed header whose
/// tensors lie inside the file, and at most [`photopose_io::limits::MAX_NET_PARAMETERS`]
/// values in all.
pub fn check_weights_file(path: &Path) -> Result<(), NetError> {
    let cap = photopose_io::limits::MAX_NET_PARAMETERS * 4 + (100 << 20);
    let bytes = photopose_io::bounded::read_file(path, cap).map_err(|e| NetError::file(path, e.to_string()))?;
    photopose_io::weights::check_safetensors(&bytes).map_err(|e| NetError::file(path, e.to_string()))?;
    Ok(())
}

/// An image the network can take: at least its input size (upsampling invents detail the
/// network never saw) and the training images' aspect within 2 % (resizing another aspect
/// distorts the part, and the pose with it). `aspect` is width over height of the training
/// images: the input's aspect times `fy / fx` of the camera at the input size (square
/// pixels in the training camera).
fn check_image_size(w: u32, h: u32, in_w: u32, in_h: u32, aspect: f64) -> Result<(), String> {
    if w < in_w || h < in_h {
        return Err(format!("{w}x{h} px is smaller than the network's {in_w}x{in_h} input"));
    }
    let a = w as f64 / h as f64;
    if !((a / aspect - 1.0).abs() <= 0.02) {
        return Err(format!(
            "{w}x{h} px has aspect {a:.3}; the network was trained on images of aspect {aspect:.3}: give images \
             of the training camera's field of view"
        ));
    }
    Ok(())
}

impl Predictor {
    /// Load a bundle folder (`bundle.json` + `weights.safetensors`), f32.
    pub fn load(dir: &Path) -> Result<Self, NetError> {
        Self::load_with(dir, PredictorOptions::default())
    }

    /// Load a bundle folder with options.
    pub fn load_with(dir: &Path, opts: PredictorOptions) -> Result<Self, NetError> {
        let meta = BundleMeta::load(dir)?;
        // The bundle's own shift was checked as it loaded.
        let rotation_shift = match opts.rotation_shift {
            None => meta.rotation_shift,
            Some(0.0) => None,
            Some(d) => {
                crate::bundle::check_rotation_shift(&meta.model, d)
                    .map_err(|e| Invalid::new("rotation_shift", format!("{}: {e}", dir.display())))?;
                Some(d)
            }
        };
        let recrop = match opts.recrop {
            None => meta.recrop.unwrap_or(0),
            Some(n) => {
                crate::bundle::check_recrop(&meta.model, n)
                    .map_err(|e| Invalid::new("recrop", format!("{}: {e}", dir.display())))?;
                n
            }
        };
        let locator = match meta.model.crop {
            None => None,
            Some(_) => {
                let at = dir.join(LOCATOR_DIR);
                if !at.join("bundle.json").is_file() {
                    let message = "a crop network needs its locator in `locator/` (train it with --locator)";
                    return Err(NetError::file(at, message));
                }
                let loc = BundleMeta::load(&at)?;
                check_locator(&meta, &loc).map_err(|e| NetError::file(at.join("bundle.json"), e))?;
                // The locator reads its own training's mirror default.
                let own = PredictorOptions { mirror_average: None, rotation_shift: None, recrop: None, ..opts };
                Some(Box::new(Self::load_with(&at, own)?))
            }
        };
        let mut vs = nn::VarStore::new(Device::cuda_if_available());
        let net = PoseNet::new(&vs.root(), &meta.model);
        let w = dir.join("weights.safetensors");
        check_weights_file(&w)?;
        vs.load(&w).map_err(|e| NetError::file(&w, format!("weights do not fit the model config: {e}")))?;
        vs.freeze();
        let device = vs.device();
        let kind = match opts.precision {
            Precision::F32 => Kind::Float,
            Precision::Bf16 => Kind::BFloat16,
        };
        let mirror_average = opts.mirror_average.unwrap_or(meta.train.augment.mirror > 0.0);
        Ok(Self {
            net: Mutex::new(net.fused().to_kind(kind)),
            device,
            kind,
            meta,
            locator,
            mirror_average,
            rotation_shift,
            recrop,
        })
    }

    /// Whether each translation is averaged with the input's mirror image's
    /// ([`PredictorOptions::mirror_average`]).
    pub fn mirror_average(&self) -> bool {
        self.mirror_average
    }

    /// The crop shift a crop network's rotation is averaged over, if any
    /// ([`PredictorOptions::rotation_shift`]).
    pub fn rotation_shift(&self) -> Option<f64> {
        self.rotation_shift
    }

    /// How many more crops a crop network reads around its own estimate
    /// ([`PredictorOptions::recrop`]).
    pub fn recrop(&self) -> u32 {
        self.recrop
    }

    /// The bundle's metadata.
    pub fn meta(&self) -> &BundleMeta {
        &self.meta
    }

    /// Predict the pose in one image (any size: it is resized to the network's input; the
    /// image should come from the rig's camera at the training image's aspect).
    pub fn predict(&self, image: &image::DynamicImage) -> Result<Prediction, NetError> {
        Ok(self.predict_batch(std::slice::from_ref(image))?.remove(0))
    }

    /// The input of the network that sees whole images (a crop network's locator's).
    fn whole_input(&self) -> photopose_dataset::loader::InputSpec {
        self.locator.as_ref().map_or(self.meta.model.input, |l| l.meta.model.input)
    }

    /// Predict the poses in a batch of images.
    pub fn predict_batch(&self, images: &[image::DynamicImage]) -> Result<Vec<Prediction>, NetError> {
        if images.is_empty() {
            return Ok(vec![]);
        }
        let t0 = std::time::Instant::now();
        if let (Some(loc), Some(cfg)) = (&self.locator, &self.meta.model.crop) {
            let mut out = self.predict_crops(images, &loc.predict_batch(images)?, cfg, self.recrop == 0)?;
            for pass in 1..=self.recrop {
                out = self.predict_crops(images, &out, cfg, pass == self.recrop)?;
            }
            let secs = t0.elapsed().as_secs_f64() / images.len() as f64;
            out.iter_mut().for_each(|p| p.seconds = secs);
            return Ok(out);
        }
        let spec = self.meta.model.input;
        let mut bytes = Vec::with_capacity(images.len() * spec.len());
        let cam = &self.meta.camera;
        let aspect = spec.width as f64 / spec.height as f64 * cam.fy / cam.fx;
        for (i, img) in images.iter().enumerate() {
            check_image_size(img.width(), img.height(), spec.width, spec.height, aspect)
                .map_err(|e| Invalid::new(format!("images[{i}]"), format!("image {i}: {e}")))?;
            bytes.extend(to_input_bytes(img, &spec));
        }
        let mut out = self.predict_inputs(&bytes, images.len())?;
        let secs = t0.elapsed().as_secs_f64() / images.len() as f64;
        out.iter_mut().for_each(|p| p.seconds = secs);
        Ok(out)
    }

    /// A crop network's predictions: each image cropped around the translation of `loc` (the
    /// locator's predictions or an earlier pass's; images already checked by the locator).
    /// The rotation shift only in the `last` pass (the others' rotations are not read).
    fn predict_crops(
        &self,
        images: &[image::DynamicImage],
        loc: &[Prediction],
        cfg: &CropConfig,
        last: bool,
    ) -> Result<Vec<Prediction>, NetError> {
        let spec = self.meta.model.input;
        let mut bytes = Vec::with_capacity(images.len() * spec.len());
        let mut crops = Vec::with_capacity(images.len());
        for (img, p) in images.iter().zip(loc) {
            let cam = self.training_camera(img.width(), img.height())?;
            // A locator that puts the part behind the camera: the whole image's middle, at
            // the depth that makes the crop as tall as the image.
            let b = CropBox::around(&cam, p.cam_from_model.translation, cfg).unwrap_or_else(|| {
                let side = img.width().min(img.height()) as f64;
                let (cx, cy) = (img.width() as f64 / 2.0 - 0.5, img.height() as f64 / 2.0 - 0.5);
                CropBox { cx, cy, side, z: cam.fx * cfg.extent_mm / side }
            });
            bytes.extend(b.input_bytes(img, &spec));
            crops.push((b, cam));
        }
        let (mut rows, mirrored) = self.forward_with_mirrors(&bytes, images.len())?;
        let k = self.meta.model.head.outputs() as usize;
        if let Some(d) = self.rotation_shift.filter(|_| last) {
            // The four shifted crops of every image in one batched pass.
            let shifts = [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)];
            let mut shifted = Vec::with_capacity(shifts.len() * bytes.len());
            for (dx, dy) in shifts {
                for (img, (b, _)) in images.iter().zip(&crops) {
                    let moved = CropBox { cx: b.cx + dx * b.side, cy: b.cy + dy * b.side, ..*b };
                    shifted.extend(moved.input_bytes(img, &spec));
                }
            }
            let out = self.forward(&shifted, shifts.len() * images.len())?;
            let per_shift = images.len() * k;
            // The translation outputs (the first three) stay the centred crop's.
            for (i, row) in rows.chunks_exact_mut(k).enumerate() {
                for (c, r) in row.iter_mut().enumerate().skip(3) {
                    let sum: f32 = (0..shifts.len()).map(|s| out[s * per_shift + i * k + c]).sum();
                    *r = (*r + sum) / (1 + shifts.len()) as f32;
                }
            }
        }
        let rot = self.meta.cam_rotation();
        Ok(rows
            .chunks_exact(k)
            .zip(crops)
            .enumerate()
            .map(|(i, (o, (b, cam)))| {
                let six = match &mirrored {
                    Some(m) => self.average_crop_with_mirror(o, &m[i * k..(i + 1) * k], &b, &cam, cfg),
                    None => decode_in_crop(self.meta.model.head, o, &self.meta.normalisation, &b, &cam, cfg),
                };
                Prediction {
                    cam_from_model: six.to_pose(rot),
                    six,
                    normalised: self.meta.normalisation.apply(&six),
                    seconds: 0.0,
                    crop: Some(b),
                }
            })
            .collect())
    }

    /// The pose of crop `b` from the crop network's output row `o` and the row `m` of the
    /// crop's mirror image: the mirror's translation outputs mirrored back
    /// ([`photopose_dataset::crop::mirrored_targets`]) and averaged with the crop's (so the
    /// x offset that training's translation calibration put in the weights cancels; y and
    /// depth keep theirs); the rotation is the crop's (training leaves a mirror image's
    /// rotation out).
    fn average_crop_with_mirror(&self, o: &[f32], m: &[f32], b: &CropBox, cam: &Camera, cfg: &CropConfig) -> SixDof {
        let back = photopose_dataset::crop::mirrored_targets([m[0], m[1], m[2]].map(f64::from), Mirror::LeftRight);
        let mut avg = o.to_vec();
        for (a, w) in avg.iter_mut().zip(back) {
            *a = ((*a as f64 + w) / 2.0) as f32;
        }
        decode_in_crop(self.meta.model.head, &avg, &self.meta.normalisation, b, cam, cfg)
    }

    /// The training camera at `width` x `height` px.
    fn training_camera(&self, width: u32, height: u32) -> Result<Camera, NetError> {
        let c = self.meta.camera.clone().into_camera().and_then(|c| c.scaled(width, height));
        Ok(c.map_err(|e| Invalid::new("camera", format!("bundle camera: {e}")))?)
    }

    /// [`Self::forward`] of `n` inputs and, with the mirror average, of their left-right
    /// mirror images in the same batched pass: the inputs' rows, then the mirrors' rows.
    fn forward_with_mirrors(&self, bytes: &[u8], n: usize) -> Result<(Vec<f32>, Option<Vec<f32>>), NetError> {
        if !self.mirror_average {
            return Ok((self.forward(bytes, n)?, None));
        }
        let spec = self.meta.model.input;
        let mut both = [bytes, bytes].concat();
        for input in both[bytes.len()..].chunks_exact_mut(spec.len()) {
            mirror_input(input, &spec, Mirror::LeftRight);
        }
        let mut rows = self.forward(&both, 2 * n)?;
        let mirrored = rows.split_off(rows.len() / 2);
        Ok((rows, Some(mirrored)))
    }

    /// The network's output rows for `n` inputs of C x H x W bytes.
    fn forward(&self, bytes: &[u8], n: usize) -> Result<Vec<f32>, NetError> {
        let spec = self.meta.model.input;
        if Some(bytes.len()) != n.checked_mul(spec.len()) {
            let message = format!("{} bytes for {n} inputs of {}", bytes.len(), spec.len());
            return Err(Invalid::new("bytes", message).into());
        }
        let x = input_tensor(bytes, n, &spec).to_kind(self.kind);
        let out = {
            let guard = self.net.lock().map_err(|_| NetError::Poisoned)?;
            tch::no_grad(|| guard.forward(&x.to_device(self.device))).to_device(Device::Cpu).to_kind(Kind::Float)
        };
        Ok(Vec::try_from(out.flatten(0, -1))?)
    }

    /// Whether this is a crop network (it takes photographs, not inputs: see
    /// [`Self::predict_inputs`]).
    pub fn is_crop(&self) -> bool {
        self.meta.model.crop.is_some()
    }

    /// Predict the pose in a photograph taken with another camera than the training one
    /// (another size, aspect, focal length or lens), given its calibration `camera`: the
    /// photograph is resampled into the training camera's geometry (each ray of the
    /// training camera, at up to 8 times the input size, takes the photograph's colour where
    /// that ray lands through `camera`'s lens; rays that miss it are black), then predicted.
    /// The two share the optical centre and axes, so the pose is in `camera`'s frame. (A
    /// crop network's crop is then in the resampled view, so the prediction carries none.)
    pub fn predict_calibrated(&self, image: &image::DynamicImage, camera: &Camera) -> Result<Prediction, NetError> {
        if (image.width(), image.height()) != (camera.width, camera.height) {
            let message = format!(
                "the image is {}x{} px but its calibration describes {}x{}",
                image.width(),
                image.height(),
                camera.width,
                camera.height
            );
            return Err(Invalid::new("camera", message).into());
        }
        let t0 = std::time::Instant::now();
        let spec = self.whole_input();
        let k = (camera.width as f64 / spec.width as f64).max(camera.height as f64 / spec.height as f64);
        let k = k.ceil().clamp(1.0, 8.0) as u32;
        let target = self.training_camera(spec.width * k, spec.height * k)?;
        let resampled = image::DynamicImage::ImageRgb8(resample_into(&image.to_rgb8(), camera, &target));
        let mut p = if self.is_crop() {
            self.predict_batch(std::slice::from_ref(&resampled))?.remove(0)
        } else {
            self.predict_inputs(&to_input_bytes(&resampled, &spec), 1)?.remove(0)
        };
        p.seconds = t0.elapsed().as_secs_f64();
        // A crop network's crop lies in the resampled view, not in this photograph.
        p.crop = None;
        Ok(p)
    }

    /// Predict from images already at the input size: `n` images of C x H x W bytes
    /// concatenated (as [`photopose_dataset::loader`] caches them). Whole-image networks
    /// only: a crop network's input depends on its locator's prediction.
    pub fn predict_inputs(&self, bytes: &[u8], n: usize) -> Result<Vec<Prediction>, NetError> {
        let t0 = std::time::Instant::now();
        if self.is_crop() {
            let message = "a crop network takes photographs (predict_batch), not network inputs";
            return Err(Invalid::new("bytes", message).into());
        }
        let (rows, mirrored) = self.forward_with_mirrors(bytes, n)?;
        // The mirrors' rows with the input's camera to read them back through.
        let mirrored = match mirrored {
            Some(m) => {
                let spec = self.meta.model.input;
                Some((m, self.training_camera(spec.width, spec.height)?))
            }
            None => None,
        };
        let k = self.meta.model.head.outputs() as usize;
        let secs = t0.elapsed().as_secs_f64() / n.max(1) as f64;
        let rot = self.meta.cam_rotation();
        Ok(rows
            .chunks_exact(k)
            .enumerate()
            .map(|(i, o)| {
                let mut six = decode(self.meta.model.head, o, &self.meta.normalisation);
                if let Some((m, cam)) = &mirrored {
                    let m = decode(self.meta.model.head, &m[i * k..(i + 1) * k], &self.meta.normalisation);
                    six = average_image_with_mirror(six, m, cam);
                }
                Prediction {
                    cam_from_model: six.to_pose(rot),
                    six,
                    normalised: self.meta.normalisation.apply(&six),
                    seconds: secs,
                    crop: None,
                }
            })
            .collect())
    }
}

/// A whole image's pose `six` with its translation averaged with `mirror`'s, the pose read
/// from the image mirrored left-right, mapped back through the lens of `camera` (the
/// input's: [`photopose_dataset::loader::mirrored_translation`]); the rotation stays
/// `six`'s (training leaves a mirror image's rotation out). Where the mirror's origin
/// leaves the lens's valid region, `six` as it is.
fn average_image_with_mirror(six: SixDof, mirror: SixDof, camera: &Camera) -> SixDof {
    let t = glam::DVec3::new(mirror.x, mirror.y, mirror.z);
    match photopose_dataset::loader::mirrored_translation(camera, t, Mirror::LeftRight) {
        Some(back) => SixDof { x: (six.x + back.x) / 2.0, y: (six.y + back.y) / 2.0, z: (six.z + back.z) / 2.0, ..six },
        None => six,
    }
}

/// `photo` (taken through `from`) as `to` would see it from the same place: for each pixel
/// of `to`, its ray projected through `from` and the photograph sampled there bilinearly;
/// black where the ray misses the photograph, lies beyond `from`'s one-to-one radius, or
/// does not invert through `to`'s lens.
fn resample_into(photo: &image::RgbImage, from: &Camera, to: &Camera) -> image::RgbImage {
    let max_radius = from.max_valid_radius();
    let (w, h) = (photo.width() as f64, photo.height() as f64);
    let rays = to.undistort_image();
    image::RgbImage::from_fn(to.width, to.height, |u, v| {
        let Some(n) = rays[v as usize * to.width as usize + u as usize] else { return image::Rgb([0; 3]) };
        let Ok(q) = from.project_within(glam::DVec3::new(n.x, n.y, 1.0), max_radius) else {
            return image::Rgb([0; 3]);
        };
        if !(q.x >= -0.5 && q.y >= -0.5 && q.x <= w - 0.5 && q.y <= h - 0.5) {
            return image::Rgb([0; 3]);
        }
        let (x0, y0) = (q.x.floor(), q.y.floor());
        let (fx, fy) = (q.x - x0, q.y - y0);
        let px = |x: f64, y: f64| {
            let (x, y) = (x.clamp(0.0, w - 1.0) as u32, y.clamp(0.0, h - 1.0) as u32);
            photo.get_pixel(x, y).0.map(|c| c as f64)
        };
        let (a, b, c, d) = (px(x0, y0), px(x0 + 1.0, y0), px(x0, y0 + 1.0), px(x0 + 1.0, y0 + 1.0));
        image::Rgb([0, 1, 2].map(|i| {
            let top = a[i] + (b[i] - a[i]) * fx;
            let bottom = c[i] + (d[i] - c[i]) * fx;
            (top + (bottom - top) * fy).round().clamp(0.0, 255.0) as u8
        }))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use photopose_render::Distortion;

    /// A mirror read that saw the part exactly where the mirror image puts it averages back
    /// to the part's own translation, through a distorting lens whose principal point is
    /// off the centre; a mirror read that differs moves the average half the difference.
    #[test]
    fn the_mirror_images_translation_is_read_back_through_the_lens() {
        let dist = Distortion::brown_conrady(-0.15, 0.04, 0.0008, -0.0004, 0.0);
        let cam = Camera::new(64, 48, 80.0, 80.4, 34.2, 22.4, dist).unwrap();
        let six = SixDof { x: 31.0, y: -12.0, z: 420.0, pitch: 10.0, roll: -5.0, yaw: 100.0 };
        let t = glam::DVec3::new(six.x, six.y, six.z);
        let m = photopose_dataset::loader::mirrored_translation(&cam, t, Mirror::LeftRight).unwrap();
        assert!((m.x + t.x).abs() > 1.0, "the lens is off-centre: not just the sign of x");
        let mirror = SixDof { x: m.x, y: m.y, z: m.z, yaw: -100.0, ..six };
        let avg = average_image_with_mirror(six, mirror, &cam);
        assert!((avg.x - six.x).abs() < 1e-6 && (avg.y - six.y).abs() < 1e-6 && avg.z == six.z, "{avg:?}");
        assert_eq!((avg.pitch, avg.roll, avg.yaw), (six.pitch, six.roll, six.yaw));
        // 20 mm farther in the mirror read: the average is 10 mm farther.
        let far = SixDof { z: m.z + 20.0, x: m.x * (m.z + 20.0) / m.z, y: m.y * (m.z + 20.0) / m.z, ..mirror };
        let avg = average_image_with_mirror(six, far, &cam);
        assert!((avg.z - six.z - 10.0).abs() < 1e-9, "{avg:?}");
    }
}
