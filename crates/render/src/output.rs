//! Writing rendered outputs to files: colour PNG (8/16 bit), depth as f32 EXR (mm) and as
//! BOP's 16-bit PNG with a depth scale, masks as 0/255 PNG, normals as EXR. Every file is
//! written under a temporary name and renamed into place, so an interrupted write never
//! leaves a complete-looking file.

use std::path::{Path, PathBuf};

/// An output file that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct OutputError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

fn err(path: &Path, message: impl ToString) -> OutputError {
    OutputError { path: path.to_path_buf(), message: message.to_string() }
}

/// Write a file atomically with `write` (which writes to the temporary path it is given,
/// with the final extension): [`photopose_io::atomic::write_with`].
pub fn write_atomic<F, E>(path: &Path, write: F) -> Result<(), OutputError>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: std::fmt::Display,
{
    photopose_io::atomic::write_with(path, write).map_err(|e| err(path, e.to_string()))
}

/// Save an image as PNG (8 or 16 bit, grey or RGB, as the image is).
pub fn write_png(path: &Path, img: &image::DynamicImage) -> Result<(), OutputError> {
    write_atomic(path, |p| img.save_with_format(p, image::ImageFormat::Png))
}

/// Depth in mm as a single-channel 32-bit float EXR (channel `Z`); 0 where nothing is seen.
pub fn write_depth_exr(path: &Path, width: u32, height: u32, depth_mm: &[f32]) -> Result<(), OutputError> {
    use exr::prelude::*;
    if depth_mm.len() != (width * height) as usize {
        return Err(err(path, "depth buffer does not match the image size"));
    }
    write_atomic(path, |p| {
        let channels = SpecificChannels::build()
            .with_channel("Z")
            .with_pixel_fn(|pos: Vec2<usize>| (depth_mm[pos.y() * width as usize + pos.x()],));
        Image::from_channels((width as usize, height as usize), channels).write().non_parallel().to_file(p)
    })
}

/// Read back a depth EXR written by [`write_depth_exr`].
pub fn read_depth_exr(path: &Path) -> Result<(u32, u32, Vec<f32>), OutputError> {
    use exr::prelude::*;
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .specific_channels()
        .required("Z")
        .collect_pixels(
            |res: Vec2<usize>, _| (res.width(), vec![0.0f32; res.width() * res.height()]),
            |(w, buf): &mut (usize, Vec<f32>), pos: Vec2<usize>, (z,): (f32,)| buf[pos.y() * *w + pos.x()] = z,
        )
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| err(path, e))?;
    let size = img.layer_data.size;
    Ok((size.width() as u32, size.height() as u32, img.layer_data.channel_data.pixels.1))
}

/// Depth as BOP stores it: 16-bit PNG, value = depth_mm / depth_scale (BOP's `depth_scale`
/// from scene_camera.json, e.g. 0.1 for 0.1 mm steps), 0 where nothing is seen. Errors if
/// a depth does not fit in 16 bits at this scale.
pub fn write_depth_png_bop(
    path: &Path,
    width: u32,
    height: u32,
    depth_mm: &[f32],
    depth_scale: f64,
) -> Result<(), OutputError> {
    if !(depth_scale > 0.0) {
        return Err(err(path, format!("depth_scale must be positive, got {depth_scale}")));
    }
    let mut px = Vec::with_capacity(depth_mm.len());
    for &d in depth_mm {
        let v = (d as f64 / depth_scale).round();
        if !(0.0..=65535.0).contains(&v) {
            return Err(err(path, format!("depth {d} mm does not fit 16 bits at depth_scale {depth_scale}")));
        }
        px.push(v as u16);
    }
    let img: image::ImageBuffer<image::Luma<u16>, Vec<u16>> = image::ImageBuffer::from_raw(width, height, px)
        .ok_or_else(|| err(path, "depth buffer does not match the image size"))?;
    write_png(path, &image::DynamicImage::ImageLuma16(img))
}

/// A mask as an 8-bit PNG: 255 inside, 0 outside (BOP's convention).
pub fn write_mask_png(path: &Path, width: u32, height: u32, mask: &[bool]) -> Result<(), OutputError> {
    let px: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    let img =
        image::GrayImage::from_raw(width, height, px).ok_or_else(|| err(path, "mask does not match the image size"))?;
    write_png(path, &image::DynamicImage::ImageLuma8(img))
}

/// Camera-frame normals as a 3-channel f32 EXR (channels `X`, `Y`, `Z`).
pub fn write_normals_exr(path: &Path, width: u32, height: u32, normals: &[[f32; 3]]) -> Result<(), OutputError> {
    use exr::prelude::*;
    write_atomic(path, |p| {
        let channels = SpecificChannels::build().with_channel("X").with_channel("Y").with_channel("Z").with_pixel_fn(
            |pos: Vec2<usize>| {
                let n = normals[pos.y() * width as usize + pos.x()];
                (n[0], n[1], n[2])
            },
        );
        Image::from_channels((width as usize, height as usize), channels).write().non_parallel().to_file(p)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_exr_round_trips_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.exr");
        let depth: Vec<f32> = (0..12).map(|i| if i % 5 == 0 { 0.0 } else { 400.0 + i as f32 * 0.001 }).collect();
        write_depth_exr(&p, 4, 3, &depth).unwrap();
        let (w, h, back) = read_depth_exr(&p).unwrap();
        assert_eq!((w, h), (4, 3));
        assert_eq!(back, depth);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "only d.exr: no temporary left");
    }

    #[test]
    fn bop_depth_png_scale_and_range() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        write_depth_png_bop(&p, 2, 1, &[0.0, 412.34], 0.1).unwrap();
        let img = image::open(&p).unwrap().into_luma16();
        assert_eq!(img.as_raw(), &vec![0u16, 4123]);
        let e = write_depth_png_bop(&p, 1, 1, &[7000.0], 0.1).unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
    }

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        assert!(write_mask_png(&p, 3, 3, &[true; 4]).is_err());
        assert!(!p.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
