//! Triangle meshes in millimetres: the in-memory type, derived properties (bounding box,
//! BOP diameter, area, volume, centre of mass, closedness) and crease-angle normals.
//! File import (STL, OBJ, PLY, glTF) is [`load_mesh`].

mod load;

pub use load::{LoadOptions, LoadReport, MeshFormat, Units, load_mesh};

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use glam::{DVec3, Vec2, Vec3};
use serde::Serialize;

/// What went wrong with a mesh file.
#[derive(Debug, thiserror::Error)]
pub enum MeshErrorKind {
    /// The file could not be read.
    #[error("cannot read: {0}")]
    Io(String),
    /// The file's syntax or structure is wrong.
    #[error("{0}")]
    Parse(String),
    /// No triangles.
    #[error("the mesh has no triangles")]
    Empty,
    /// A coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite { vertex: usize },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but there are only {count} vertices")]
    IndexOutOfRange { face: usize, index: u64, count: usize },
    /// A binary STL shorter or longer than its triangle count says.
    #[error(
        "truncated binary STL: the header announces {triangles} triangles ({expected} bytes) but the file has {actual} bytes"
    )]
    TruncatedStl { triangles: u64, expected: u64, actual: u64 },
    /// The mesh exceeds the configured size limit.
    #[error("too large: {0}")]
    TooLarge(String),
    /// A path or URI the file names (glTF buffer or image, OBJ `mtllib` or `map_Kd`) that
    /// points outside the file's folder or to the network.
    #[error("refusing `{0}`: files a mesh names must be relative paths inside the mesh's folder")]
    UnsafeUri(String),
    /// A feature of the format photopose does not read.
    #[error("unsupported: {0}")]
    Unsupported(String),
}

/// A mesh error, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct MeshError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub kind: MeshErrorKind,
}

/// A surface material (metallic-roughness PBR, as glTF defines it).
#[derive(Debug, Clone)]
pub struct Material {
    /// Name from the file, if any.
    pub name: String,
    /// Linear RGBA base colour factor.
    pub base_color: [f32; 4],
    /// Base-colour texture (sRGB-encoded RGBA8, as stored in the file), sampled with the
    /// mesh's UVs (glTF convention: v = 0 at the top row of the image).
    pub base_color_texture: Option<Arc<image::RgbaImage>>,
    /// Metalness factor, 0..1.
    pub metallic: f32,
    /// Perceptual roughness factor, 0..1.
    pub roughness: f32,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            name: String::new(),
            base_color: [0.8, 0.8, 0.8, 1.0],
            base_color_texture: None,
            metallic: 0.0,
            roughness: 0.5,
        }
    }
}

/// A contiguous run of triangles sharing one material.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Group {
    /// First triangle.
    pub start: u32,
    /// Number of triangles.
    pub count: u32,
    /// Index into [`Mesh::materials`].
    pub material: usize,
}

/// An indexed triangle mesh in millimetres (model frame).
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// Vertex positions, mm.
    pub positions: Vec<Vec3>,
    /// Per-vertex unit normals, when known.
    pub normals: Option<Vec<Vec3>>,
    /// Per-vertex texture coordinates (glTF convention), when every part has them.
    pub uvs: Option<Vec<Vec2>>,
    /// Per-vertex linear RGBA colours, when present.
    pub colors: Option<Vec<[f32; 4]>>,
    /// Triangles (counter-clockwise seen from outside).
    pub triangles: Vec<[u32; 3]>,
    /// Material runs covering every triangle in order.
    pub groups: Vec<Group>,
    /// Materials referenced by `groups`.
    pub materials: Vec<Material>,
}

/// Where to put the model origin when recentring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// Centre of the axis-aligned bounding box.
    BboxCentre,
    /// Centre of mass of the enclosed volume (uniform density); needs a closed mesh.
    CentreOfMass,
}

/// Derived geometric properties of a mesh.
#[derive(Debug, Clone, Serialize)]
pub struct MeshProperties {
    /// Number of triangles.
    pub triangles: usize,
    /// Number of vertices (as stored).
    pub vertices: usize,
    /// Distinct vertex positions.
    pub unique_positions: usize,
    /// Bounding box minimum, mm.
    pub bbox_min: [f64; 3],
    /// Bounding box maximum, mm.
    pub bbox_max: [f64; 3],
    /// Bounding box extent, mm.
    pub size: [f64; 3],
    /// Largest distance between two vertices (BOP's diameter), mm.
    pub diameter: f64,
    /// Surface area, mm^2.
    pub area: f64,
    /// Whether every edge is shared by exactly two consistently oriented triangles.
    pub closed: bool,
    /// Edges used by only one triangle.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles, or twice in the same direction.
    pub bad_edges: usize,
    /// Enclosed volume, mm^3 (closed meshes only).
    pub volume: Option<f64>,
    /// Centre of mass, mm (closed meshes only).
    pub center_of_mass: Option<[f64; 3]>,
    /// Whether the triangles wind inwards (negative signed volume).
    pub inward: bool,
}

impl Mesh {
    /// A closed axis-aligned box from corner `lo` to corner `hi` (mm): 12 triangles wound
    /// outwards, one group and a default material. For tests and benches.
    pub fn cuboid(lo: Vec3, hi: Vec3) -> Mesh {
        let corner = |k: usize| {
            Vec3::new(
                if matches!(k, 1 | 2 | 5 | 6) { hi.x } else { lo.x },
                if matches!(k, 2 | 3 | 6 | 7) { hi.y } else { lo.y },
                if k >= 4 { hi.z } else { lo.z },
            )
        };
        let triangles = vec![
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ];
        Mesh {
            positions: (0..8).map(corner).collect(),
            triangles,
            groups: vec![Group { start: 0, count: 12, material: 0 }],
            materials: vec![Material::default()],
            ..Default::default()
        }
    }

    /// A closed UV sphere about the origin: `slices` meridians, `stacks` bands (poles at
    /// +-z), `2 * slices * (stacks - 1)` triangles wound outwards, UVs (longitude,
    /// colatitude) in [0, 1], one group and a default material. For tests and benches.
    pub fn uv_sphere(radius: f32, slices: u32, stacks: u32) -> Mesh {
        let (slices, stacks) = (slices.max(3), stacks.max(2));
        let mut positions = vec![Vec3::new(0.0, 0.0, radius)];
        let mut uvs = vec![Vec2::new(0.5, 0.0)];
        for i in 1..stacks {
            let th = std::f32::consts::PI * i as f32 / stacks as f32;
            for j in 0..slices {
                let ph = std::f32::consts::TAU * j as f32 / slices as f32;
                positions.push(radius * Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
                uvs.push(Vec2::new(j as f32 / slices as f32, i as f32 / stacks as f32));
            }
        }
        positions.push(Vec3::new(0.0, 0.0, -radius));
        uvs.push(Vec2::new(0.5, 1.0));
        let last = positions.len() as u32 - 1;
        let ring = |i: u32, j: u32| 1 + (i - 1) * slices + j % slices;
        let mut triangles = Vec::new();
        for j in 0..slices {
            triangles.push([0, ring(1, j), ring(1, j + 1)]);
            triangles.push([last, ring(stacks - 1, j + 1), ring(stacks - 1, j)]);
        }
        for i in 1..stacks - 1 {
            for j in 0..slices {
                let (a, b, c, d) = (ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1));
                triangles.extend([[a, c, b], [b, c, d]]);
            }
        }
        let count = triangles.len() as u32;
        Mesh {
            positions,
            uvs: Some(uvs),
            triangles,
            groups: vec![Group { start: 0, count, material: 0 }],
            materials: vec![Material::default()],
            ..Default::default()
        }
    }

    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Axis-aligned bounding box (min, max) in mm.
    pub fn bbox(&self) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in &self.positions {
            lo = lo.min(p.as_dvec3());
            hi = hi.max(p.as_dvec3());
        }
        (lo, hi)
    }

    /// The distinct vertex positions and, for each vertex, the index of its position.
    ///
    /// Vertices closer than 1e-6 of the bounding-box diagonal are one position (files store
    /// the same corner with float noise, and split vertices for UVs or normals), found with
    /// a hash grid so the cost is linear.
    pub fn weld(&self) -> (Vec<DVec3>, Vec<u32>) {
        let (lo, hi) = self.bbox();
        let eps = ((hi - lo).length() * 1e-6).max(f64::MIN_POSITIVE);
        // Cells are 2 eps wide: a point's neighbours within eps lie in its own cell or in the
        // cell across the nearer face on each axis, 8 cells in all.
        let width = 2.0 * eps;
        // Each cell holds the first unique position that fell in it; later ones chain on
        // through `next` (chains are short).
        let mut grid: rustc_hash::FxHashMap<[i64; 3], u32> = rustc_hash::FxHashMap::default();
        grid.reserve(self.positions.len());
        let mut next: Vec<u32> = Vec::new();
        let mut unique: Vec<DVec3> = Vec::new();
        let mut ids = Vec::with_capacity(self.positions.len());
        for p in &self.positions {
            let p = p.as_dvec3();
            let f = (p - lo) / width;
            let c = f.floor().as_i64vec3().to_array();
            let side = (f - f.floor()).to_array().map(|t| if t < 0.5 { -1 } else { 1 });
            let mut found = None;
            'search: for dx in [0, side[0]] {
                for dy in [0, side[1]] {
                    for dz in [0, side[2]] {
                        let mut at = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]).copied();
                        while let Some(id) = at {
                            if (unique[id as usize] - p).length() <= eps {
                                found = Some(id);
                                break 'search;
                            }
                            at = (next[id as usize] != u32::MAX).then_some(next[id as usize]);
                        }
                    }
                }
            }
            let id = found.unwrap_or_else(|| {
                let id = unique.len() as u32;
                unique.push(p);
                next.push(grid.insert(c, id).unwrap_or(u32::MAX));
                id
            });
            ids.push(id);
        }
        (unique, ids)
    }

    /// Largest distance between two vertices, mm (the BOP toolkit's model diameter).
    ///
    /// Exact: a branch-and-bound over all pairs, sorted by distance from the centroid, so
    /// typical meshes need a small fraction of the n^2 pairs.
    pub fn diameter(&self) -> f64 {
        let (pts, _) = self.weld();
        diameter_of(&pts)
    }

    /// Whether every edge is shared by exactly two consistently oriented triangles (on the
    /// welded topology): the cheap part of [`Mesh::properties`].
    pub fn is_closed(&self) -> bool {
        let (_, ids) = self.weld();
        let tri: Vec<[u32; 3]> = self.triangles.iter().map(|t| t.map(|i| ids[i as usize])).collect();
        !tri.is_empty() && edge_defects(&tri) == (0, 0)
    }

    /// Every geometric property at once.
    pub fn properties(&self) -> MeshProperties {
        let (lo, hi) = self.bbox();
        let (pts, ids) = self.weld();
        let tri: Vec<[u32; 3]> =
            self.triangles.iter().map(|t| [ids[t[0] as usize], ids[t[1] as usize], ids[t[2] as usize]]).collect();
        let (boundary, bad) = edge_defects(&tri);
        let closed = boundary == 0 && bad == 0 && !tri.is_empty();
        // Area, signed volume and first moments, about the bbox centre for precision.
        let c = (lo + hi) * 0.5;
        let (mut area, mut vol6, mut moment) = (0.0f64, 0.0f64, DVec3::ZERO);
        for t in &tri {
            let (a, b, d) = (pts[t[0] as usize] - c, pts[t[1] as usize] - c, pts[t[2] as usize] - c);
            area += 0.5 * (b - a).cross(d - a).length();
            let v = a.dot(b.cross(d));
            vol6 += v;
            moment += (a + b + d) * v; // tetra (0, a, b, d): centroid (a+b+d)/4, volume v/6
        }
        let volume = vol6 / 6.0;
        let (volume_out, com) = if closed && volume.abs() > 0.0 {
            (Some(volume.abs()), Some((moment / (4.0 * vol6) + c).to_array()))
        } else {
            (None, None)
        };
        MeshProperties {
            triangles: self.triangles.len(),
            vertices: self.positions.len(),
            unique_positions: pts.len(),
            bbox_min: lo.to_array(),
            bbox_max: hi.to_array(),
            size: (hi - lo).to_array(),
            diameter: diameter_of(&pts),
            area,
            closed,
            boundary_edges: boundary,
            bad_edges: bad,
            volume: volume_out,
            center_of_mass: com,
            inward: closed && volume < 0.0,
        }
    }

    /// Translate the mesh so that `origin` is at (0, 0, 0). Returns the translation applied
    /// (`recentred_from_original`); errors when the centre of mass is asked of an open mesh.
    pub fn recentre(&mut self, origin: Origin) -> Result<DVec3, photopose_io::Invalid> {
        let centre = match origin {
            Origin::BboxCentre => {
                let (lo, hi) = self.bbox();
                (lo + hi) * 0.5
            }
            Origin::CentreOfMass => {
                let p = self.properties();
                let open =
                    || photopose_io::Invalid::new("origin", "the mesh is not closed, so it has no centre of mass");
                DVec3::from_array(p.center_of_mass.ok_or_else(open)?)
            }
        };
        let shift = -centre;
        for p in &mut self.positions {
            *p = (p.as_dvec3() + shift).as_vec3();
        }
        Ok(shift)
    }

    /// Scale positions by `s` (unit conversion).
    pub fn scale(&mut self, s: f64) {
        for p in &mut self.positions {
            *p = (p.as_dvec3() * s).as_vec3();
        }
    }

    /// Replace the normals with area-weighted vertex normals that average only faces within
    /// `crease_deg` of each other, splitting vertices along sharper edges (so CAD edges stay
    /// sharp). Vertices that share a position are smoothed across (UV seams do not crease).
    pub fn compute_normals(&mut self, crease_deg: f64) {
        let (_, ids) = self.weld();
        let face_n: Vec<DVec3> = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].as_dvec3());
                (b - a).cross(c - a)
            })
            .collect();
        // Faces incident to each welded position.
        let n_welded = ids.iter().copied().max().map_or(0, |m| m as usize + 1);
        let mut start = vec![0u32; n_welded + 1];
        for t in &self.triangles {
            for &v in t {
                start[ids[v as usize] as usize + 1] += 1;
            }
        }
        for i in 0..n_welded {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut incident = vec![0u32; self.triangles.len() * 3];
        for (f, t) in self.triangles.iter().enumerate() {
            for &v in t {
                let w = ids[v as usize] as usize;
                incident[fill[w] as usize] = f as u32;
                fill[w] += 1;
            }
        }
        let cos_crease = crease_deg.to_radians().cos();
        let unit = |v: DVec3| if v.length_squared() > 0.0 { v.normalize() } else { DVec3::Z };
        let mut new_index: HashMap<(u32, [i32; 3]), u32> = HashMap::new();
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut uvs = self.uvs.as_ref().map(|_| Vec::new());
        let mut colors = self.colors.as_ref().map(|_| Vec::new());
        let mut triangles = Vec::with_capacity(self.triangles.len());
        for (f, t) in self.triangles.iter().enumerate() {
            let nf = unit(face_n[f]);
            let mut out = [0u32; 3];
            for (k, &v) in t.iter().enumerate() {
                let w = ids[v as usize] as usize;
                let mut acc = DVec3::ZERO;
                for &g in &incident[start[w] as usize..start[w + 1] as usize] {
                    let ng = face_n[g as usize];
                    if unit(ng).dot(nf) >= cos_crease {
                        acc += ng;
                    }
                }
                let n = if acc.length_squared() > 0.0 { acc.normalize() } else { nf };
                let q = (n * 1e6).round().as_ivec3().to_array();
                out[k] = *new_index.entry((v, q)).or_insert_with(|| {
                    positions.push(self.positions[v as usize]);
                    normals.push(n.as_vec3());
                    if let (Some(dst), Some(src)) = (uvs.as_mut(), self.uvs.as_ref()) {
                        dst.push(src[v as usize]);
                    }
                    if let (Some(dst), Some(src)) = (colors.as_mut(), self.colors.as_ref()) {
                        dst.push(src[v as usize]);
                    }
                    (positions.len() - 1) as u32
                });
            }
            triangles.push(out);
        }
        self.positions = positions;
        self.normals = Some(normals);
        self.uvs = uvs;
        self.colors = colors;
        self.triangles = triangles;
    }
}

/// (boundary edges, bad edges) of a triangle list: an undirected edge is fine when used once
/// in each direction, a boundary when used once, bad otherwise (non-manifold or flipped).
fn edge_defects(tri: &[[u32; 3]]) -> (usize, usize) {
    use rayon::prelude::*;
    // Every directed edge as (low vertex, high vertex, direction bit), sorted: the uses of
    // one undirected edge are then adjacent. Vertex indices are below 2^31 (the vertex limit).
    let mut keys: Vec<u64> = tri
        .par_iter()
        .flat_map_iter(|t| {
            (0..3).map(move |k| {
                let (a, b) = (t[k] as u64, t[(k + 1) % 3] as u64);
                (a.min(b) << 32) | (a.max(b) << 1) | (a > b) as u64
            })
        })
        .collect();
    keys.par_sort_unstable();
    let (mut boundary, mut bad) = (0usize, 0usize);
    for run in keys.chunk_by(|x, y| x >> 1 == y >> 1) {
        let back = run.iter().filter(|k| *k & 1 == 1).count();
        match (run.len() - back, back) {
            (1, 1) => {}
            (1, 0) | (0, 1) => boundary += 1,
            _ => bad += 1,
        }
    }
    (boundary, bad)
}

/// Exact diameter of a point set by branch and bound.
fn diameter_of(pts: &[DVec3]) -> f64 {
    if pts.len() < 2 {
        return 0.0;
    }
    let centroid = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    let mut order: Vec<(f64, DVec3)> = pts.iter().map(|p| ((*p - centroid).length(), *p)).collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut best2 = 0.0f64;
    for i in 0..order.len() {
        let (ri, pi) = order[i];
        // No later pair can beat the best: |pi - pj| <= ri + rj <= ri + r0.
        if ri + order[0].0 <= best2.sqrt() {
            break;
        }
        for &(rj, pj) in &order[i + 1..] {
            if ri + rj <= best2.sqrt() {
                break;
            }
            let d2 = (pi - pj).length_squared();
            if d2 > best2 {
                best2 = d2;
            }
        }
    }
    best2.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uv_sphere_is_closed_outward_and_round() {
        let m = Mesh::uv_sphere(10.0, 64, 33);
        assert_eq!(m.triangles.len(), 2 * 64 * 32);
        let p = m.properties();
        assert!(p.closed, "closed");
        // Outward winding gives a positive volume, a little under the sphere's.
        let v = p.volume.unwrap();
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * 1000.0;
        assert!(v > 0.98 * sphere && v < sphere, "volume {v} vs {sphere}");
    }

    /// A closed axis-aligned box from (0,0,0) to (a,b,c), outward winding.
    pub(crate) fn cuboid(a: f32, b: f32, c: f32) -> Mesh {
        Mesh::cuboid(Vec3::ZERO, Vec3::new(a, b, c))
    }

    #[test]
    fn cuboid_properties_by_hand() {
        let m = cuboid(10.0, 20.0, 30.0);
        let p = m.properties();
        assert!(p.closed && !p.inward && m.is_closed());
        assert!((p.volume.unwrap() - 6000.0).abs() < 1e-9);
        assert!((p.area - 2.0 * (200.0 + 300.0 + 600.0)).abs() < 1e-9);
        assert!((p.diameter - (100.0f64 + 400.0 + 900.0).sqrt()).abs() < 1e-9);
        let com = p.center_of_mass.unwrap();
        assert!((DVec3::from_array(com) - DVec3::new(5.0, 10.0, 15.0)).length() < 1e-9);
    }

    #[test]
    fn open_mesh_has_no_volume() {
        let mut m = cuboid(1.0, 1.0, 1.0);
        m.triangles.pop();
        let p = m.properties();
        assert!(!p.closed && !m.is_closed());
        assert_eq!(p.boundary_edges, 3);
        assert!(p.volume.is_none() && p.center_of_mass.is_none());
        assert!(m.clone().recentre(Origin::CentreOfMass).is_err());
    }

    #[test]
    fn inverted_winding_is_reported() {
        let mut m = cuboid(1.0, 2.0, 3.0);
        for t in &mut m.triangles {
            t.swap(1, 2);
        }
        let p = m.properties();
        assert!(p.closed && p.inward);
        assert!((p.volume.unwrap() - 6.0).abs() < 1e-9);
    }

    #[test]
    fn crease_normals_keep_box_edges_sharp() {
        let mut m = cuboid(1.0, 1.0, 1.0);
        m.compute_normals(30.0);
        // 6 faces x 4 corners, each with its face normal.
        assert_eq!(m.positions.len(), 24);
        let n = m.normals.as_ref().unwrap();
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| m.positions[i as usize]);
            let face = (b - a).cross(c - a).normalize();
            for &i in t {
                assert!((n[i as usize] - face).length() < 1e-6);
            }
        }
        // With a crease above 90 degrees every corner is smoothed.
        let mut s = cuboid(1.0, 1.0, 1.0);
        s.compute_normals(100.0);
        assert_eq!(s.positions.len(), 8);
    }

    #[test]
    fn recentre_bbox() {
        let mut m = cuboid(10.0, 20.0, 30.0);
        let shift = m.recentre(Origin::BboxCentre).unwrap();
        assert_eq!(shift, DVec3::new(-5.0, -10.0, -15.0));
        let (lo, hi) = m.bbox();
        assert_eq!(lo + hi, DVec3::ZERO);
    }

    #[test]
    fn diameter_matches_brute_force() {
        let mut pts = Vec::new();
        let mut s = 12345u64;
        for _ in 0..500 {
            let mut r = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64
            };
            pts.push(DVec3::new(r() * 10.0, r() * 3.0, r()));
        }
        let mut brute = 0.0f64;
        for a in &pts {
            for b in &pts {
                brute = brute.max((*a - *b).length());
            }
        }
        assert_eq!(diameter_of(&pts), brute);
    }
}
