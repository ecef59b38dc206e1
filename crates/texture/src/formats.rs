//! Readers for measured surfaces. Every reader returns heights in µm and the pitch in mm,
//! missing points as NaN, and names the file in its errors.
//!
//! | extension | format | sampling from |
//! |---|---|---|
//! | `.x3p` | ISO 5436-2 XML 3D surface profile (zip: main.xml + binary) | the file |
//! | `.sur` | Digital Surf / MountainsMap, classic or DSCOMPRESSED | the file |
//! | `.sdf` | ISO 25178-71 surface data file, ASCII (`aISO-1.0`) or binary (`bISO-1.0`) | the file |
//! | `.csv`, `.txt`, `.asc` | a grid of heights, one row per line (comma, semicolon, tab or space separated; `#` comments; `nan`/empty = missing) | [`RasterOptions`] |
//! | `.png`, `.tif`, `.tiff` | 8/16-bit grey image (value × `z_scale_um`) | [`RasterOptions`] |
//! | `.exr` | f32/f16 channel `Z` (else `Y`, `R`, or the first) | [`RasterOptions`] |

use std::path::Path;

use photopose_io::{bounded, limits};

use crate::Surface;
use crate::surface::{SurfaceError, err};

/// Sampling for formats that do not carry their own: grids and images.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterOptions {
    /// Pitch along x and y, mm. Required for grids and images.
    pub pitch_mm: Option<(f64, f64)>,
    /// Height of one stored unit, µm (for 16-bit images, e.g. 0.01 for 10 nm steps).
    pub z_scale_um: f64,
    /// A stored value that marks a missing point (e.g. 0 for images with holes).
    pub missing: Option<f64>,
}

impl Default for RasterOptions {
    fn default() -> Self {
        Self { pitch_mm: None, z_scale_um: 1.0, missing: None }
    }
}

/// Read a surface, choosing the reader by extension (case-insensitive).
pub fn load(path: &Path, raster: &RasterOptions) -> Result<Surface, SurfaceError> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("x3p") => read_x3p(path),
        Some("sur") => read_sur(path),
        Some("sdf") => read_sdf(path),
        Some("csv" | "txt" | "asc") => read_grid(path, raster),
        Some("png" | "tif" | "tiff") => read_image(path, raster),
        Some("exr") => read_exr(path, raster),
        _ => Err(err(path, "unknown surface format (supported: .x3p .sur .sdf .csv .txt .asc .png .tif .tiff .exr)")),
    }
}

fn read_all(path: &Path) -> Result<Vec<u8>, SurfaceError> {
    bounded::read_file(path, limits::MAX_DECOMPRESSED_BYTES).map_err(|e| err(path, e.to_string()))
}

/// Grid dimensions from two header fields: whole numbers of at least 2, whose product is
/// within [`limits::MAX_SURFACE_POINTS`] (checked without overflow, before any allocation).
fn grid_size(path: &Path, x: (&str, f64), y: (&str, f64)) -> Result<(usize, usize), SurfaceError> {
    for (name, v) in [x, y] {
        if !(v >= 2.0 && v.fract() == 0.0 && v <= limits::MAX_SURFACE_POINTS as f64) {
            return Err(err(
                path,
                format!("{name} = {v}: give a whole number of points from 2 to {}", limits::MAX_SURFACE_POINTS),
            ));
        }
    }
    let (nx, ny) = (x.1 as u64, y.1 as u64);
    limits::check_limit(format!("{} x {}", x.0, y.0), nx as u128 * ny as u128, "MAX_SURFACE_POINTS")
        .map_err(|e| err(path, e.to_string()))?;
    Ok((nx as usize, ny as usize))
}

fn pitch(path: &Path, raster: &RasterOptions, what: &str) -> Result<(f64, f64), SurfaceError> {
    let (dx, dy) = raster
        .pitch_mm
        .ok_or_else(|| err(path, format!("{what} carries no pitch: give it (e.g. --input-pitch 0.001 for 1 µm)")))?;
    if !(dx > 0.0 && dy > 0.0 && dx.is_finite() && dy.is_finite()) {
        return Err(err(path, format!("pitch {dx} x {dy} mm must be positive")));
    }
    Ok((dx, dy))
}

fn finish(path: &Path, nx: usize, ny: usize, dx: f64, dy: f64, z: Vec<f64>) -> Result<Surface, SurfaceError> {
    if let Some(i) = z.iter().position(|v| v.is_infinite()) {
        return Err(err(path, format!("height {i} (x {}, y {}) is infinite", i % nx.max(1), i / nx.max(1))));
    }
    let s = Surface::new(nx, ny, dx, dy, z).map_err(|e| err(path, e.message))?;
    if s.valid_points() == 0 {
        return Err(err(path, "no valid height in the file"));
    }
    Ok(s)
}

/// Millimetres per unit named in a SUR or SDF header (`mm`, `µm`/`um`, `nm`, `m`, `Å`).
fn mm_per_unit(path: &Path, unit: &str) -> Result<f64, SurfaceError> {
    match unit.trim() {
        "m" => Ok(1e3),
        "mm" => Ok(1.0),
        "µm" | "um" | "\u{3bc}m" | "micron" => Ok(1e-3),
        "nm" => Ok(1e-6),
        "pm" => Ok(1e-9),
        "Å" | "A" => Ok(1e-7),
        u => Err(err(path, format!("unknown length unit `{u}`"))),
    }
}

/// Read a Digital Surf `.sur` surface (one studiable of type surface, 16- or 32-bit points,
/// classic or zlib-compressed data). Heights are `raw × spacing_z + offset_z` in the file's
/// z unit; with the non-measured flag set, points equal to `min_point - 2` are missing.
pub fn read_sur(path: &Path) -> Result<Surface, SurfaceError> {
    let b = read_all(path)?;
    if b.len() < 512 {
        return Err(err(path, format!("{} bytes: shorter than the 512-byte SUR header", b.len())));
    }
    let code = &b[0..12];
    let compressed = match code {
        b"DIGITAL SURF" => false,
        b"DSCOMPRESSED" => true,
        _ => return Err(err(path, "not a Digital Surf file (no DIGITAL SURF / DSCOMPRESSED magic)")),
    };
    let i16_at = |o: usize| i16::from_le_bytes([b[o], b[o + 1]]);
    let i32_at = |o: usize| i32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    let f32_at = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes")) as f64;
    let text_at = |o: usize, n: usize| {
        let s = &b[o..o + n];
        let end = s.iter().position(|&c| c == 0).unwrap_or(n);
        // Units are Latin-1 in files from Windows tools ("µm" as 0xB5 'm').
        s[..end].iter().map(|&c| c as char).collect::<String>().trim().to_string()
    };
    let (n_objects, studiable) = (i16_at(14), i16_at(18));
    if n_objects > 1 {
        return Err(err(path, format!("{n_objects} objects: series and multilayer studiables are not supported")));
    }
    // 2 = surface; Gwyddion writes surfaces as type 1 with object name SCRATCH.
    if studiable != 2 && !(studiable == 1 && text_at(20, 30) == "SCRATCH") {
        return Err(err(path, format!("studiable type {studiable}: only surfaces (type 2) are supported")));
    }
    let non_measured = i16_at(86) == 1;
    let bits = i16_at(98);
    let min_point = i32_at(100);
    let (nx, ny, total) = (i32_at(108), i32_at(112), i32_at(116));
    if total as i64 != nx as i64 * ny as i64 {
        return Err(err(path, format!("header gives {nx} x {ny} points but {total} in total")));
    }
    let (nx, ny) = grid_size(path, ("points per line", nx as f64), ("lines", ny as f64))?;
    let (sx, sy, sz) = (f32_at(120), f32_at(124), f32_at(128));
    let (ux, uy, uz) = (text_at(180, 16), text_at(196, 16), text_at(212, 16));
    for (axis, ratio) in [("x", f32_at(276)), ("y", f32_at(280)), ("z", f32_at(284))] {
        if ratio != 1.0 {
            return Err(err(path, format!("unit ratio {ratio} on {axis}: only 1 is supported")));
        }
    }
    let (dx, dy) = (sx * mm_per_unit(path, &ux)?, sy * mm_per_unit(path, &uy)?);
    let z_um_per_unit = mm_per_unit(path, &uz)? * 1e3;
    let offset_z = f32_at(474);
    let start = 512 + i16_at(334).max(0) as usize + i16_at(336).max(0) as usize;
    let size = match bits {
        16 => 2,
        32 => 4,
        _ => return Err(err(path, format!("{bits} bits per point: only 16 and 32 are supported"))),
    };
    let need = nx * ny * size;
    let data: Vec<u8> = if compressed {
        let block = b.get(start..).unwrap_or(&[]);
        let dirs = block.get(0..4).map(|d| u32::from_le_bytes(d.try_into().expect("4"))).unwrap_or(0) as usize;
        if dirs == 0 || block.len() < 4 + 8 * dirs {
            return Err(err(path, "compressed data: truncated directory"));
        }
        let mut out = Vec::with_capacity(need);
        let mut at = 4 + 8 * dirs;
        for d in 0..dirs {
            let (raw_len, zip_len) = (u32_at(start + 4 + 8 * d) as usize, u32_at(start + 8 + 8 * d) as usize);
            // Together the streams hold exactly the points: none may inflate beyond what is left.
            if raw_len > need - out.len() {
                return Err(err(
                    path,
                    format!("compressed stream {d} claims {raw_len} bytes; {nx} x {ny} points need {need} in all"),
                ));
            }
            let stream = block.get(at..at + zip_len).ok_or_else(|| err(path, "compressed data: truncated stream"))?;
            let what = format!("compressed stream {d}");
            let dec = bounded::read_capped(flate2::read::ZlibDecoder::new(stream), raw_len as u64, raw_len, &what)
                .map_err(|e| err(path, format!("{what}: {e}")))?;
            if dec.len() != raw_len {
                return Err(err(path, format!("compressed stream {d}: {} bytes, header says {raw_len}", dec.len())));
            }
            out.extend_from_slice(&dec);
            at += zip_len;
        }
        out
    } else {
        b.get(start..).unwrap_or(&[]).to_vec()
    };
    if data.len() < need {
        return Err(err(path, format!("point data has {} bytes; {nx} x {ny} points need {need}", data.len())));
    }
    let z = (0..nx * ny)
        .map(|i| {
            let raw = if size == 2 {
                i16::from_le_bytes([data[2 * i], data[2 * i + 1]]) as i64
            } else {
                i32::from_le_bytes(data[4 * i..4 * i + 4].try_into().expect("4 bytes")) as i64
            };
            if non_measured && raw == min_point as i64 - 2 {
                f64::NAN
            } else {
                (raw as f64 * sz + offset_z) * z_um_per_unit
            }
        })
        .collect();
    finish(path, nx, ny, dx, dy, z)
}

/// Read an ISO 25178-71 SDF file: ASCII (`aISO-1.0`) or binary (`bISO-1.0`, little-endian,
/// DataType 5 = i16, 6 = i32, 7 = f64). Scales are in metres; heights are `value × Zscale`.
pub fn read_sdf(path: &Path) -> Result<Surface, SurfaceError> {
    let b = read_all(path)?;
    let binary = match b.get(0..8) {
        Some(b"aISO-1.0") => false,
        Some(b"bISO-1.0") => true,
        _ => return Err(err(path, "not an SDF file (no aISO-1.0 / bISO-1.0 signature)")),
    };
    // The header runs to the first line holding only `*`.
    let mut header = std::collections::HashMap::new();
    let mut pos = 0;
    let mut data_start = None;
    while pos < b.len() {
        let end = b[pos..].iter().position(|&c| c == b'\n').map_or(b.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&b[pos..end]).trim().to_string();
        pos = (end + 1).min(b.len());
        if line == "*" {
            data_start = Some(pos);
            break;
        }
        if let Some((k, v)) = line.split_once('=') {
            header.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
        }
    }
    let data_start = data_start.ok_or_else(|| err(path, "no `*` line ends the header"))?;
    let get = |k: &str| -> Result<f64, SurfaceError> {
        let v = header.get(k).ok_or_else(|| err(path, format!("header lacks {k}")))?;
        v.parse()
            .ok()
            .filter(|x: &f64| x.is_finite())
            .ok_or_else(|| err(path, format!("header {k} = `{v}` is not a finite number")))
    };
    let (nx, ny) = grid_size(path, ("NumPoints", get("numpoints")?), ("NumProfiles", get("numprofiles")?))?;
    let (xs, ys, zs) = (get("xscale")?, get("yscale")?, get("zscale")?);
    if get("compression").unwrap_or(0.0) != 0.0 {
        return Err(err(path, "compressed SDF data is not supported"));
    }
    let n = nx * ny;
    let values: Vec<f64> = if binary {
        let dt = get("datatype")? as i32;
        let size = match dt {
            5 => 2,
            6 => 4,
            7 => 8,
            _ => return Err(err(path, format!("DataType {dt}: supported are 5 (i16), 6 (i32), 7 (f64)"))),
        };
        let d = b
            .get(data_start..data_start + n * size)
            .ok_or_else(|| err(path, format!("binary data shorter than {nx} x {ny} values of {size} bytes")))?;
        (0..n)
            .map(|i| match size {
                2 => i16::from_le_bytes([d[2 * i], d[2 * i + 1]]) as f64,
                4 => i32::from_le_bytes(d[4 * i..4 * i + 4].try_into().expect("4")) as f64,
                _ => f64::from_le_bytes(d[8 * i..8 * i + 8].try_into().expect("8")),
            })
            .collect()
    } else {
        let text = String::from_utf8_lossy(&b[data_start..]);
        let body = text.split("\n*").next().unwrap_or("");
        let mut v = Vec::with_capacity(n);
        for tok in body.split_whitespace() {
            if v.len() == n {
                break;
            }
            v.push(if tok.eq_ignore_ascii_case("bad") || tok.eq_ignore_ascii_case("nan") {
                f64::NAN
            } else {
                tok.parse().map_err(|_| err(path, format!("data value `{tok}` is not a number")))?
            });
        }
        if v.len() != n {
            return Err(err(path, format!("{} data values; NumPoints x NumProfiles = {nx} x {ny} need {n}", v.len())));
        }
        v
    };
    let z = values.into_iter().map(|v| v * zs * 1e6).collect();
    finish(path, nx, ny, xs * 1e3, ys * 1e3, z)
}

/// Read a grid of heights (one row of the surface per line) in units of `z_scale_um`.
pub fn read_grid(path: &Path, raster: &RasterOptions) -> Result<Surface, SurfaceError> {
    let (dx, dy) = pitch(path, raster, "a text grid")?;
    let text = String::from_utf8(read_all(path)?).map_err(|_| err(path, "not UTF-8 text"))?;
    let mut z = Vec::new();
    let mut nx = 0;
    let mut ny = 0;
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = match [',', ';', '\t'].into_iter().find(|&d| line.contains(d)) {
            Some(d) => line.split(d).collect(),
            None => line.split_whitespace().collect(),
        };
        let row: Vec<f64> = cells
            .iter()
            .map(|c| {
                let c = c.trim();
                if c.is_empty() || c.eq_ignore_ascii_case("nan") {
                    return Ok(f64::NAN);
                }
                let v: f64 = c.parse().map_err(|_| err(path, format!("line {}: `{c}` is not a number", ln + 1)))?;
                Ok(if raster.missing == Some(v) { f64::NAN } else { v * raster.z_scale_um })
            })
            .collect::<Result<_, SurfaceError>>()?;
        if ny == 0 {
            nx = row.len();
        } else if row.len() != nx {
            return Err(err(path, format!("line {}: {} values, the first row has {nx}", ln + 1, row.len())));
        }
        z.extend(row);
        ny += 1;
    }
    finish(path, nx, ny, dx, dy, z)
}

/// Read an 8- or 16-bit grey PNG or TIFF as heights (value × `z_scale_um`).
pub fn read_image(path: &Path, raster: &RasterOptions) -> Result<Surface, SurfaceError> {
    let (dx, dy) = pitch(path, raster, "an image")?;
    let img = image::open(path).map_err(|e| err(path, format!("cannot decode image: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let values: Vec<f64> = match &img {
        image::DynamicImage::ImageLuma8(g) => g.as_raw().iter().map(|&v| v as f64).collect(),
        image::DynamicImage::ImageLuma16(g) => g.as_raw().iter().map(|&v| v as f64).collect(),
        other => {
            return Err(err(path, format!("{:?} image: a height map must be single-channel grey", other.color())));
        }
    };
    let z =
        values.into_iter().map(|v| if raster.missing == Some(v) { f64::NAN } else { v * raster.z_scale_um }).collect();
    finish(path, w, h, dx, dy, z)
}

/// Read one channel of an EXR as heights (value × `z_scale_um`; NaN is missing).
pub fn read_exr(path: &Path, raster: &RasterOptions) -> Result<Surface, SurfaceError> {
    let (dx, dy) = pitch(path, raster, "an EXR")?;
    let img = exr::prelude::read_first_flat_layer_from_file(path).map_err(|e| err(path, format!("EXR: {e}")))?;
    let layer = &img.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    let channels = &layer.channel_data.list;
    let pick = ["Z", "Y", "R"]
        .iter()
        .find_map(|n| channels.iter().find(|c| c.name.to_string() == *n))
        .or(channels.first())
        .ok_or_else(|| err(path, "EXR has no channel"))?;
    let z = pick
        .sample_data
        .values_as_f32()
        .map(|v| {
            let v = v as f64;
            if raster.missing == Some(v) { f64::NAN } else { v * raster.z_scale_um }
        })
        .collect();
    finish(path, w, h, dx, dy, z)
}

/// Read an ISO 5436-2 X3P file (a zip holding main.xml and the binary point data). Supports
/// surfaces (FeatureType SUR) with incremental x/y axes and absolute z of types D, F, L, I;
/// heights are converted from metres to µm and the pitch to mm.
pub fn read_x3p(path: &Path) -> Result<Surface, SurfaceError> {
    let f = std::fs::File::open(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    let mut zip = zip::ZipArchive::new(f).map_err(|e| err(path, format!("not a zip archive: {e}")))?;
    let names: Vec<String> = zip
        .file_names()
        .map(|n| n.map(|n| n.into_owned()))
        .collect::<Result<_, _>>()
        .map_err(|e| err(path, format!("bad zip directory: {e}")))?;
    let main = names
        .iter()
        .find(|n| (n.as_str() == "main.xml" || n.ends_with("/main.xml")) && !n.starts_with("__MACOSX"))
        .ok_or_else(|| err(path, "no main.xml in the archive"))?
        .clone();
    let prefix = main.trim_end_matches("main.xml").to_string();
    let member = |zip: &mut zip::ZipArchive<std::fs::File>, name: &str, cap: u64| -> Result<Vec<u8>, SurfaceError> {
        let f = zip.by_name(name).map_err(|e| err(path, format!("{name}: {e}")))?;
        bounded::read_capped(f, cap, 0, name).map_err(|e| err(path, format!("{name}: {e}")))
    };
    let xml = String::from_utf8(member(&mut zip, &main, limits::MAX_XML_BYTES)?)
        .map_err(|_| err(path, "main.xml: not UTF-8"))?;
    let doc = photopose_io::xml::parse(&xml).map_err(|e| err(path, format!("main.xml: {e}")))?;
    // The root is `ISO5436_2` in the standard's schema (usually namespace-prefixed, `p:`),
    // `ISO5436` in files from some tools.
    let root = doc.root_element();
    if !matches!(root.tag_name().name(), "ISO5436_2" | "ISO5436") {
        return Err(err(path, format!("main.xml: root element <{}> is not ISO5436_2", root.tag_name().name())));
    }
    let field = |p: &[&str]| -> Result<String, SurfaceError> {
        photopose_io::xml::path(root, p)
            .map(photopose_io::xml::text)
            .ok_or_else(|| err(path, format!("main.xml: missing {}/{}", root.tag_name().name(), p.join("/"))))
    };
    let num = |p: &[&str]| -> Result<f64, SurfaceError> {
        let t = field(p)?;
        t.parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| err(path, format!("main.xml: {} = `{t}` is not a finite number", p.join("/"))))
    };
    let optional = |p: &[&str], default: f64| -> Result<f64, SurfaceError> {
        match field(p) {
            Ok(t) if !t.is_empty() => num(p),
            _ => Ok(default),
        }
    };
    let ft = field(&["Record1", "FeatureType"])?;
    if ft != "SUR" {
        return Err(err(path, format!("FeatureType {ft}: only areal surfaces (SUR) are supported")));
    }
    for ax in ["CX", "CY"] {
        let t = field(&["Record1", "Axes", ax, "AxisType"])?;
        if t != "I" {
            return Err(err(
                path,
                format!("axis {ax} is of type {t}: only incremental (I) x and y axes are supported"),
            ));
        }
    }
    let dx_m = num(&["Record1", "Axes", "CX", "Increment"])?;
    let dy_m = num(&["Record1", "Axes", "CY", "Increment"])?;
    let z_type = field(&["Record1", "Axes", "CZ", "DataType"])?;
    let z_inc = optional(&["Record1", "Axes", "CZ", "Increment"], 1.0)?;
    let z_off = optional(&["Record1", "Axes", "CZ", "Offset"], 0.0)?;
    let (nx, ny) = grid_size(
        path,
        ("Record3/MatrixDimension/SizeX", num(&["Record3", "MatrixDimension", "SizeX"])?),
        ("Record3/MatrixDimension/SizeY", num(&["Record3", "MatrixDimension", "SizeY"])?),
    )?;
    let nz = num(&["Record3", "MatrixDimension", "SizeZ"])?;
    if nz != 1.0 {
        return Err(err(path, format!("SizeZ = {nz}: only single-layer surfaces are supported")));
    }
    let link = field(&["Record3", "DataLink", "PointDataLink"])?;
    let n = nx * ny;
    let size = match z_type.as_str() {
        "D" | "L" => 8,
        "F" | "I" => 4,
        t => return Err(err(path, format!("CZ DataType {t} is not supported (D, F, L, I)"))),
    };
    // The point data must hold exactly n values: read one byte more than that at most.
    let bin = member(&mut zip, &format!("{prefix}{link}"), (n * size) as u64)?;
    if bin.len() != n * size {
        return Err(err(
            path,
            format!("point data has {} bytes; {nx} x {ny} values of {size} bytes need {}", bin.len(), n * size),
        ));
    }
    let raw = |i: usize| -> f64 {
        let b = &bin[i * size..(i + 1) * size];
        match z_type.as_str() {
            "D" => f64::from_le_bytes(b.try_into().expect("8 bytes")),
            "F" => f32::from_le_bytes(b.try_into().expect("4 bytes")) as f64,
            "L" => i64::from_le_bytes(b.try_into().expect("8 bytes")) as f64 * z_inc + z_off,
            _ => i32::from_le_bytes(b.try_into().expect("4 bytes")) as f64 * z_inc + z_off,
        }
    };
    // Floating-point data is stored in metres without increment; integer data is scaled above.
    let z_um = (0..n).map(|i| raw(i) * 1e6).collect();
    finish(path, nx, ny, dx_m * 1e3, dy_m * 1e3, z_um)
}

impl Surface {
    /// Read a self-describing surface file by extension (see [`load`]); grids and
    /// images without their own pitch need [`Surface::load_with`].
    pub fn load(path: &Path) -> Result<Self, SurfaceError> {
        load(path, &RasterOptions::default())
    }

    /// Read any supported surface file; `raster` gives the sampling of formats that do not
    /// carry it (CSV/ASCII grids, PNG, TIFF, EXR).
    pub fn load_with(path: &Path, raster: &RasterOptions) -> Result<Self, SurfaceError> {
        load(path, raster)
    }
}
