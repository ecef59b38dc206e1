//! Mesh import: STL (binary and ASCII), OBJ/MTL, PLY (ASCII, binary LE and BE), glTF 2.0
//! (.gltf and .glb). Everything is converted to millimetres and validated.

use std::io::Cursor;
use std::path::Path;

use photopose_io::{limits, paths};
use std::sync::Arc;

use glam::{Mat4, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::{Group, Material, Mesh, MeshError, MeshErrorKind};

/// Length unit of a mesh file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Millimetres (STL, OBJ and PLY default).
    Mm,
    /// Centimetres.
    Cm,
    /// Metres (glTF, per its specification).
    M,
    /// Inches.
    In,
}

impl std::str::FromStr for Units {
    type Err = String;
    /// `mm`, `cm`, `m` or `in` (and their long names).
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s).ok_or_else(|| format!("unknown unit `{s}` (mm, cm, m, in)"))
    }
}

impl Units {
    /// Millimetres per unit.
    pub fn to_mm(self) -> f64 {
        match self {
            Units::Mm => 1.0,
            Units::Cm => 10.0,
            Units::M => 1000.0,
            Units::In => 25.4,
        }
    }
    /// Parse `mm`, `cm`, `m` or `in`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "mm" | "millimetre" | "millimeter" => Some(Units::Mm),
            "cm" => Some(Units::Cm),
            "m" | "metre" | "meter" => Some(Units::M),
            "in" | "inch" | "inches" => Some(Units::In),
            _ => None,
        }
    }
}

/// Mesh file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MeshFormat {
    /// STL, binary or ASCII.
    Stl,
    /// Wavefront OBJ with MTL materials.
    Obj,
    /// Stanford PLY.
    Ply,
    /// glTF 2.0, JSON or binary.
    Gltf,
}

impl MeshFormat {
    /// From a file extension.
    pub fn from_path(path: &Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "stl" => Some(Self::Stl),
            "obj" => Some(Self::Obj),
            "ply" => Some(Self::Ply),
            "gltf" | "glb" => Some(Self::Gltf),
            _ => None,
        }
    }
    /// The unit a file of this format is assumed to be in.
    pub fn default_units(self) -> Units {
        match self {
            Self::Gltf => Units::M,
            _ => Units::Mm,
        }
    }
}

/// Options for [`load_mesh`].
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// The unit the file is drawn in; `None` uses the format's default.
    pub units: Option<Units>,
    /// Refuse meshes with more triangles than this.
    pub max_triangles: usize,
    /// Refuse files larger than this many bytes.
    pub max_file_bytes: u64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { units: None, max_triangles: limits::MAX_TRIANGLES as usize, max_file_bytes: limits::MAX_MESH_FILE_BYTES }
    }
}

/// What loading did besides producing the mesh.
#[derive(Debug, Clone, Serialize)]
pub struct LoadReport {
    /// The detected format.
    pub format: MeshFormat,
    /// The unit the file was read in.
    pub units: Units,
    /// Degenerate triangles (repeated vertex, zero area) that were dropped.
    pub degenerate_dropped: usize,
    /// Polygons with more than three corners that were triangulated.
    pub polygons_triangulated: usize,
    /// Texture files a material names that could not be loaded (the material keeps its
    /// colour).
    pub missing_textures: Vec<String>,
}

/// Load a mesh file into millimetres, validated.
pub fn load_mesh(path: &Path, opts: &LoadOptions) -> Result<(Mesh, LoadReport), MeshError> {
    let err = |kind| MeshError { path: path.to_path_buf(), kind };
    let format = MeshFormat::from_path(path).ok_or_else(|| {
        err(MeshErrorKind::Unsupported("unknown mesh extension (use .stl, .obj, .ply, .gltf or .glb)".into()))
    })?;
    let meta = std::fs::metadata(path).map_err(|e| err(MeshErrorKind::Io(e.to_string())))?;
    if meta.len() > opts.max_file_bytes {
        return Err(err(MeshErrorKind::TooLarge(format!(
            "{} bytes, above the limit of {} bytes",
            meta.len(),
            opts.max_file_bytes
        ))));
    }
    let mut polygons = 0usize;
    let mut missing_textures = Vec::new();
    let mut mesh = match format {
        MeshFormat::Stl => load_stl(path),
        MeshFormat::Obj => load_obj(path, &mut missing_textures),
        MeshFormat::Ply => load_ply(path, &mut polygons),
        MeshFormat::Gltf => load_gltf(path),
    }
    .map_err(err)?;
    let units = opts.units.unwrap_or(format.default_units());
    let dropped = validate(&mut mesh, opts.max_triangles).map_err(err)?;
    if units != Units::Mm {
        mesh.scale(units.to_mm());
    }
    Ok((
        mesh,
        LoadReport { format, units, degenerate_dropped: dropped, polygons_triangulated: polygons, missing_textures },
    ))
}

/// Check indices and coordinates, drop degenerate triangles (keeping groups consistent).
/// Returns the number dropped.
fn validate(mesh: &mut Mesh, max_triangles: usize) -> Result<usize, MeshErrorKind> {
    if let Some(v) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(MeshErrorKind::NonFinite { vertex: v });
    }
    let n = mesh.positions.len();
    for (f, t) in mesh.triangles.iter().enumerate() {
        if let Some(&i) = t.iter().find(|&&i| i as usize >= n) {
            return Err(MeshErrorKind::IndexOutOfRange { face: f, index: i as u64, count: n });
        }
    }
    for (name, len) in [
        ("normals", mesh.normals.as_ref().map(Vec::len)),
        ("uvs", mesh.uvs.as_ref().map(Vec::len)),
        ("colors", mesh.colors.as_ref().map(Vec::len)),
    ] {
        if let Some(len) = len
            && len != n
        {
            return Err(MeshErrorKind::Parse(format!("{len} {name} for {n} vertices")));
        }
    }
    if mesh.triangles.len() > max_triangles {
        return Err(MeshErrorKind::TooLarge(format!(
            "{} triangles, above the limit of {max_triangles}",
            mesh.triangles.len()
        )));
    }
    // Drop degenerate triangles group by group.
    let mut kept = Vec::with_capacity(mesh.triangles.len());
    let mut groups = Vec::with_capacity(mesh.groups.len());
    let mut dropped = 0;
    for g in &mesh.groups {
        let start = kept.len() as u32;
        for t in &mesh.triangles[g.start as usize..(g.start + g.count) as usize] {
            if is_degenerate(&mesh.positions, t) {
                dropped += 1;
            } else {
                kept.push(*t);
            }
        }
        let count = kept.len() as u32 - start;
        if count > 0 {
            groups.push(Group { start, count, material: g.material });
        }
    }
    mesh.triangles = kept;
    mesh.groups = groups;
    if mesh.triangles.is_empty() {
        return Err(MeshErrorKind::Empty);
    }
    Ok(dropped)
}

fn is_degenerate(p: &[Vec3], t: &[u32; 3]) -> bool {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return true;
    }
    let [a, b, c] = t.map(|i| p[i as usize].as_dvec3());
    let cross = (b - a).cross(c - a).length();
    let longest = (b - a).length_squared().max((c - a).length_squared()).max((c - b).length_squared());
    cross <= 1e-12 * longest
}

/// A mesh with a single default material covering all triangles.
fn single_group(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Mesh {
    let count = triangles.len() as u32;
    Mesh {
        positions,
        triangles,
        groups: vec![Group { start: 0, count, material: 0 }],
        materials: vec![Material::default()],
        ..Default::default()
    }
}

// ------------------------------------------------------------------------------------------
// STL

fn load_stl(path: &Path) -> Result<Mesh, MeshErrorKind> {
    let bytes = std::fs::read(path).map_err(|e| MeshErrorKind::Io(e.to_string()))?;
    let looks_ascii = bytes.len() >= 5
        && bytes[..5].eq_ignore_ascii_case(b"solid")
        && bytes[..bytes.len().min(1024)].windows(5).any(|w| w.eq_ignore_ascii_case(b"facet"));
    let binary_ok = bytes.len() >= 84 && {
        let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as u64;
        84 + 50 * n == bytes.len() as u64
    };
    if binary_ok && !looks_ascii {
        let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as u64;
        limits::check_limit("triangles (binary STL header)", n, "MAX_TRIANGLES")
            .map_err(|e| MeshErrorKind::TooLarge(e.to_string()))?;
    }
    if !looks_ascii && !binary_ok {
        if bytes.len() < 84 {
            return Err(MeshErrorKind::Parse(format!(
                "{} bytes: too short for a binary STL and not ASCII STL",
                bytes.len()
            )));
        }
        let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as u64;
        return Err(MeshErrorKind::TruncatedStl { triangles: n, expected: 84 + 50 * n, actual: bytes.len() as u64 });
    }
    // stl_io wants "solid <name>"; the name is optional in the format, so normalise line 1.
    let bytes = if looks_ascii && !binary_ok {
        let rest = bytes.iter().position(|&b| b == b'\n').map_or(&[][..], |i| &bytes[i..]);
        [b"solid photopose".as_slice(), rest].concat()
    } else {
        bytes
    };
    let mut cur = Cursor::new(&bytes);
    let stl = if binary_ok && !looks_ascii {
        // Skip the ASCII probe: a binary header may start with "solid".
        stl_io::create_stl_reader(&mut cur).and_then(|mut r| r.as_indexed_triangles())
    } else {
        stl_io::read_stl(&mut cur)
    }
    .map_err(|e| MeshErrorKind::Parse(format!("STL: {e}")))?;
    let positions = stl.vertices.iter().map(|v| Vec3::from_array(v.0)).collect();
    let triangles = stl.faces.iter().map(|f| f.vertices.map(|i| i as u32)).collect();
    Ok(single_group(positions, triangles))
}

// ------------------------------------------------------------------------------------------
// OBJ

fn load_obj(path: &Path, missing: &mut Vec<String>) -> Result<Mesh, MeshErrorKind> {
    let opts = tobj::LoadOptions { triangulate: true, single_index: true, ignore_points: true, ignore_lines: true };
    let dir = path.parent().unwrap_or(Path::new("."));
    let file = std::fs::File::open(path).map_err(|e| MeshErrorKind::Io(e.to_string()))?;
    // `mtllib` is resolved inside the OBJ's folder like every other path the file names.
    let refused = std::cell::RefCell::new(None);
    let (models, materials) = tobj::load_obj_buf(&mut std::io::BufReader::new(file), &opts, |mtl| {
        let name = mtl.to_string_lossy();
        match paths::join_inside(dir, &name) {
            Ok(p) => tobj::load_mtl(p),
            Err(_) => {
                *refused.borrow_mut() = Some(name.into_owned());
                Err(tobj::LoadError::OpenFileFailed)
            }
        }
    })
    .map_err(|e| MeshErrorKind::Parse(format!("OBJ: {e}")))?;
    if let Some(name) = refused.into_inner() {
        return Err(MeshErrorKind::UnsafeUri(name));
    }
    let mats = match materials {
        Ok(m) => m,
        Err(e) => {
            tracing::warn!("{}: materials not loaded ({e}); using defaults", path.display());
            Vec::new()
        }
    };
    let mut materials: Vec<Material> = Vec::with_capacity(mats.len() + 1);
    for m in &mats {
        let texture = match &m.diffuse_texture {
            Some(name) => {
                let tex_path = paths::join_inside(dir, name).map_err(|_| MeshErrorKind::UnsafeUri(name.clone()))?;
                match image::open(&tex_path) {
                    Ok(img) => Some(Arc::new(img.to_rgba8())),
                    Err(e) => {
                        // A missing or broken texture leaves the geometry usable: keep the
                        // material's colour and say so.
                        tracing::warn!(
                            "{}: material `{}`: texture {}: {e}",
                            path.display(),
                            m.name,
                            tex_path.display()
                        );
                        missing.push(format!("{}: {e}", tex_path.display()));
                        None
                    }
                }
            }
            None => None,
        };
        let kd = m.diffuse.unwrap_or([0.8, 0.8, 0.8]);
        materials.push(Material {
            name: m.name.clone(),
            base_color: [kd[0], kd[1], kd[2], m.dissolve.unwrap_or(1.0)],
            base_color_texture: texture,
            ..Material::default()
        });
    }
    let default_mat = materials.len();
    materials.push(Material::default());
    let mut mesh = Mesh { materials, ..Default::default() };
    let all_uv = models.iter().all(|m| !m.mesh.texcoords.is_empty());
    let all_n = models.iter().all(|m| !m.mesh.normals.is_empty());
    let all_c = models.iter().all(|m| !m.mesh.vertex_color.is_empty());
    let (mut uvs, mut normals, mut colors) = (Vec::new(), Vec::new(), Vec::new());
    for m in &models {
        let base = mesh.positions.len() as u32;
        let nv = m.mesh.positions.len() / 3;
        mesh.positions.extend(m.mesh.positions.chunks_exact(3).map(|p| Vec3::new(p[0], p[1], p[2])));
        if all_uv {
            // OBJ puts v = 0 at the bottom of the image; glTF (our convention) at the top.
            uvs.extend(m.mesh.texcoords.chunks_exact(2).map(|t| Vec2::new(t[0], 1.0 - t[1])));
        }
        if all_n {
            normals.extend(m.mesh.normals.chunks_exact(3).map(|n| Vec3::new(n[0], n[1], n[2]).normalize_or_zero()));
        }
        if all_c {
            colors.extend(m.mesh.vertex_color.chunks_exact(3).map(|c| [c[0], c[1], c[2], 1.0]));
        }
        let start = mesh.triangles.len() as u32;
        for t in m.mesh.indices.chunks_exact(3) {
            if let Some(&i) = t.iter().find(|&&i| i as usize >= nv) {
                return Err(MeshErrorKind::IndexOutOfRange { face: mesh.triangles.len(), index: i as u64, count: nv });
            }
            mesh.triangles.push([base + t[0], base + t[1], base + t[2]]);
        }
        let count = mesh.triangles.len() as u32 - start;
        if count > 0 {
            let material = m.mesh.material_id.filter(|&i| i < default_mat).unwrap_or(default_mat);
            mesh.groups.push(Group { start, count, material });
        }
    }
    mesh.uvs = all_uv.then_some(uvs);
    mesh.normals = all_n.then_some(normals);
    mesh.colors = all_c.then_some(colors);
    Ok(mesh)
}

// ------------------------------------------------------------------------------------------
// PLY

fn load_ply(path: &Path, polygons: &mut usize) -> Result<Mesh, MeshErrorKind> {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};
    let f = std::fs::File::open(path).map_err(|e| MeshErrorKind::Io(e.to_string()))?;
    let mut reader = std::io::BufReader::new(f);
    let ply =
        Parser::<DefaultElement>::new().read_ply(&mut reader).map_err(|e| MeshErrorKind::Parse(format!("PLY: {e}")))?;
    let verts = ply.payload.get("vertex").ok_or_else(|| MeshErrorKind::Parse("PLY has no `vertex` element".into()))?;
    let faces = ply.payload.get("face").map(Vec::as_slice).unwrap_or(&[]);
    let scalar =
        |e: &DefaultElement, names: &[&str]| names.iter().find_map(|n| e.get(*n)).and_then(Property::to_f32_lossy);
    let mut positions = Vec::with_capacity(verts.len());
    for (i, v) in verts.iter().enumerate() {
        let get = |k: &str| scalar(v, &[k]).ok_or_else(|| MeshErrorKind::Parse(format!("vertex {i} has no `{k}`")));
        positions.push(Vec3::new(get("x")?, get("y")?, get("z")?));
    }
    let has = |names: &[&str]| verts.first().is_some_and(|v| names.iter().any(|n| v.contains_key(*n)));
    let normals = has(&["nx"]).then(|| {
        verts
            .iter()
            .map(|v| {
                Vec3::new(
                    scalar(v, &["nx"]).unwrap_or(0.0),
                    scalar(v, &["ny"]).unwrap_or(0.0),
                    scalar(v, &["nz"]).unwrap_or(0.0),
                )
                .normalize_or_zero()
            })
            .collect()
    });
    let uvs = has(&["s", "u", "texture_u"]).then(|| {
        verts
            .iter()
            .map(|v| {
                let u = scalar(v, &["s", "u", "texture_u"]).unwrap_or(0.0);
                let t = scalar(v, &["t", "v", "texture_v"]).unwrap_or(0.0);
                // PLY, like OBJ, puts t = 0 at the bottom of the image.
                Vec2::new(u, 1.0 - t)
            })
            .collect()
    });
    let colors = has(&["red"]).then(|| {
        verts
            .iter()
            .map(|v| {
                let c = |k: &str, d: u8| v.get(k).and_then(Property::to_u8_color_lossy).unwrap_or(d) as f32 / 255.0;
                [
                    srgb_to_linear(c("red", 0)),
                    srgb_to_linear(c("green", 0)),
                    srgb_to_linear(c("blue", 0)),
                    c("alpha", 255),
                ]
            })
            .collect()
    });
    let mut triangles = Vec::with_capacity(faces.len());
    for (fi, f) in faces.iter().enumerate() {
        let idx = ["vertex_indices", "vertex_index"]
            .iter()
            .find_map(|k| f.get(*k))
            .and_then(Property::to_u32_list)
            .ok_or_else(|| MeshErrorKind::Parse(format!("face {fi} has no vertex_indices list")))?;
        if idx.len() < 3 {
            return Err(MeshErrorKind::Parse(format!("face {fi} has {} corners", idx.len())));
        }
        if idx.len() > 3 {
            *polygons += 1;
        }
        for k in 1..idx.len() - 1 {
            triangles.push([idx[0], idx[k], idx[k + 1]]);
        }
    }
    let mut mesh = single_group(positions, triangles);
    mesh.normals = normals;
    mesh.uvs = uvs;
    mesh.colors = colors;
    Ok(mesh)
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

// ------------------------------------------------------------------------------------------
// glTF

fn check_gltf_uri(uri: &str) -> Result<(), MeshErrorKind> {
    if uri.starts_with("data:") {
        return Ok(());
    }
    let decoded = percent_decode(uri);
    for u in [uri, decoded.as_str()] {
        paths::join_inside(Path::new("."), u).map_err(|_| MeshErrorKind::UnsafeUri(uri.to_string()))?;
    }
    Ok(())
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let Some(v) = std::str::from_utf8(&b[i + 1..i + 3]).ok().and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            out.push(v);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn load_gltf(path: &Path) -> Result<Mesh, MeshErrorKind> {
    let bytes = std::fs::read(path).map_err(|e| MeshErrorKind::Io(e.to_string()))?;
    check_position_indices(&bytes)?;
    let gltf = gltf::Gltf::from_slice(&bytes).map_err(|e| MeshErrorKind::Parse(format!("glTF: {e}")))?;
    let doc = &gltf.document;
    for b in doc.buffers() {
        if let gltf::buffer::Source::Uri(uri) = b.source() {
            check_gltf_uri(uri)?;
        }
    }
    for img in doc.images() {
        if let gltf::image::Source::Uri { uri, .. } = img.source() {
            check_gltf_uri(uri)?;
        }
    }
    let base = path.parent();
    let buffers = gltf::import_buffers(doc, base, gltf.blob.clone())
        .map_err(|e| MeshErrorKind::Parse(format!("glTF buffers: {e}")))?;
    let images =
        gltf::import_images(doc, base, &buffers).map_err(|e| MeshErrorKind::Parse(format!("glTF images: {e}")))?;
    let textures: Vec<Arc<image::RgbaImage>> = images.iter().map(|d| Arc::new(gltf_image_to_rgba(d))).collect();

    let mut materials: Vec<Material> = doc
        .materials()
        .map(|m| {
            let pbr = m.pbr_metallic_roughness();
            Material {
                name: m.name().unwrap_or("").to_string(),
                base_color: pbr.base_color_factor(),
                base_color_texture: pbr
                    .base_color_texture()
                    .and_then(|t| textures.get(t.texture().source().index()).cloned()),
                metallic: pbr.metallic_factor(),
                roughness: pbr.roughness_factor(),
            }
        })
        .collect();
    let default_mat = materials.len();
    materials.push(Material::default());

    let mut mesh = Mesh { materials, ..Default::default() };
    let (mut uvs, mut normals, mut colors) = (Vec::new(), Vec::new(), Vec::new());
    let (mut all_uv, mut all_n, mut any_c) = (true, true, false);
    check_accessors(doc, &buffers)?;
    check_node_graph(doc)?;
    let scene = doc.default_scene().or_else(|| doc.scenes().next());
    let mut stack: Vec<(gltf::Node, Mat4)> = match scene {
        Some(s) => s.nodes().map(|n| (n, Mat4::IDENTITY)).collect(),
        None => doc.nodes().map(|n| (n, Mat4::IDENTITY)).collect(),
    };
    let mut instances = 0u64;
    while let Some((node, parent)) = stack.pop() {
        instances += 1;
        limits::check_limit("node instances of the scene graph", instances, "MAX_SCENE_NODES")
            .map_err(|e| MeshErrorKind::TooLarge(e.to_string()))?;
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        for child in node.children() {
            stack.push((child, world));
        }
        let Some(gmesh) = node.mesh() else { continue };
        let normal_m = glam::Mat3::from_mat4(world).inverse().transpose();
        let flip = world.determinant() < 0.0;
        for prim in gmesh.primitives() {
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let Some(pos) = reader.read_positions() else {
                return Err(MeshErrorKind::Parse("primitive without POSITION".into()));
            };
            limits::check_limit("vertices", (mesh.positions.len() + pos.len()) as u64, "MAX_VERTICES")
                .map_err(|e| MeshErrorKind::TooLarge(e.to_string()))?;
            let base = mesh.positions.len() as u32;
            let pos: Vec<Vec3> = pos.map(|p| world.transform_point3(Vec3::from_array(p))).collect();
            let nv = pos.len();
            mesh.positions.extend(pos);
            match reader.read_normals() {
                Some(n) if all_n => normals.extend(n.map(|n| (normal_m * Vec3::from_array(n)).normalize_or_zero())),
                _ => all_n = false,
            }
            match reader.read_tex_coords(0) {
                Some(t) if all_uv => uvs.extend(t.into_f32().map(Vec2::from_array)),
                _ => all_uv = false,
            }
            if let Some(c) = reader.read_colors(0) {
                any_c = true;
                colors.resize(base as usize, [1.0; 4]);
                colors.extend(c.into_rgba_f32());
            }
            let idx: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..nv as u32).collect(),
            };
            let tris: Vec<[u32; 3]> =
                match prim.mode() {
                    gltf::mesh::Mode::Triangles => idx.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
                    gltf::mesh::Mode::TriangleStrip => (2..idx.len())
                        .map(|i| {
                            if i % 2 == 0 { [idx[i - 2], idx[i - 1], idx[i]] } else { [idx[i - 1], idx[i - 2], idx[i]] }
                        })
                        .collect(),
                    gltf::mesh::Mode::TriangleFan => (2..idx.len()).map(|i| [idx[0], idx[i - 1], idx[i]]).collect(),
                    other => {
                        tracing::warn!("{}: skipping a {other:?} primitive", path.display());
                        continue;
                    }
                };
            limits::check_limit("triangles", (mesh.triangles.len() + tris.len()) as u64, "MAX_TRIANGLES")
                .map_err(|e| MeshErrorKind::TooLarge(e.to_string()))?;
            let start = mesh.triangles.len() as u32;
            for t in tris {
                if let Some(&i) = t.iter().find(|&&i| i as usize >= nv) {
                    return Err(MeshErrorKind::IndexOutOfRange {
                        face: mesh.triangles.len(),
                        index: i as u64,
                        count: nv,
                    });
                }
                let t = if flip { [t[0], t[2], t[1]] } else { t };
                mesh.triangles.push(t.map(|i| base + i));
            }
            let count = mesh.triangles.len() as u32 - start;
            if count > 0 {
                let material = prim.material().index().unwrap_or(default_mat);
                mesh.groups.push(Group { start, count, material });
            }
        }
    }
    let n = mesh.positions.len();
    mesh.normals = (all_n && normals.len() == n).then_some(normals);
    mesh.uvs = (all_uv && uvs.len() == n).then_some(uvs);
    if any_c {
        colors.resize(n, [1.0; 4]);
        mesh.colors = Some(colors);
    }
    Ok(mesh)
}

/// Refuse a primitive whose POSITION names an accessor that does not exist, before the
/// glTF crate's own validation (which indexes that accessor unchecked, gltf-json 1.4.1).
fn check_position_indices(bytes: &[u8]) -> Result<(), MeshErrorKind> {
    let json: std::borrow::Cow<[u8]> = if bytes.starts_with(b"glTF") {
        match gltf::Glb::from_slice(bytes) {
            Ok(glb) => glb.json,
            Err(_) => return Ok(()), // the crate reports the broken container itself
        }
    } else {
        std::borrow::Cow::Borrowed(bytes)
    };
    let Ok(root) = gltf::json::Root::from_slice(&json) else { return Ok(()) };
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let pos = prim.attributes.get(&gltf::json::validation::Checked::Valid(gltf::Semantic::Positions));
            if let Some(i) = pos
                && i.value() >= root.accessors.len()
            {
                return Err(MeshErrorKind::Parse(format!(
                    "meshes[{m}].primitives[{p}].attributes.POSITION = {} but there are {} accessors",
                    i.value(),
                    root.accessors.len()
                )));
            }
        }
    }
    Ok(())
}

/// Refuse accessors and buffer views that read past the end of their buffer (the reader
/// would otherwise return nothing and the error would blame a missing attribute).
fn check_accessors(doc: &gltf::Document, buffers: &[gltf::buffer::Data]) -> Result<(), MeshErrorKind> {
    for view in doc.views() {
        let have = buffers.get(view.buffer().index()).map_or(0, |b| b.len());
        let end = view.offset() as u64 + view.length() as u64;
        if end > have as u64 {
            return Err(MeshErrorKind::Parse(format!(
                "bufferViews[{}] reads bytes {}..{end} of buffers[{}], which holds {have}",
                view.index(),
                view.offset(),
                view.buffer().index()
            )));
        }
    }
    for acc in doc.accessors() {
        let Some(view) = acc.view() else { continue };
        let elem = acc.size() as u64;
        let stride = view.stride().map_or(elem, |s| s as u64);
        let count = acc.count() as u64;
        let end = if count == 0 { 0 } else { acc.offset() as u64 + (count - 1) * stride + elem };
        if end > view.length() as u64 {
            return Err(MeshErrorKind::Parse(format!(
                "accessors[{}] ({count} elements of {elem} bytes) reads {end} bytes of bufferViews[{}], which holds {}",
                acc.index(),
                view.index(),
                view.length()
            )));
        }
    }
    Ok(())
}

/// Refuse a node graph with a cycle (a node that is its own ancestor), naming the node.
fn check_node_graph(doc: &gltf::Document) -> Result<(), MeshErrorKind> {
    // Iterative depth-first search: 0 unvisited, 1 on the current path, 2 done.
    let mut state = vec![0u8; doc.nodes().len()];
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    for root in 0..nodes.len() {
        if state[root] != 0 {
            continue;
        }
        let mut stack: Vec<(usize, Vec<usize>)> = vec![(root, nodes[root].children().map(|c| c.index()).collect())];
        state[root] = 1;
        while let Some((n, children)) = stack.last_mut() {
            match children.pop() {
                Some(c) if state[c] == 1 => {
                    return Err(MeshErrorKind::Parse(format!(
                        "the node graph has a cycle: nodes[{c}] is a descendant of itself (through nodes[{n}])"
                    )));
                }
                Some(c) if state[c] == 0 => {
                    state[c] = 1;
                    stack.push((c, nodes[c].children().map(|c| c.index()).collect()));
                }
                Some(_) => {}
                None => {
                    state[*n] = 2;
                    stack.pop();
                }
            }
        }
    }
    Ok(())
}

fn gltf_image_to_rgba(d: &gltf::image::Data) -> image::RgbaImage {
    use gltf::image::Format;
    let (w, h) = (d.width, d.height);
    let px = &d.pixels;
    let n = (w * h) as usize;
    let mut out = Vec::with_capacity(n * 4);
    let u16at = |i: usize| (u16::from_le_bytes([px[2 * i], px[2 * i + 1]]) >> 8) as u8;
    for i in 0..n {
        let rgba = match d.format {
            Format::R8 => [px[i], px[i], px[i], 255],
            Format::R8G8 => [px[2 * i], px[2 * i + 1], 0, 255],
            Format::R8G8B8 => [px[3 * i], px[3 * i + 1], px[3 * i + 2], 255],
            Format::R8G8B8A8 => [px[4 * i], px[4 * i + 1], px[4 * i + 2], px[4 * i + 3]],
            Format::R16 => {
                let v = u16at(i);
                [v, v, v, 255]
            }
            Format::R16G16 => [u16at(2 * i), u16at(2 * i + 1), 0, 255],
            Format::R16G16B16 => [u16at(3 * i), u16at(3 * i + 1), u16at(3 * i + 2), 255],
            Format::R16G16B16A16 => [u16at(4 * i), u16at(4 * i + 1), u16at(4 * i + 2), u16at(4 * i + 3)],
            Format::R32G32B32FLOAT | Format::R32G32B32A32FLOAT => {
                let c = if d.format == Format::R32G32B32FLOAT { 3 } else { 4 };
                let f = |k: usize| {
                    let j = (c * i + k) * 4;
                    (f32::from_le_bytes([px[j], px[j + 1], px[j + 2], px[j + 3]]).clamp(0.0, 1.0) * 255.0).round() as u8
                };
                [f(0), f(1), f(2), if c == 4 { f(3) } else { 255 }]
            }
        };
        out.extend_from_slice(&rgba);
    }
    image::RgbaImage::from_raw(w, h, out).expect("sized buffer")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsafe_uris_are_refused() {
        for bad in ["../x.bin", "/etc/passwd", "http://example.com/a.bin", "a/../../b.bin", "C:/x.bin", "%2e%2e/x.bin"]
        {
            assert!(check_gltf_uri(bad).is_err(), "{bad}");
        }
        for ok in ["a.bin", "sub/a.png", "data:application/octet-stream;base64,AAAA", "fuze%20uv.jpg"] {
            assert!(check_gltf_uri(ok).is_ok(), "{ok}");
        }
    }

    #[test]
    fn degenerate_triangles_dropped_and_counted() {
        let mut m =
            single_group(vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::X * 2.0], vec![[0, 1, 2], [0, 0, 1], [0, 1, 3]]);
        assert_eq!(validate(&mut m, 100).unwrap(), 2);
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
        assert_eq!(m.groups[0].count, 1);
        let mut m = single_group(vec![Vec3::ZERO, Vec3::X, Vec3::NAN], vec![[0, 1, 2]]);
        assert!(matches!(validate(&mut m, 100), Err(MeshErrorKind::NonFinite { vertex: 2 })));
        let mut m = single_group(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 7]]);
        assert!(matches!(validate(&mut m, 100), Err(MeshErrorKind::IndexOutOfRange { index: 7, .. })));
        let mut m = single_group(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2], [0, 2, 1]]);
        assert!(matches!(validate(&mut m, 1), Err(MeshErrorKind::TooLarge(_))));
        let mut m = single_group(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 0, 0]]);
        assert!(matches!(validate(&mut m, 10), Err(MeshErrorKind::Empty)));
    }
}
