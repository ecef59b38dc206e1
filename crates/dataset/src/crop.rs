//! Object-centred input: a square crop of the photograph around the part at a fixed metric
//! scale (it spans [`CropConfig::extent_mm`] at the part's depth), its camera, and the
//! translation targets relative to it.
//!
//! A crop network never sees where in the image the part is nor how large it is; it sees the
//! part filling a crop whose place and size come from a locator (the whole-image network's
//! translation at prediction time; the truth moved by seeded jitter in training, so that
//! the network learns to correct a locator's error). It regresses the rotation as the
//! whole-image network does, and the translation as three crop-relative values: the
//! projected model origin's offset from the crop centre in crop sides (x and y), and how far
//! the locator's depth is off (`z_locator / z - 1`). Each is mapped to [0, 1] over its
//! training jitter range, like the other normalised targets.

use glam::DVec3;
use image::DynamicImage;
use photopose_io::Invalid;
use photopose_render::Camera;
use photopose_render::pose::Isometry3;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::loader::InputSpec;

/// How crops are made and how far training moves them from the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropConfig {
    /// Side of the crop in mm at the part's depth (the crop is `fx * extent_mm / z` px wide).
    pub extent_mm: f64,
    /// Largest training offset of the crop centre per axis, in crop sides.
    pub shift: f64,
    /// Largest training error of the locator's depth, as a fraction of the depth.
    pub depth: f64,
    /// Seed of the training jitter (one draw per sample id).
    pub seed: u64,
}

impl CropConfig {
    /// A configuration with the default jitter (6 % of a side, 8 % of the depth).
    pub fn new(extent_mm: f64) -> Self {
        Self { extent_mm, shift: 0.06, depth: 0.08, seed: 0x6372_6f70 }
    }

    /// Check the values (names the field).
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(self.extent_mm.is_finite() && self.extent_mm > 0.0 && self.extent_mm <= 1e5) {
            return Err(Invalid::new("extent_mm", format!("extent_mm: in (0, 1e5] mm, got {}", self.extent_mm)));
        }
        if !(self.shift.is_finite() && self.shift > 0.0 && self.shift <= 0.5) {
            return Err(Invalid::new("shift", format!("shift: in (0, 0.5] crop sides, got {}", self.shift)));
        }
        if !(self.depth.is_finite() && self.depth > 0.0 && self.depth <= 0.5) {
            return Err(Invalid::new("depth", format!("depth: in (0, 0.5], got {}", self.depth)));
        }
        Ok(())
    }
}

/// A square crop: centre (px, pixel centres at integers) and side (px) in the photograph.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CropBox {
    /// Centre, x.
    pub cx: f64,
    /// Centre, y.
    pub cy: f64,
    /// Side.
    pub side: f64,
    /// The locator's depth the side was made for (mm).
    pub z: f64,
}

impl CropBox {
    /// The crop around the projection of `t` (a locator's model origin in the camera frame,
    /// mm) that spans `cfg.extent_mm` at its depth; `None` if `t` is not in front of the
    /// camera or does not project.
    pub fn around(camera: &Camera, t: DVec3, cfg: &CropConfig) -> Option<Self> {
        if !(t.z.is_finite() && t.z > 1e-3) {
            return None;
        }
        let p = camera.project(t).ok()?;
        let side = camera.fx * cfg.extent_mm / t.z;
        (p.is_finite() && side.is_finite() && side >= 1.0).then_some(Self { cx: p.x, cy: p.y, side, z: t.z })
    }

    /// The training crop of sample `id` with pose `cam_from_model`: the truth's crop with the
    /// centre moved by up to `shift` sides per axis and made for a depth up to `depth` off,
    /// drawn from `cfg.seed` and `id` alone.
    pub fn jittered(camera: &Camera, cam_from_model: &Isometry3, cfg: &CropConfig, id: u64) -> Option<Self> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ id.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let (sx, sy, dz) = (
            rng.random_range(-cfg.shift..=cfg.shift),
            rng.random_range(-cfg.shift..=cfg.shift),
            rng.random_range(-cfg.depth..=cfg.depth),
        );
        let t = cam_from_model.translation;
        let truth = Self::around(camera, t, cfg)?;
        let z = t.z * (1.0 + dz);
        let side = camera.fx * cfg.extent_mm / z;
        Some(Self { cx: truth.cx + sx * side, cy: truth.cy + sy * side, side, z })
    }

    /// The camera of this crop resampled to `n` x `n` px (same lens, intrinsics moved and
    /// scaled): a point projects into the crop where it projects into the photograph, mapped.
    pub fn camera(&self, camera: &Camera, n: u32) -> Result<Camera, photopose_render::camera::CameraError> {
        let k = n as f64 / self.side;
        let map = |c: f64, centre: f64| (c - centre) * k + n as f64 / 2.0 - 0.5;
        Camera::new(
            n,
            n,
            camera.fx * k,
            camera.fy * k,
            map(camera.cx, self.cx),
            map(camera.cy, self.cy),
            camera.distortion,
        )
    }

    /// The three normalised translation targets of `cam_from_model` seen through `camera`
    /// in this crop (see the module docs).
    pub fn targets(&self, camera: &Camera, cam_from_model: &Isometry3, cfg: &CropConfig) -> Option<[f64; 3]> {
        let t = cam_from_model.translation;
        let p = camera.project(t).ok()?;
        let (ox, oy) = ((p.x - self.cx) / self.side, (p.y - self.cy) / self.side);
        let dz = self.z / t.z - 1.0;
        let n = |v: f64, range: f64| 0.5 + v / (2.0 * range);
        Some([n(ox, cfg.shift), n(oy, cfg.shift), n(dz, cfg.depth)])
    }

    /// The translation (camera frame, mm) three normalised targets mean in this crop, or
    /// `None` where it leaves the lens's valid region.
    pub fn translation(&self, camera: &Camera, targets: [f64; 3], cfg: &CropConfig) -> Option<DVec3> {
        let d = |v: f64, range: f64| (v - 0.5) * 2.0 * range;
        let (ox, oy, dz) = (d(targets[0], cfg.shift), d(targets[1], cfg.shift), d(targets[2], cfg.depth));
        // A depth error at or past -100 % has no depth: clamp to the nearest that has one.
        let z = self.z / (1.0 + dz).max(0.05);
        let n = camera.undistort(glam::DVec2::new(self.cx + ox * self.side, self.cy + oy * self.side)).ok()?;
        Some(DVec3::new(n.x * z, n.y * z, z))
    }

    /// The crop of `img` at the network's input: each input pixel averages k x k bilinear
    /// samples over its footprint (k = side / input width rounded up, at most 16), black
    /// outside the photograph; C x H x W bytes as [`crate::loader::to_input_bytes`] lays
    /// them out. The input must be square.
    pub fn input_bytes(&self, img: &DynamicImage, spec: &InputSpec) -> Vec<u8> {
        let n = spec.width as usize;
        debug_assert_eq!(spec.width, spec.height, "crop inputs are square");
        let rgb;
        let luma;
        let (w, h, chans, data): (usize, usize, usize, &[u8]) = if spec.channels == 1 {
            luma = img.to_luma8();
            (luma.width() as usize, luma.height() as usize, 1, luma.as_raw())
        } else {
            rgb = img.to_rgb8();
            (rgb.width() as usize, rgb.height() as usize, 3, rgb.as_raw())
        };
        let step = self.side / n as f64;
        let k = (step.ceil() as usize).clamp(1, 16);
        // The sample positions are a grid: each column's and each row's taps and weights are
        // worked out once (the same arithmetic per sample as one bilinear sample at a time,
        // so the bytes are too).
        let grid = |centre: f64, size: usize| -> Vec<Axis> {
            let at = |q: usize| ((q / k) as f64 + ((q % k) as f64 + 0.5) / k as f64) / n as f64 - 0.5;
            (0..n * k).map(|q| Axis::at(centre + at(q) * self.side, size)).collect()
        };
        let (xs, ys) = (grid(self.cx, w), grid(self.cy, h));
        let mut out = vec![0u8; chans * n * n];
        let mut acc = [0.0f64; 3];
        for j in 0..n {
            for i in 0..n {
                acc.iter_mut().for_each(|a| *a = 0.0);
                for y in &ys[j * k..(j + 1) * k] {
                    for x in &xs[i * k..(i + 1) * k] {
                        if !(x.inside && y.inside) {
                            continue;
                        }
                        for (py, wy) in y.taps {
                            for (px, wx) in x.taps {
                                let (Some(px), Some(py)) = (px, py) else { continue };
                                let o = (py * w + px) * chans;
                                for c in 0..chans {
                                    acc[c] += wx * wy * data[o + c] as f64;
                                }
                            }
                        }
                    }
                }
                for c in 0..chans {
                    out[c * n * n + j * n + i] = (acc[c] / (k * k) as f64).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        out
    }
}

/// One coordinate of a bilinear sample (pixel centres at integers, zero outside the image):
/// whether it is inside (-1, size), and its two taps with their weights, `None` outside.
#[derive(Debug, Clone, Copy)]
struct Axis {
    inside: bool,
    taps: [(Option<usize>, f64); 2],
}

impl Axis {
    fn at(v: f64, size: usize) -> Self {
        let v0 = v.floor();
        let f = v - v0;
        let tap = |d: i64| {
            let p = v0 as i64 + d;
            (p >= 0 && p < size as i64).then_some(p as usize)
        };
        Self { inside: v > -1.0 && v < size as f64, taps: [(tap(0), 1.0 - f), (tap(1), f)] }
    }
}

/// The translation targets of a crop whose input is mirrored about `axis`
/// ([`crate::loader::mirror_input`]): the offset from the crop's centre across that axis
/// changes sign (`1 - v` normalised), the others stay.
pub fn mirrored_targets(targets: [f64; 3], axis: crate::loader::Mirror) -> [f64; 3] {
    use crate::loader::Mirror;
    match axis {
        Mirror::LeftRight => [1.0 - targets[0], targets[1], targets[2]],
        Mirror::UpDown => [targets[0], 1.0 - targets[1], targets[2]],
    }
}

/// The crop extent that holds every vertex of `meshes` (mm from their model origin) with
/// 10 % to spare: 2.2 times the largest vertex distance from the origin.
pub fn extent_for(meshes: &[&photopose_render::mesh::Mesh]) -> f64 {
    let r = meshes.iter().flat_map(|m| m.positions.iter()).map(|p| p.as_dvec3().length()).fold(0.0f64, f64::max);
    2.2 * r
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;
    use photopose_render::Distortion;

    use crate::loader::Mirror;

    fn cam() -> Camera {
        Camera::new(640, 480, 900.0, 905.0, 322.0, 236.0, Distortion::brown_conrady(-0.2, 0.05, 0.001, -0.0005, 0.0))
            .unwrap()
    }

    #[test]
    fn targets_and_translation_invert_each_other() {
        let (cam, cfg) = (cam(), CropConfig::new(60.0));
        let pose = Isometry3::new(DQuat::from_rotation_y(0.3), DVec3::new(25.0, -14.0, 310.0));
        for id in 0..50 {
            let b = CropBox::jittered(&cam, &pose, &cfg, id).unwrap();
            let t = b.targets(&cam, &pose, &cfg).unwrap();
            assert!(t.iter().all(|v| (-1e-9..=1.0 + 1e-9).contains(v)), "{t:?} outside [0, 1]");
            let back = b.translation(&cam, t, &cfg).unwrap();
            assert!(back.distance(pose.translation) < 1e-6, "{back} against {}", pose.translation);
        }
        // The same id draws the same crop; another id another.
        let a = CropBox::jittered(&cam, &pose, &cfg, 7).unwrap();
        assert_eq!(a, CropBox::jittered(&cam, &pose, &cfg, 7).unwrap());
        assert_ne!(a, CropBox::jittered(&cam, &pose, &cfg, 8).unwrap());
    }

    #[test]
    fn the_crop_camera_projects_where_the_crop_samples() {
        let (cam, cfg) = (cam(), CropConfig::new(60.0));
        let b = CropBox::around(&cam, DVec3::new(10.0, 5.0, 300.0), &cfg).unwrap();
        let cc = b.camera(&cam, 64).unwrap();
        for p in [DVec3::new(10.0, 5.0, 300.0), DVec3::new(-12.0, 20.0, 305.0)] {
            let (q, r) = (cam.project(p).unwrap(), cc.project(p).unwrap());
            // Input pixel r samples the photograph at centre + ((r + 0.5) / n - 0.5) * side.
            let x = b.cx + ((r.x + 0.5) / 64.0 - 0.5) * b.side;
            let y = b.cy + ((r.y + 0.5) / 64.0 - 0.5) * b.side;
            assert!((x - q.x).abs() < 1e-6 && (y - q.y).abs() < 1e-6, "{q} against ({x}, {y})");
        }
    }

    /// One bilinear sample at a time, as the sampler's docs describe it: what
    /// [`CropBox::input_bytes`] computes once per column and row.
    fn input_bytes_one_sample_at_a_time(b: &CropBox, img: &image::RgbImage, n: usize, chans: usize) -> Vec<u8> {
        let grey = DynamicImage::ImageRgb8(img.clone()).to_luma8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let data: &[u8] = if chans == 1 { grey.as_raw() } else { img.as_raw() };
        let k = ((b.side / n as f64).ceil() as usize).clamp(1, 16);
        let mut out = vec![0u8; chans * n * n];
        for j in 0..n {
            for i in 0..n {
                let mut acc = [0.0f64; 3];
                for bb in 0..k {
                    for a in 0..k {
                        let x = b.cx + ((i as f64 + (a as f64 + 0.5) / k as f64) / n as f64 - 0.5) * b.side;
                        let y = b.cy + ((j as f64 + (bb as f64 + 0.5) / k as f64) / n as f64 - 0.5) * b.side;
                        if !(x > -1.0 && y > -1.0 && x < w as f64 && y < h as f64) {
                            continue;
                        }
                        let (x0, y0) = (x.floor(), y.floor());
                        let (fx, fy) = (x - x0, y - y0);
                        for (dy, wy) in [(0i64, 1.0 - fy), (1, fy)] {
                            for (dx, wx) in [(0i64, 1.0 - fx), (1, fx)] {
                                let (px, py) = (x0 as i64 + dx, y0 as i64 + dy);
                                if px < 0 || py < 0 || px >= w as i64 || py >= h as i64 {
                                    continue;
                                }
                                let o = (py as usize * w + px as usize) * chans;
                                for c in 0..chans {
                                    acc[c] += wx * wy * data[o + c] as f64;
                                }
                            }
                        }
                    }
                }
                for c in 0..chans {
                    out[c * n * n + j * n + i] = (acc[c] / (k * k) as f64).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        out
    }

    /// The grid sampler gives the bytes of one bilinear sample at a time, for crops inside
    /// the photograph, over its edges and corners, smaller than the input and far larger.
    #[test]
    fn the_crop_sampler_matches_one_sample_at_a_time_byte_for_byte() {
        let img = image::RgbImage::from_fn(97, 61, |x, y| {
            image::Rgb([(x * 37 + y * 11) as u8, (x * x + 3 * y) as u8, ((x ^ y) * 5) as u8])
        });
        let boxes = [
            CropBox { cx: 48.3, cy: 30.1, side: 40.7, z: 1.0 },
            CropBox { cx: 2.5, cy: 58.9, side: 33.3, z: 1.0 },
            CropBox { cx: 96.6, cy: -3.2, side: 20.0, z: 1.0 },
            CropBox { cx: 50.0, cy: 30.0, side: 7.9, z: 1.0 },
            CropBox { cx: 40.0, cy: 20.0, side: 900.0, z: 1.0 },
        ];
        for b in &boxes {
            for chans in [1usize, 3] {
                let spec = InputSpec { width: 24, height: 24, channels: chans as u32 };
                let got = b.input_bytes(&DynamicImage::ImageRgb8(img.clone()), &spec);
                assert_eq!(got, input_bytes_one_sample_at_a_time(b, &img, 24, chans), "{b:?}, {chans} channels");
                assert!(got.iter().any(|&v| v > 0), "{b:?}: an empty crop says nothing");
            }
        }
    }

    #[test]
    fn a_bright_square_lands_at_the_crop_camera_s_projection() {
        let cam = Camera::pinhole(640, 480, 800.0, 800.0, 319.5, 239.5).unwrap();
        let cfg = CropConfig::new(80.0);
        let mut img = image::RgbImage::new(640, 480);
        for y in 300..310 {
            for x in 400..410 {
                img.put_pixel(x, y, image::Rgb([255, 128, 0]));
            }
        }
        let b = CropBox::around(&cam, DVec3::new(100.0, 70.0, 1000.0), &cfg).unwrap();
        let spec = InputSpec { width: 64, height: 64, channels: 3 };
        let bytes = b.input_bytes(&DynamicImage::ImageRgb8(img), &spec);
        let (mut sum, mut mx, mut my) = (0.0, 0.0, 0.0);
        for j in 0..64 {
            for i in 0..64 {
                let v = bytes[j * 64 + i] as f64;
                sum += v;
                mx += v * i as f64;
                my += v * j as f64;
            }
        }
        // The square's centre (404.5, 304.5) through the crop camera.
        let cc = b.camera(&cam, 64).unwrap();
        let want = cc.normalized_to_pixel(glam::DVec2::new((404.5 - 319.5) / 800.0, (304.5 - 239.5) / 800.0));
        assert!(
            (mx / sum - want.x).abs() < 0.05 && (my / sum - want.y).abs() < 0.05,
            "{} {} vs {want}",
            mx / sum,
            my / sum
        );
        // Its area: 100 px at the crop's scale, in full-value pixels.
        let area = sum / 255.0;
        let expect = 100.0 * (64.0 / b.side).powi(2);
        assert!((area / expect - 1.0).abs() < 0.02, "area {area} against {expect}");
        // Green is half red; blue stays zero.
        let g: f64 = bytes[64 * 64..2 * 64 * 64].iter().map(|&v| v as f64).sum();
        assert!((g / sum - 128.0 / 255.0).abs() < 0.01 && bytes[2 * 64 * 64..].iter().all(|&v| v == 0));
    }

    /// A bright square where the part's origin projects: in the crop mirrored both ways it
    /// lies where the mirrored targets put the origin (the crop's pixel grid is mirrored
    /// about its centre lines, half a pixel included).
    #[test]
    fn a_mirrored_crop_shows_the_origin_where_its_mirrored_targets_put_it() {
        let cam = Camera::pinhole(640, 480, 800.0, 800.0, 319.5, 239.5).unwrap();
        let cfg = CropConfig::new(80.0);
        let pose = Isometry3::new(DQuat::IDENTITY, DVec3::new(100.0, 70.0, 1000.0));
        let b = CropBox::jittered(&cam, &pose, &cfg, 3).unwrap();
        let p = cam.project(pose.translation).unwrap();
        let mut img = image::RgbImage::new(640, 480);
        for y in 0..480 {
            for x in 0..640 {
                if (x as f64 - p.x).abs() < 4.0 && (y as f64 - p.y).abs() < 4.0 {
                    img.put_pixel(x, y, image::Rgb([255, 255, 255]));
                }
            }
        }
        let spec = InputSpec { width: 64, height: 64, channels: 1 };
        let mut bytes = b.input_bytes(&DynamicImage::ImageRgb8(img), &spec);
        crate::loader::mirror_input(&mut bytes, &spec, Mirror::LeftRight);
        crate::loader::mirror_input(&mut bytes, &spec, Mirror::UpDown);
        let (mx, my) = crate::loader::tests::centroid(&bytes, 64);
        // The centroid's place in the photograph the crop samples, as a target.
        let to_target = |c: f64, centre: f64| {
            let x = centre + ((c + 0.5) / 64.0 - 0.5) * b.side;
            0.5 + (x - centre) / b.side / (2.0 * cfg.shift)
        };
        let want = b.targets(&cam, &pose, &cfg).unwrap();
        let want = mirrored_targets(mirrored_targets(want, Mirror::LeftRight), Mirror::UpDown);
        let (gx, gy) = (to_target(mx, b.cx), to_target(my, b.cy));
        assert!((gx - want[0]).abs() < 0.01 && (gy - want[1]).abs() < 0.01, "({gx}, {gy}) against {want:?}");
        assert!(
            (want[0] - 0.5).abs().min((want[1] - 0.5).abs()) > 0.05,
            "the jitter left the origin near an axis: {want:?}"
        );
    }

    #[test]
    fn bad_values_name_their_field() {
        for (cfg, field) in [
            (CropConfig { extent_mm: f64::NAN, ..CropConfig::new(1.0) }, "extent_mm"),
            (CropConfig { shift: 0.0, ..CropConfig::new(1.0) }, "shift"),
            (CropConfig { depth: -0.1, ..CropConfig::new(1.0) }, "depth"),
        ] {
            assert_eq!(cfg.validate().unwrap_err().field, field);
        }
        assert!(CropBox::around(&cam(), DVec3::new(0.0, 0.0, -5.0), &CropConfig::new(50.0)).is_none());
    }
}
