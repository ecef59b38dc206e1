//! Contours on a photograph: the CAD outline at a pose, drawn through the calibrated lens.

use glam::DVec2;
use photopose_render::Camera;
use photopose_render::pose::Isometry3;

use crate::RefineError;
use crate::silhouette::{PreparedMesh, Silhouette};

/// Pixels of the part's contour (outer and inner) at `cam_from_model`, at about the
/// photograph's resolution, projected exactly through `camera` (points behind it dropped).
pub fn contour_pixels(
    mesh: &PreparedMesh,
    camera: &Camera,
    cam_from_model: &Isometry3,
) -> Result<Vec<DVec2>, RefineError> {
    // A part reaching behind the camera is refused by the raster below.
    let extent = mesh.projected_extent_px(camera, cam_from_model).unwrap_or(0.0);
    let res = (extent * 1.5).clamp(64.0, 4096.0) as u32;
    let sil = Silhouette::render(mesh, cam_from_model, res, None)?;
    Ok(sil
        .contour(cam_from_model, usize::MAX)
        .iter()
        .filter_map(|p| camera.project(cam_from_model.transform_point(p.model)).ok())
        .collect())
}

/// Draw `points` as dots of `radius` px in `color`.
pub fn draw_points(img: &mut image::RgbImage, points: &[DVec2], color: [u8; 3], radius: f64) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let r = radius.max(0.5);
    let ri = r.ceil() as i64;
    for p in points {
        let (u, v) = (p.x.round() as i64, p.y.round() as i64);
        for dv in -ri..=ri {
            for du in -ri..=ri {
                let (x, y) = (u + du, v + dv);
                if x >= 0 && y >= 0 && x < w && y < h && ((du * du + dv * dv) as f64) <= r * r {
                    img.put_pixel(x as u32, y as u32, image::Rgb(color));
                }
            }
        }
    }
}

/// The photograph with the contour at `before` in grey and at `after` in `color`.
pub fn before_after(
    image: &image::RgbImage,
    mesh: &PreparedMesh,
    camera: &Camera,
    before: &Isometry3,
    after: &Isometry3,
    color: [u8; 3],
) -> Result<image::RgbImage, RefineError> {
    let mut out = image.clone();
    let radius = (f64::from(image.width().max(image.height())) / 1000.0).max(0.5);
    draw_points(&mut out, &contour_pixels(mesh, camera, before)?, [150, 150, 150], radius);
    draw_points(&mut out, &contour_pixels(mesh, camera, after)?, color, radius);
    Ok(out)
}

/// The part's silhouette as an image-sized mask (row-major), through the calibrated lens:
/// each pixel's ray is undistorted and looked up in a virtual view at 2x the part's
/// projected resolution. Pixels whose ray cannot be undistorted are outside.
pub fn silhouette_mask(
    mesh: &PreparedMesh,
    camera: &Camera,
    cam_from_model: &Isometry3,
) -> Result<Vec<bool>, RefineError> {
    let extent = mesh.projected_extent_px(camera, cam_from_model).unwrap_or(0.0);
    let res = (extent * 2.0).clamp(64.0, 4096.0) as u32;
    let sil = Silhouette::render(mesh, cam_from_model, res, None)?;
    let covered = |n: DVec2| {
        let v = (n - sil.origin) * sil.scale;
        sil.covered(v.x.round() as i64, v.y.round() as i64)
    };
    Ok(camera.undistort_image().into_iter().map(|n| n.is_some_and(covered)).collect())
}

/// The part of `image` around `points` (with `margin` px), enlarged (nearest neighbour) so
/// that its longer side is about `size` px: for looking at a small part in a large view.
pub fn zoom(image: &image::RgbImage, points: &[DVec2], margin: f64, size: u32) -> image::RgbImage {
    let (lo, hi) =
        points.iter().fold((DVec2::splat(f64::MAX), DVec2::splat(f64::MIN)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let (w, h) = (f64::from(image.width()), f64::from(image.height()));
    if points.is_empty() {
        return image.clone();
    }
    let x0 = (lo.x - margin).clamp(0.0, w - 1.0) as u32;
    let y0 = (lo.y - margin).clamp(0.0, h - 1.0) as u32;
    let x1 = (hi.x + margin).clamp(f64::from(x0) + 1.0, w) as u32;
    let y1 = (hi.y + margin).clamp(f64::from(y0) + 1.0, h) as u32;
    let crop = image::imageops::crop_imm(image, x0, y0, x1 - x0, y1 - y0).to_image();
    let f = (f64::from(size) / f64::from((x1 - x0).max(y1 - y0))).max(1.0);
    image::imageops::resize(
        &crop,
        (f64::from(crop.width()) * f) as u32,
        (f64::from(crop.height()) * f) as u32,
        image::imageops::FilterType::Nearest,
    )
}
