//! Height maps: a regular grid of heights in micrometres with the pitch of its samples in
//! millimetres, missing points as NaN; readers for measured surfaces; form removal.
//!
//! Grid layout: row-major, `z[y * nx + x]`, x along the first axis of the instrument.

use std::io::Read;
use std::path::Path;

/// Errors reading or processing a surface.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct SurfaceError {
    /// The file (or "surface" for in-memory problems).
    pub path: String,
    /// What is wrong.
    pub message: String,
}

fn err(path: &Path, message: impl Into<String>) -> SurfaceError {
    SurfaceError { path: path.display().to_string(), message: message.into() }
}

/// A measured or synthetic height map.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
    /// Pitch along x, mm.
    pub dx_mm: f64,
    /// Pitch along y, mm.
    pub dy_mm: f64,
    /// Heights, µm, row-major; NaN where the instrument has no point.
    pub z_um: Vec<f64>,
}

impl Surface {
    /// A surface from heights in µm; errors if the sizes do not agree or a pitch is not positive.
    pub fn new(nx: usize, ny: usize, dx_mm: f64, dy_mm: f64, z_um: Vec<f64>) -> Result<Self, SurfaceError> {
        let bad = |m: String| SurfaceError { path: "surface".into(), message: m };
        if nx < 2 || ny < 2 {
            return Err(bad(format!("{nx} x {ny} samples: need at least 2 x 2")));
        }
        if z_um.len() != nx * ny {
            return Err(bad(format!("{} heights for {nx} x {ny} samples", z_um.len())));
        }
        if !(dx_mm > 0.0 && dy_mm > 0.0 && dx_mm.is_finite() && dy_mm.is_finite()) {
            return Err(bad(format!("pitch {dx_mm} x {dy_mm} mm must be positive")));
        }
        Ok(Self { nx, ny, dx_mm, dy_mm, z_um })
    }

    /// A surface sampled from a function of (x, y) in mm returning µm.
    pub fn from_fn(
        nx: usize,
        ny: usize,
        dx_mm: f64,
        dy_mm: f64,
        f: impl Fn(f64, f64) -> f64,
    ) -> Result<Self, SurfaceError> {
        let z = (0..nx * ny).map(|i| f((i % nx) as f64 * dx_mm, (i / nx) as f64 * dy_mm)).collect();
        Self::new(nx, ny, dx_mm, dy_mm, z)
    }

    /// Height at (x, y).
    pub fn at(&self, x: usize, y: usize) -> f64 {
        self.z_um[y * self.nx + x]
    }

    /// Number of valid (non-NaN) points.
    pub fn valid_points(&self) -> usize {
        self.z_um.iter().filter(|z| z.is_finite()).count()
    }

    /// Subtract the least-squares plane through the valid points (form removal, order 1).
    pub fn level(&mut self) {
        self.remove_polynomial(1);
    }

    /// Subtract the least-squares bivariate polynomial of total degree `order` (0..=3)
    /// through the valid points. Coordinates are centred and scaled for conditioning.
    pub fn remove_polynomial(&mut self, order: usize) {
        let order = order.min(3);
        let terms: Vec<(i32, i32)> = (0..=order as i32).flat_map(|d| (0..=d).map(move |i| (d - i, i))).collect();
        let m = terms.len();
        let (cx, cy) = ((self.nx - 1) as f64 / 2.0, (self.ny - 1) as f64 / 2.0);
        let basis = |x: usize, y: usize| -> Vec<f64> {
            let (u, v) = ((x as f64 - cx) / cx.max(1.0), (y as f64 - cy) / cy.max(1.0));
            terms.iter().map(|&(a, b)| u.powi(a) * v.powi(b)).collect()
        };
        let mut ata = vec![0.0; m * m];
        let mut atz = vec![0.0; m];
        for y in 0..self.ny {
            for x in 0..self.nx {
                let z = self.at(x, y);
                if !z.is_finite() {
                    continue;
                }
                let b = basis(x, y);
                for i in 0..m {
                    atz[i] += b[i] * z;
                    for j in 0..m {
                        ata[i * m + j] += b[i] * b[j];
                    }
                }
            }
        }
        let Some(coef) = solve(&mut ata, &mut atz, m) else { return };
        for y in 0..self.ny {
            for x in 0..self.nx {
                let b = basis(x, y);
                let fit: f64 = b.iter().zip(&coef).map(|(b, c)| b * c).sum();
                self.z_um[y * self.nx + x] -= fit;
            }
        }
    }

    /// Read a surface file by extension: `.x3p` (ISO 5436-2).
    pub fn load(path: &Path) -> Result<Self, SurfaceError> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("x3p") => read_x3p(path),
            _ => Err(err(path, "unknown surface format (supported: .x3p)")),
        }
    }
}

/// Gaussian elimination with partial pivoting on an m x m system; None if singular.
fn solve(a: &mut [f64], b: &mut [f64], m: usize) -> Option<Vec<f64>> {
    for c in 0..m {
        let p = (c..m).max_by(|&i, &j| a[i * m + c].abs().total_cmp(&a[j * m + c].abs()))?;
        if a[p * m + c].abs() < 1e-300 {
            return None;
        }
        for k in 0..m {
            a.swap(c * m + k, p * m + k);
        }
        b.swap(c, p);
        for r in c + 1..m {
            let f = a[r * m + c] / a[c * m + c];
            for k in c..m {
                a[r * m + k] -= f * a[c * m + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|k| a[r * m + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * m + r];
    }
    Some(x)
}

/// A minimal element tree of main.xml.
#[derive(Default, Debug)]
struct Node {
    text: String,
    children: Vec<(String, Node)>,
}

impl Node {
    fn get(&self, path: &[&str]) -> Option<&Node> {
        let mut n = self;
        for p in path {
            n = &n.children.iter().find(|(k, _)| k == p)?.1;
        }
        Some(n)
    }
    fn text(&self, path: &[&str]) -> Option<&str> {
        self.get(path).map(|n| n.text.trim())
    }
}

fn parse_xml(path: &Path, xml: &str) -> Result<Node, SurfaceError> {
    use quick_xml::events::Event;
    let mut reader = quick_xml::Reader::from_str(xml);
    let mut stack = vec![(String::new(), Node::default())];
    loop {
        match reader.read_event() {
            Err(e) => return Err(err(path, format!("main.xml: {e}"))),
            Ok(Event::Eof) => break,
            Ok(Event::Start(e)) => stack.push((AsRef::<str>::as_ref(&e.name()).to_string(), Node::default())),
            Ok(Event::Empty(e)) => {
                let name = AsRef::<str>::as_ref(&e.name()).to_string();
                stack.last_mut().expect("root").1.children.push((name, Node::default()));
            }
            Ok(Event::End(_)) => {
                let (name, node) = stack.pop().expect("balanced");
                stack.last_mut().ok_or_else(|| err(path, "main.xml: unbalanced"))?.1.children.push((name, node));
            }
            Ok(Event::Text(t)) => stack.last_mut().expect("root").1.text.push_str(&t.xml10_content()),
            Ok(_) => {}
        }
    }
    if stack.len() != 1 {
        return Err(err(path, "main.xml: truncated"));
    }
    Ok(stack.pop().expect("root").1)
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
    let mut xml = String::new();
    zip.by_name(&main)
        .map_err(|e| err(path, e.to_string()))?
        .read_to_string(&mut xml)
        .map_err(|e| err(path, format!("main.xml: {e}")))?;
    let root = parse_xml(path, &xml)?;
    let field = |p: &[&str]| -> Result<&str, SurfaceError> {
        root.text(p).ok_or_else(|| err(path, format!("main.xml: missing {}", p.join("/"))))
    };
    let num = |p: &[&str]| -> Result<f64, SurfaceError> {
        let t = field(p)?;
        t.parse().map_err(|_| err(path, format!("main.xml: {} = `{t}` is not a number", p.join("/"))))
    };
    let ft = field(&["ISO5436", "Record1", "FeatureType"])?;
    if ft != "SUR" {
        return Err(err(path, format!("FeatureType {ft}: only areal surfaces (SUR) are supported")));
    }
    for ax in ["CX", "CY"] {
        let t = field(&["ISO5436", "Record1", "Axes", ax, "AxisType"])?;
        if t != "I" {
            return Err(err(
                path,
                format!("axis {ax} is of type {t}: only incremental (I) x and y axes are supported"),
            ));
        }
    }
    let dx_m = num(&["ISO5436", "Record1", "Axes", "CX", "Increment"])?;
    let dy_m = num(&["ISO5436", "Record1", "Axes", "CY", "Increment"])?;
    let z_type = field(&["ISO5436", "Record1", "Axes", "CZ", "DataType"])?.to_string();
    let z_inc = root
        .text(&["ISO5436", "Record1", "Axes", "CZ", "Increment"])
        .and_then(|t| t.parse::<f64>().ok())
        .unwrap_or(1.0);
    let z_off =
        root.text(&["ISO5436", "Record1", "Axes", "CZ", "Offset"]).and_then(|t| t.parse::<f64>().ok()).unwrap_or(0.0);
    let nx = num(&["ISO5436", "Record3", "MatrixDimension", "SizeX"])? as usize;
    let ny = num(&["ISO5436", "Record3", "MatrixDimension", "SizeY"])? as usize;
    let nz = num(&["ISO5436", "Record3", "MatrixDimension", "SizeZ"])? as usize;
    if nz != 1 {
        return Err(err(path, format!("SizeZ = {nz}: only single-layer surfaces are supported")));
    }
    let link = field(&["ISO5436", "Record3", "DataLink", "PointDataLink"])?;
    let mut bin = Vec::new();
    zip.by_name(&format!("{prefix}{link}"))
        .map_err(|e| err(path, format!("point data {link}: {e}")))?
        .read_to_end(&mut bin)
        .map_err(|e| err(path, format!("point data {link}: {e}")))?;
    let n = nx * ny;
    let size = match z_type.as_str() {
        "D" | "L" => 8,
        "F" | "I" => 4,
        t => return Err(err(path, format!("CZ DataType {t} is not supported (D, F, L, I)"))),
    };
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
    Surface::new(nx, ny, dx_m * 1e3, dy_m * 1e3, z_um).map_err(|e| err(path, e.message))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_removal_leaves_the_residual() {
        let mut s = Surface::from_fn(40, 30, 0.01, 0.01, |x, y| 3.0 + 20.0 * x - 7.0 * y + (x * 900.0).sin()).unwrap();
        s.level();
        // What is left is the sine, minus its own (small) planar part.
        let resid = s
            .z_um
            .iter()
            .enumerate()
            .map(|(i, z)| (z - ((i % 40) as f64 * 0.01 * 900.0).sin()).abs())
            .fold(0.0, f64::max);
        assert!(resid < 0.2, "{resid}");
        let mean: f64 = s.z_um.iter().sum::<f64>() / s.z_um.len() as f64;
        assert!(mean.abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_sizes() {
        assert!(Surface::new(3, 3, 0.1, 0.1, vec![0.0; 8]).is_err());
        assert!(Surface::new(3, 3, 0.0, 0.1, vec![0.0; 9]).is_err());
    }
}
