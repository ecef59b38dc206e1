//! The part's silhouette at a pose, rasterised on the CPU in a virtual pinhole view.
//!
//! The view is the calibrated camera's normalised image plane (x/z, y/z), scaled and cropped
//! to the part's projected bounding box, so its resolution follows the part, not the
//! photograph. Lens distortion is applied afterwards, exactly, to the 3D contour points
//! ([`crate::lines`]), so the silhouette itself never has to be drawn through the lens.

use glam::{DVec2, DVec3};
use photopose_render::mesh::Mesh;
use photopose_render::pose::Isometry3;

use crate::RefineError;

/// Margin around the projected bounding box, in virtual pixels: half-integer, so that the
/// box's extremes (often silhouette edges of CAD parts) fall between pixel centres.
const MARGIN: f64 = 3.5;
/// Nearest depth a bounding-box corner may have, mm.
const NEAR_MM: f64 = 1e-3;

/// Dihedral angle above which a mesh edge is a crease that can show as an image edge.
pub const CREASE_DEG: f64 = 30.0;

/// A crease of the mesh: an edge whose two faces meet at more than [`CREASE_DEG`].
#[derive(Debug, Clone, Copy)]
pub struct Crease {
    /// End points, model frame, mm.
    pub ends: [DVec3; 2],
    /// Unit normals of the two faces, model frame.
    pub normals: [DVec3; 2],
}

/// A mesh prepared for silhouettes: positions in mm, triangles and creases.
#[derive(Debug, Clone)]
pub struct PreparedMesh {
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    bbox: (DVec3, DVec3),
    diameter: f64,
    creases: Vec<Crease>,
    /// Which screen-space winding is a back face to skip: +1 for a closed mesh wound
    /// counter-clockwise from outside (positive volume), -1 for a closed mesh wound the other
    /// way, 0 for an open mesh (whose back faces can show).
    cull: f64,
}

/// Signed volume enclosed by `mesh`, mm³ (negative when it is wound inside out).
fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize].as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// The creases of `mesh` (edges shared by exactly two faces, welded).
fn creases(mesh: &Mesh) -> Vec<Crease> {
    let (pos, ids) = mesh.weld();
    let mut edges: std::collections::HashMap<(u32, u32), Vec<usize>> = std::collections::HashMap::new();
    let mut normals = Vec::with_capacity(mesh.triangles.len());
    for (f, t) in mesh.triangles.iter().enumerate() {
        let v = t.map(|i| ids[i as usize]);
        let [a, b, c] = v.map(|i| pos[i as usize]);
        normals.push((b - a).cross(c - a).normalize_or_zero());
        for k in 0..3 {
            let (p, q) = (v[k], v[(k + 1) % 3]);
            if p != q {
                edges.entry((p.min(q), p.max(q))).or_default().push(f);
            }
        }
    }
    let cos = CREASE_DEG.to_radians().cos();
    let mut out: Vec<Crease> = edges
        .into_iter()
        .filter(|(_, f)| f.len() == 2)
        .filter_map(|((p, q), f)| {
            let (n1, n2) = (normals[f[0]], normals[f[1]]);
            (n1 != DVec3::ZERO && n2 != DVec3::ZERO && n1.dot(n2) < cos)
                .then(|| Crease { ends: [pos[p as usize], pos[q as usize]], normals: [n1, n2] })
        })
        .collect();
    // Deterministic order (the map's is not).
    out.sort_by(|a, b| {
        a.ends[0]
            .to_array()
            .partial_cmp(&b.ends[0].to_array())
            .expect("finite")
            .then(a.ends[1].to_array().partial_cmp(&b.ends[1].to_array()).expect("finite"))
    });
    out
}

impl PreparedMesh {
    /// Prepare `mesh`; refuses a mesh without faces or with non-finite vertices.
    pub fn new(mesh: &Mesh) -> Result<Self, RefineError> {
        if mesh.triangles.is_empty() {
            return Err(RefineError::invalid("mesh", "has no faces"));
        }
        if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
            return Err(RefineError::invalid("mesh", format!("vertex {i} is not finite")));
        }
        let n = mesh.positions.len() as u32;
        if let Some(t) = mesh.triangles.iter().position(|t| t.iter().any(|&v| v >= n)) {
            return Err(RefineError::invalid("mesh", format!("triangle {t} names a vertex beyond {n}")));
        }
        let positions: Vec<DVec3> = mesh.positions.iter().map(|p| p.as_dvec3()).collect();
        let bbox = mesh.bbox();
        let diameter = mesh.diameter();
        if !(diameter > 0.0) {
            return Err(RefineError::invalid("mesh", "has zero extent"));
        }
        Ok(Self {
            positions,
            triangles: mesh.triangles.clone(),
            bbox,
            diameter,
            creases: creases(mesh),
            cull: if mesh.is_closed() { signed_volume(mesh).signum() } else { 0.0 },
        })
    }

    /// Vertex positions, mm.
    pub fn positions(&self) -> &[DVec3] {
        &self.positions
    }

    /// The creases.
    pub fn creases(&self) -> &[Crease] {
        &self.creases
    }

    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Axis-aligned bounding box in the model frame, mm.
    pub fn bbox(&self) -> (DVec3, DVec3) {
        self.bbox
    }

    /// Centre of the bounding box, model frame, mm.
    pub fn centre(&self) -> DVec3 {
        (self.bbox.0 + self.bbox.1) * 0.5
    }

    /// Largest vertex-to-vertex distance, mm.
    pub fn diameter(&self) -> f64 {
        self.diameter
    }

    /// Largest side, px at `camera`'s focal lengths, of the bounding box projected at
    /// `cam_from_model` (pinhole, no distortion); `None` when a corner is not in front of
    /// the camera.
    pub fn projected_extent_px(&self, camera: &photopose_render::Camera, cam_from_model: &Isometry3) -> Option<f64> {
        let corners = self.box_corners(cam_from_model);
        if corners.iter().any(|c| !(c.z > NEAR_MM)) {
            return None;
        }
        let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
        for c in &corners {
            let p = DVec2::new(camera.fx * c.x / c.z, camera.fy * c.y / c.z);
            lo = lo.min(p);
            hi = hi.max(p);
        }
        Some((hi - lo).max_element())
    }

    /// The eight corners of the bounding box in the camera frame.
    pub fn box_corners(&self, cam_from_model: &Isometry3) -> [DVec3; 8] {
        let (lo, hi) = self.bbox;
        std::array::from_fn(|k| {
            let p = DVec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            );
            cam_from_model.transform_point(p)
        })
    }
}

/// One point of the silhouette's contour.
#[derive(Debug, Clone, Copy)]
pub struct ContourPoint {
    /// The surface point at the contour, model frame, mm.
    pub model: DVec3,
    /// Outward unit normal of the contour in normalised image coordinates.
    pub normal: DVec2,
}

/// A rasterised silhouette with depth.
#[derive(Debug, Clone)]
pub struct Silhouette {
    /// Width of the virtual view, px.
    pub width: usize,
    /// Height of the virtual view, px.
    pub height: usize,
    /// Virtual pixels per unit of normalised coordinate.
    pub scale: f64,
    /// Normalised coordinates of virtual pixel (0, 0)'s centre.
    pub origin: DVec2,
    /// 1/z (mm⁻¹) of the nearest surface per pixel; 0 where the part is not.
    pub inv_z: Vec<f32>,
}

impl Silhouette {
    /// Rasterise `mesh` at `cam_from_model` with the longer side of the part's projected box
    /// at about `resolution` virtual pixels, drawing only inside `window` (normalised
    /// coordinates, min and max; for example the photograph's field of view) when given.
    /// Fails when the part's box reaches behind the camera.
    pub fn render(
        mesh: &PreparedMesh,
        cam_from_model: &Isometry3,
        resolution: u32,
        window: Option<(DVec2, DVec2)>,
    ) -> Result<Self, RefineError> {
        let corners = mesh.box_corners(cam_from_model);
        if corners.iter().any(|c| !(c.z > NEAR_MM)) {
            return Err(RefineError::invalid("cam_from_model", "the part's bounding box reaches behind the camera"));
        }
        let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
        for c in &corners {
            let n = DVec2::new(c.x / c.z, c.y / c.z);
            lo = lo.min(n);
            hi = hi.max(n);
        }
        let extent = (hi - lo).max_element().max(1e-12);
        let res = f64::from(resolution.clamp(16, 4096));
        let scale = (res - 2.0 * MARGIN) / extent;
        if let Some((wlo, whi)) = window {
            lo = lo.max(wlo);
            hi = hi.min(whi).max(lo);
        }
        let width = ((hi.x - lo.x) * scale + 2.0 * MARGIN).ceil() as usize + 1;
        let height = ((hi.y - lo.y) * scale + 2.0 * MARGIN).ceil() as usize + 1;
        let origin = lo - DVec2::splat(MARGIN / scale);
        let mut s = Self { width, height, scale, origin, inv_z: vec![0.0; width * height] };
        s.rasterise(mesh, cam_from_model);
        Ok(s)
    }

    fn rasterise(&mut self, mesh: &PreparedMesh, cam_from_model: &Isometry3) {
        let r = glam::DMat3::from_quat(cam_from_model.rotation);
        let t = cam_from_model.translation;
        // (virtual x, virtual y, 1/z) per vertex; 1/z = 0 marks a vertex behind the camera.
        let proj: Vec<[f64; 3]> = mesh
            .positions
            .iter()
            .map(|p| {
                let c = r * *p + t;
                if c.z > NEAR_MM {
                    [(c.x / c.z - self.origin.x) * self.scale, (c.y / c.z - self.origin.y) * self.scale, 1.0 / c.z]
                } else {
                    [0.0, 0.0, 0.0]
                }
            })
            .collect();
        let (w, h) = (self.width as i64, self.height as i64);
        for tri in &mesh.triangles {
            let [a, b, c] = tri.map(|v| proj[v as usize]);
            if a[2] == 0.0 || b[2] == 0.0 || c[2] == 0.0 {
                continue;
            }
            let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            // Counter-clockwise from outside is clockwise on screen (y down): area < 0.
            if area == 0.0 || !area.is_finite() || area * mesh.cull > 0.0 {
                continue;
            }
            let i0 = a[0].min(b[0]).min(c[0]).ceil().max(0.0) as i64;
            let i1 = (a[0].max(b[0]).max(c[0]).floor() as i64).min(w - 1);
            let j0 = a[1].min(b[1]).min(c[1]).ceil().max(0.0) as i64;
            let j1 = (a[1].max(b[1]).max(c[1]).floor() as i64).min(h - 1);
            if i0 > i1 || j0 > j1 {
                continue;
            }
            let inv_area = 1.0 / area;
            // All three edge functions evaluated directly, with a tolerance of a few ulps of
            // the area, so that pixels on an edge two triangles share are never missed by both.
            let tol = -1e-9;
            let edge =
                |p: [f64; 3], q: [f64; 3], x: f64, y: f64| (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0]);
            for j in j0..=j1 {
                let y = j as f64;
                for i in i0..=i1 {
                    let x = i as f64;
                    let w0 = edge(b, c, x, y) * inv_area;
                    let w1 = edge(c, a, x, y) * inv_area;
                    let w2 = edge(a, b, x, y) * inv_area;
                    if w0 < tol || w1 < tol || w2 < tol {
                        continue;
                    }
                    let iz = (w0 * a[2] + w1 * b[2] + w2 * c[2]) as f32;
                    let slot = &mut self.inv_z[(j * w + i) as usize];
                    if iz > *slot {
                        *slot = iz;
                    }
                }
            }
        }
    }

    /// Whether virtual pixel (i, j) shows the part (false outside the view).
    pub fn covered(&self, i: i64, j: i64) -> bool {
        i >= 0
            && j >= 0
            && (i as usize) < self.width
            && (j as usize) < self.height
            && self.inv_z[j as usize * self.width + i as usize] > 0.0
    }

    /// Number of pixels showing the part.
    pub fn area(&self) -> usize {
        self.inv_z.iter().filter(|z| **z > 0.0).count()
    }

    /// Contour points (outer and inner boundaries), at most `max_points`, spread evenly
    /// along the boundary in raster order. Each point is the boundary pixel moved outward by
    /// the mean distance of a 4-connected boundary pixel centre from the true edge
    /// (half the larger normal component), so the contour carries no half-pixel bias.
    pub fn contour(&self, cam_from_model: &Isometry3, max_points: usize) -> Vec<ContourPoint> {
        let mut boundary = Vec::new();
        for j in 0..self.height as i64 {
            for i in 0..self.width as i64 {
                if self.covered(i, j)
                    && (!self.covered(i - 1, j)
                        || !self.covered(i + 1, j)
                        || !self.covered(i, j - 1)
                        || !self.covered(i, j + 1))
                {
                    boundary.push((i, j));
                }
            }
        }
        if boundary.is_empty() || max_points == 0 {
            return Vec::new();
        }
        let step = (boundary.len() as f64 / max_points as f64).max(1.0);
        let model_from_cam = cam_from_model.inverse();
        let mut out = Vec::with_capacity(max_points.min(boundary.len()));
        let mut k = 0.0f64;
        while (k as usize) < boundary.len() {
            let (i, j) = boundary[k as usize];
            k += step;
            let mut g = DVec2::ZERO;
            for dj in -2..=2i64 {
                for di in -2..=2i64 {
                    if self.covered(i + di, j + dj) {
                        g += DVec2::new(di as f64, dj as f64);
                    }
                }
            }
            if g.length_squared() < 1.0 {
                continue; // a one-pixel sliver: no defined normal
            }
            let n = -g.normalize();
            let shift = 0.5 * n.x.abs().max(n.y.abs());
            let at = DVec2::new(i as f64, j as f64) + n * shift;
            let z = 1.0 / f64::from(self.inv_z[j as usize * self.width + i as usize]);
            let xn = self.origin + at / self.scale;
            let cam = DVec3::new(xn.x * z, xn.y * z, z);
            out.push(ContourPoint { model: model_from_cam.transform_point(cam), normal: n });
        }
        out
    }
}

impl Silhouette {
    /// Points on the visible interior creases (both faces towards the camera, unoccluded,
    /// at least two virtual pixels inside the silhouette), about `spacing` virtual pixels
    /// apart, at most `max_points`; normals across the projected crease.
    pub fn crease_points(
        &self,
        mesh: &PreparedMesh,
        cam_from_model: &Isometry3,
        spacing: f64,
        max_points: usize,
    ) -> Vec<ContourPoint> {
        let mut out = Vec::new();
        let to_view = |c: DVec3| (DVec2::new(c.x / c.z, c.y / c.z) - self.origin) * self.scale;
        for cr in &mesh.creases {
            let [a, b] = cr.ends.map(|p| cam_from_model.transform_point(p));
            if !(a.z > NEAR_MM && b.z > NEAR_MM) {
                continue;
            }
            let [n1, n2] = cr.normals.map(|n| cam_from_model.transform_vector(n));
            let mid = (a + b) * 0.5;
            if n1.dot(mid) >= 0.0 || n2.dot(mid) >= 0.0 {
                continue; // a back face: the crease is on the silhouette or hidden
            }
            let (va, vb) = (to_view(a), to_view(b));
            let len = (vb - va).length();
            if len < 1.0 {
                continue;
            }
            let dir = (vb - va) / len;
            let steps = (len / spacing).floor().max(1.0) as usize;
            for k in 0..steps {
                let t = (k as f64 + 0.5) / steps as f64;
                let p = a + (b - a) * t;
                let v = va + (vb - va) * t;
                let (i, j) = (v.x.round() as i64, v.y.round() as i64);
                if !(-2..=2).all(|dj| (-2..=2).all(|di| self.covered(i + di, j + dj))) {
                    continue;
                }
                // Visible: nothing nearer than the crease around its pixel.
                let near = (-1..=1)
                    .flat_map(|dj| (-1..=1).map(move |di| (di, dj)))
                    .map(|(di, dj)| self.inv_z[(j + dj) as usize * self.width + (i + di) as usize])
                    .fold(0.0f32, f32::max);
                if f64::from(near) > (1.0 / p.z) * (1.0 + 2e-3) {
                    continue;
                }
                out.push(ContourPoint { model: cam_from_model.inverse().transform_point(p), normal: dir.perp() });
            }
        }
        if out.len() > max_points {
            let step = out.len() as f64 / max_points as f64;
            out = (0..max_points).map(|k| out[(k as f64 * step) as usize]).collect();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn cube(half: f32) -> Mesh {
        Mesh::cuboid(glam::Vec3::splat(-half), glam::Vec3::splat(half))
    }

    #[test]
    fn a_fronto_parallel_cube_fills_its_square_and_its_contour_lies_on_the_edges() {
        let mesh = PreparedMesh::new(&cube(10.0)).unwrap();
        // Off the axis by a fraction of a pixel so that no pixel centre lies on an edge.
        let (ox, oy) = (0.0137, -0.0291);
        let pose = Isometry3::from_translation(DVec3::new(ox, oy, 200.0));
        let s = Silhouette::render(&mesh, &pose, 200, None).unwrap();
        // The front face spans x/z in [-10/190, 10/190]; the back face is hidden inside it.
        let side = 20.0 / 190.0 * s.scale;
        let area = s.area() as f64;
        assert!((area - side * side).abs() < 4.0 * side, "area {area} vs {}", side * side);
        let pts = s.contour(&pose, 400);
        assert!(pts.len() > 100);
        for p in &pts {
            let c = pose.transform_point(p.model);
            let n = DVec2::new((c.x - ox) / c.z, (c.y - oy) / c.z);
            let edge = 10.0 / 190.0;
            let corner = 5.0 / s.scale;
            if n.x.abs() > edge - corner && n.y.abs() > edge - corner {
                continue; // the normal of a corner is diagonal
            }
            // On the square's boundary to a fraction of a virtual pixel, normal outward.
            let d = (n.x.abs() - edge).abs().min((n.y.abs() - edge).abs());
            assert!(d * s.scale < 0.5, "{} px off at {n} normal {}", d * s.scale, p.normal);
            assert!(p.normal.dot(n) > 0.0);
            assert!((c.z - 190.0).abs() < 1e-6 || (c.z - 210.0).abs() < 25.0);
        }
    }

    #[test]
    fn a_part_behind_the_camera_is_refused_and_no_faces_is_an_error() {
        let mesh = PreparedMesh::new(&cube(10.0)).unwrap();
        let pose = Isometry3::new(DQuat::IDENTITY, DVec3::new(0.0, 0.0, 5.0));
        assert!(Silhouette::render(&mesh, &pose, 100, None).is_err());
        let empty = Mesh::default();
        let e = PreparedMesh::new(&empty).unwrap_err().to_string();
        assert!(e.contains("mesh") && e.contains("no faces"), "{e}");
    }
}
