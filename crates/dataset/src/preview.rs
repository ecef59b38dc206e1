//! A contact sheet of a dataset: thumbnails in a grid, each captioned with its id, artefact,
//! split and six values, with the projected model origin marked.

use std::path::Path;

use image::RgbImage;
use plotters::prelude::*;

use crate::DatasetError;
use crate::store::{Split, Store, write_atomic};

/// Render up to `max` samples (evenly spread over the dataset) into one PNG at `out`.
pub fn contact_sheet(
    store: &Store,
    out: &Path,
    max: usize,
    columns: usize,
    thumb_width: u32,
) -> Result<usize, DatasetError> {
    let m = store.manifest()?;
    let labels = store.labels()?;
    if labels.is_empty() {
        return Err(DatasetError::Config { path: store.dir.clone(), message: "no complete samples to preview".into() });
    }
    let step = (labels.len() as f64 / max.max(1) as f64).max(1.0);
    let picked: Vec<_> = (0..labels.len().min(max)).map(|i| &labels[(i as f64 * step) as usize]).collect();
    let cols = columns.max(1).min(picked.len());
    let rows = picked.len().div_ceil(cols);
    let th = (thumb_width as f64 * m.camera.height as f64 / m.camera.width as f64).round() as u32;
    let caption = 46;
    let (w, h) = (cols as u32 * thumb_width, rows as u32 * (th + caption));
    let mut sheet = RgbImage::from_pixel(w, h, image::Rgb([24, 24, 28]));
    let scale = thumb_width as f64 / m.camera.width as f64;
    let mut marks = Vec::new();
    for (k, l) in picked.iter().enumerate() {
        let path = store.dir.join(&l.image);
        let img = image::open(&path).map_err(|e| DatasetError::Io { path: path.clone(), message: e.to_string() })?;
        let thumb = img.resize_exact(thumb_width, th, image::imageops::FilterType::Triangle).to_rgb8();
        let (x0, y0) = ((k % cols) as u32 * thumb_width, (k / cols) as u32 * (th + caption));
        image::imageops::overlay(&mut sheet, &thumb, x0 as i64, y0 as i64);
        // The model origin, projected (pinhole part of the camera is enough for a marker).
        let t = l.cam_from_model.translation;
        let (u, v) = (m.camera.fx * t.x / t.z + m.camera.cx, m.camera.fy * t.y / t.z + m.camera.cy);
        marks.push((x0 as f64 + u * scale, y0 as f64 + v * scale, x0, y0 + th, *l));
    }
    {
        let root = BitMapBackend::with_buffer(sheet.as_mut(), (w, h)).into_drawing_area();
        let font = ("sans-serif", 12).into_font().color(&RGBColor(230, 230, 230));
        for (u, v, x0, y0, l) in &marks {
            let c = (*u as i32, *v as i32);
            root.draw(&Cross::new(c, 5, ShapeStyle::from(&RGBColor(255, 80, 40)).stroke_width(2)))
                .map_err(|e| DatasetError::Io { path: out.to_path_buf(), message: e.to_string() })?;
            let s = &l.six;
            let split = if l.split == Split::Val { "val" } else { "train" };
            let lines = [
                format!("#{} {} ({split}) vis {:.2}", l.id, l.artefact, l.visib_fract),
                format!("x {:.1} y {:.1} z {:.1} mm", s.x, s.y, s.z),
                format!("pitch {:.1} roll {:.1} yaw {:.1} deg", s.pitch, s.roll, s.yaw),
            ];
            for (i, t) in lines.iter().enumerate() {
                root.draw(&Text::new(t.clone(), (*x0 as i32 + 4, *y0 as i32 + 3 + 14 * i as i32), font.clone()))
                    .map_err(|e| DatasetError::Io { path: out.to_path_buf(), message: e.to_string() })?;
            }
        }
        root.present().map_err(|e| DatasetError::Io { path: out.to_path_buf(), message: e.to_string() })?;
    }
    let mut png = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb8(sheet)
        .write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| DatasetError::Io { path: out.to_path_buf(), message: e.to_string() })?;
    write_atomic(out, png.get_ref())?;
    Ok(picked.len())
}
