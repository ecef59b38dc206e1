//! Rendering through a distorting lens: the enlarged pinhole view to draw, and the table
//! that maps each output pixel to its place in that view through the exact `Camera` model.

use glam::DVec2;

use crate::camera::{Camera, CameraError};

/// The undistorted pinhole view a distorted camera is rendered through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UndistortedView {
    /// The pinhole camera drawn (same optical axis, focal lengths times `supersample`).
    pub camera: Camera,
    /// Pixels of the view per output pixel near the principal point.
    pub supersample: f64,
}

impl UndistortedView {
    /// Plan the view for `out`: covers the rays of every output pixel (so no output pixel is
    /// left void), at `supersample` times the output's focal lengths, shrunk if needed to
    /// fit `max_dim` pixels per side.
    ///
    /// A distortion-free camera is its own view at `supersample` 1; otherwise its view is
    /// supersampled by the integer `k = round(supersample)` with a view texel centred on
    /// every output pixel centre (output pixel `u` is view pixel `k u + k`), so that labels
    /// read at the nearest texel are exact.
    pub fn plan(out: &Camera, supersample: f64, max_dim: u32) -> Result<Self, CameraError> {
        if out.distortion.is_identity() {
            // In u64: `supersample` comes from the caller (the renderer bounds it, a library
            // user might not).
            let mut k = supersample.round().clamp(1.0, 64.0) as u64;
            let fits =
                |k: u64| k * (out.width as u64 + 1) < max_dim as u64 && k * (out.height as u64 + 1) < max_dim as u64;
            while k > 1 && !fits(k) {
                k -= 1;
            }
            let k = k as u32;
            if k == 1 {
                return Ok(Self { camera: *out, supersample: 1.0 });
            }
            let kf = k as f64;
            let camera = Camera::pinhole(
                k * (out.width + 1) + 1,
                k * (out.height + 1) + 1,
                out.fx * kf,
                out.fy * kf,
                out.cx * kf + kf,
                out.cy * kf + kf,
            )?;
            return Ok(Self { camera, supersample: kf });
        }
        let (lo, hi) = out.undistorted_bounds()?;
        let mut s = supersample.max(0.25);
        loop {
            let (fx, fy) = (out.fx * s, out.fy * s);
            // One pixel of margin on each side for bilinear and nearest lookups.
            let w = ((hi.x - lo.x) * fx).ceil() as u32 + 3;
            let h = ((hi.y - lo.y) * fy).ceil() as u32 + 3;
            if w <= max_dim && h <= max_dim {
                let camera = Camera::pinhole(w, h, fx, fy, -lo.x * fx + 1.0, -lo.y * fy + 1.0)?;
                return Ok(Self { camera, supersample: s });
            }
            s *= 0.9 * (max_dim as f64 / w.max(h) as f64).min(1.0 / 0.9);
        }
    }

    /// For every output pixel (row-major), its position in the view's pixels (OpenCV
    /// convention), or `None` where the lens model is not invertible.
    pub fn remap_table(&self, out: &Camera) -> Vec<Option<DVec2>> {
        let v = &self.camera;
        out.undistort_image().into_iter().map(|n| n.map(|n| DVec2::new(v.fx * n.x + v.cx, v.fy * n.y + v.cy))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::strong;
    use glam::DVec3;

    #[test]
    fn identity_for_pinhole() {
        let c = Camera::pinhole(100, 80, 90.0, 91.0, 49.0, 40.0).unwrap();
        let v = UndistortedView::plan(&c, 1.0, 8192).unwrap();
        assert_eq!(v.camera, c);
        let t = v.remap_table(&c);
        assert_eq!(t[5], Some(DVec2::new(5.0, 0.0)));
        assert_eq!(t[(3 * 100 + 7) as usize], Some(DVec2::new(7.0, 3.0)));
    }

    #[test]
    fn supersampled_pinhole_puts_a_texel_on_every_pixel_centre() {
        let c = Camera::pinhole(100, 80, 90.0, 91.0, 49.3, 40.2).unwrap();
        let v = UndistortedView::plan(&c, 2.0, 8192).unwrap();
        assert_eq!((v.camera.width, v.camera.height, v.supersample), (203, 163, 2.0));
        let t = v.remap_table(&c);
        for (x, y) in [(0u32, 0u32), (5, 0), (7, 3), (99, 79)] {
            let q = t[(y * 100 + x) as usize].unwrap();
            assert!((q - DVec2::new(2.0 * x as f64 + 2.0, 2.0 * y as f64 + 2.0)).length() < 1e-9, "{q}");
        }
        // A point projects to k u + k in the view.
        let p = DVec3::new(12.0, -7.0, 300.0);
        let (a, b) = (c.project(p).unwrap(), v.camera.project(p).unwrap());
        assert!((b - (a * 2.0 + DVec2::splat(2.0))).length() < 1e-9);
        // Too large for the limit: falls back to the camera itself.
        assert_eq!(UndistortedView::plan(&c, 2.0, 150).unwrap().camera, c);
    }

    #[test]
    fn table_is_the_exact_lens_mapping() {
        let out = strong();
        let v = UndistortedView::plan(&out, 2.0, 8192).unwrap();
        let t = v.remap_table(&out);
        // Every output pixel maps inside the view.
        for p in t.iter() {
            let p = p.expect("invertible everywhere");
            assert!(
                p.x >= 0.0 && p.y >= 0.0 && p.x <= v.camera.width as f64 - 1.0 && p.y <= v.camera.height as f64 - 1.0
            );
        }
        // A 3D point seen in the view at position q appears in the output where
        // Camera::project puts it, and the table sends that pixel back to q.
        let p3 = DVec3::new(-60.0, 35.0, 300.0);
        let px = out.project(p3).unwrap();
        let q = v.camera.project(p3).unwrap();
        let (x, y) = (px.x.round() as u32, px.y.round() as u32);
        let at = t[(y * out.width + x) as usize].unwrap();
        // The table is sampled at the rounded pixel: compare through the local scale.
        let step = t[(y * out.width + x + 1) as usize].unwrap() - at;
        assert!((at + step * (px.x - x as f64) - q).length() < 2.0 * v.supersample);
        let px_back =
            out.normalized_to_pixel(DVec2::new((at.x - v.camera.cx) / v.camera.fx, (at.y - v.camera.cy) / v.camera.fy));
        assert!((px_back - DVec2::new(x as f64, y as f64)).length() < 1e-6);
    }

    /// The table comes from `Camera::undistort_image`, which skips the branch check within
    /// the one-to-one radius: every entry is still what the fully checked `undistort` gives.
    #[test]
    fn table_entries_are_the_checked_undistortion() {
        use crate::camera::{Distortion, DistortionModel};
        let rational = Camera::new(
            320,
            240,
            225.0,
            226.0,
            161.3,
            119.7,
            Distortion::new(DistortionModel::Rational, &[0.35, -0.12, 0.0008, -0.0005, 0.02, 0.45, -0.06, 0.01])
                .unwrap(),
        )
        .unwrap();
        for out in [strong(), rational] {
            let v = UndistortedView::plan(&out, 2.0, 8192).unwrap();
            let t = v.remap_table(&out);
            for (k, entry) in t.iter().enumerate() {
                let px = DVec2::new((k as u32 % out.width) as f64, (k as u32 / out.width) as f64);
                let n = out.undistort(px).ok();
                let expect = n.map(|n| DVec2::new(v.camera.fx * n.x + v.camera.cx, v.camera.fy * n.y + v.camera.cy));
                assert_eq!(*entry, expect, "pixel {px}");
            }
        }
    }

    #[test]
    fn shrinks_to_fit() {
        let v = UndistortedView::plan(&strong(), 8.0, 2048).unwrap();
        assert!(v.camera.width <= 2048 && v.camera.height <= 2048);
        assert!(v.supersample < 8.0 && v.supersample > 1.0);
    }
}
