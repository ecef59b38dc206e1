//! Prediction overlays like the paper's Figure 8: the CAD model's feature edges projected at
//! the predicted pose (and at the true pose when known), the centre of mass and the model
//! axes, drawn over the photograph.

use std::path::Path;

use glam::DVec3;
use photopose_render::Camera;
use photopose_render::mesh::Mesh;
use photopose_render::pose::Isometry3;
use plotters::prelude::*;

use crate::NetError;

/// Edges where the surface folds by more than `crease_deg` (or open edges).
pub fn feature_edges(mesh: &Mesh, crease_deg: f64) -> Vec<(DVec3, DVec3)> {
    use std::collections::HashMap;
    type Key = (u32, u32, u32);
    let key = |p: glam::Vec3| -> Key { (p.x.to_bits(), p.y.to_bits(), p.z.to_bits()) };
    // Per undirected edge: its ends and the normals of the faces that share it.
    let mut edges: HashMap<(Key, Key), (DVec3, DVec3, Vec<DVec3>)> = HashMap::new();
    for t in &mesh.triangles {
        let v = t.map(|i| mesh.positions[i as usize]);
        let n = (v[1] - v[0]).cross(v[2] - v[0]).as_dvec3().normalize_or_zero();
        for k in 0..3 {
            let (a, b) = (v[k], v[(k + 1) % 3]);
            let (ka, kb) = (key(a), key(b));
            let id = if ka < kb { (ka, kb) } else { (kb, ka) };
            edges.entry(id).or_insert_with(|| (a.as_dvec3(), b.as_dvec3(), vec![])).2.push(n);
        }
    }
    let cos = crease_deg.to_radians().cos();
    edges.into_values().filter(|(_, _, ns)| ns.len() != 2 || ns[0].dot(ns[1]) < cos).map(|(a, b, _)| (a, b)).collect()
}

/// What an overlay draws of a part: its feature edges (folds over 30 degrees), and its
/// axes at the centre of mass (the bounding-box centre of an open mesh), 0.3 diameters long.
pub struct PartOutline {
    edges: Vec<(DVec3, DVec3)>,
    centre_of_mass: DVec3,
    axis_mm: f64,
}

impl PartOutline {
    /// The outline of `mesh` (model frame, mm).
    pub fn new(mesh: &Mesh) -> Self {
        let props = mesh.properties();
        let centre_of_mass = match props.center_of_mass {
            Some(c) => DVec3::from(c),
            None => {
                let (lo, hi) = mesh.bbox();
                (lo + hi) * 0.5
            }
        };
        Self { edges: feature_edges(mesh, 30.0), centre_of_mass, axis_mm: 0.3 * props.diameter }
    }

    /// Draw the outline at `predicted` (orange, with axes) and at `truth` (green) over
    /// `image`, and write it to `out` (PNG, atomically). `camera` must be the camera of
    /// `image` (scale the bundle's with [`Camera::scaled`]).
    pub fn draw(
        &self,
        image: &image::DynamicImage,
        camera: &Camera,
        predicted: &Isometry3,
        truth: Option<&Isometry3>,
        out: &Path,
    ) -> Result<(), NetError> {
        draw_overlay(image, camera, &self.edges, self.centre_of_mass, self.axis_mm, predicted, truth, out)
            .map_err(|e| NetError::file(out, e))
    }
}

#[allow(clippy::too_many_arguments)]
fn draw_overlay(
    image: &image::DynamicImage,
    camera: &Camera,
    edges: &[(DVec3, DVec3)],
    centre_of_mass: DVec3,
    axis_mm: f64,
    predicted: &Isometry3,
    truth: Option<&Isometry3>,
    out: &Path,
) -> Result<(), String> {
    let mut rgb = image.to_rgb8();
    let (w, h) = rgb.dimensions();
    {
        let root = BitMapBackend::with_buffer(rgb.as_mut(), (w, h)).into_drawing_area();
        let px = |pose: &Isometry3, p: DVec3| -> Option<(i32, i32)> {
            let uv = camera.project(pose.transform_point(p)).ok()?;
            uv.is_finite().then_some((uv.x.round() as i32, uv.y.round() as i32))
        };
        let draw_pose = |pose: &Isometry3, colour: RGBColor, width: u32| -> Result<(), String> {
            for (a, b) in edges {
                if let (Some(pa), Some(pb)) = (px(pose, *a), px(pose, *b)) {
                    root.draw(&PathElement::new(vec![pa, pb], ShapeStyle::from(&colour).stroke_width(width)))
                        .map_err(|e| e.to_string())?;
                }
            }
            Ok(())
        };
        if let Some(t) = truth {
            draw_pose(t, RGBColor(60, 220, 60), 1)?;
        }
        draw_pose(predicted, RGBColor(255, 140, 0), 2)?;
        if let Some(c) = px(predicted, centre_of_mass) {
            for (axis, col) in [(DVec3::X, RED), (DVec3::Y, GREEN), (DVec3::Z, BLUE)] {
                if let Some(e) = px(predicted, centre_of_mass + axis * axis_mm) {
                    root.draw(&PathElement::new(vec![c, e], ShapeStyle::from(&col).stroke_width(3)))
                        .map_err(|e| e.to_string())?;
                }
            }
            root.draw(&Circle::new(c, 5, ShapeStyle::from(&WHITE).filled())).map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    let mut png = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb8(rgb).write_to(&mut png, image::ImageFormat::Png).map_err(|e| e.to_string())?;
    photopose_dataset::store::write_atomic(out, png.get_ref()).map_err(|e| e.to_string())
}
