//! Reading and writing calibration files: OpenCV FileStorage (YAML and XML), ROS
//! `camera_info` YAML, COLMAP `cameras.txt`, BOP `camera.json` and photopose's own TOML/JSON.
//!
//! Every reader reports errors as [`CameraError::File`] naming the file and the field.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Camera, CameraError, Distortion, DistortionModel};

/// The calibration file formats photopose reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraFormat {
    /// OpenCV FileStorage YAML (`%YAML:1.0`, `!!opencv-matrix`).
    OpencvYaml,
    /// OpenCV FileStorage XML (`<opencv_storage>`).
    OpencvXml,
    /// ROS `camera_info` YAML (plumb_bob, rational_polynomial).
    Ros,
    /// COLMAP `cameras.txt`.
    Colmap,
    /// BOP `camera.json` (no distortion).
    Bop,
    /// photopose TOML.
    Toml,
    /// photopose JSON.
    Json,
}

impl std::str::FromStr for CameraFormat {
    type Err = String;
    /// The kebab-case name: opencv-yaml, opencv-xml, ros, colmap, bop, toml, json.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| format!("unknown camera format `{s}` ({})", Self::ALL.map(|f| f.name()).join(", ")))
    }
}

impl CameraFormat {
    /// The kebab-case name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::OpencvYaml => "opencv-yaml",
            Self::OpencvXml => "opencv-xml",
            Self::Ros => "ros",
            Self::Colmap => "colmap",
            Self::Bop => "bop",
            Self::Toml => "toml",
            Self::Json => "json",
        }
    }

    /// Every format, for help texts.
    pub const ALL: [CameraFormat; 7] =
        [Self::OpencvYaml, Self::OpencvXml, Self::Ros, Self::Colmap, Self::Bop, Self::Toml, Self::Json];

    /// The format to write a file of this name in (by extension; `camera*.json` is BOP).
    pub fn for_output(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        Some(match ext.as_str() {
            "yml" | "yaml" => Self::OpencvYaml,
            "xml" => Self::OpencvXml,
            "txt" => Self::Colmap,
            "toml" => Self::Toml,
            "json" if stem.starts_with("camera") || stem.starts_with("scene_camera") => Self::Bop,
            "json" => Self::Json,
            _ => return None,
        })
    }

    /// Detect the format of a file from its extension and contents.
    pub fn detect(path: &Path, text: &str) -> Option<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        match ext.as_str() {
            "yml" | "yaml" => Some(if text.contains("distortion_model") { Self::Ros } else { Self::OpencvYaml }),
            "xml" => Some(Self::OpencvXml),
            "txt" => Some(Self::Colmap),
            "toml" => Some(Self::Toml),
            "json" => {
                let v: serde_json::Value = serde_json::from_str(text).ok()?;
                Some(if v.get("model").is_some() { Self::Json } else { Self::Bop })
            }
            _ => {
                let t = text.trim_start();
                if t.starts_with("%YAML") {
                    Some(Self::OpencvYaml)
                } else if t.starts_with("<?xml") || t.starts_with("<opencv_storage") {
                    Some(Self::OpencvXml)
                } else {
                    None
                }
            }
        }
    }
}

fn file_err(path: &Path, message: impl Into<String>) -> CameraError {
    CameraError::File { path: path.display().to_string(), message: message.into() }
}

/// Load the (first) camera of a calibration file, detecting its format.
pub fn load_camera(path: &Path) -> Result<Camera, CameraError> {
    let mut cams = load_cameras(path)?;
    Ok(cams.remove(0))
}

/// Load every camera of a calibration file (COLMAP files may hold several), detecting its
/// format from the extension and contents. Never returns an empty list.
pub fn load_cameras(path: &Path) -> Result<Vec<Camera>, CameraError> {
    let text = photopose_io::bounded::read_text(path).map_err(|e| file_err(path, e.to_string()))?;
    let format = CameraFormat::detect(path, &text).ok_or_else(|| {
        file_err(path, "unknown calibration format (use .yml/.yaml, .xml, .txt (COLMAP), .json or .toml)")
    })?;
    parse_cameras(path, &text, format)
}

/// Parse calibration text in a known format; `path` only names the source in errors.
pub fn parse_cameras(path: &Path, text: &str, format: CameraFormat) -> Result<Vec<Camera>, CameraError> {
    let cams = match format {
        CameraFormat::OpencvYaml | CameraFormat::Ros => vec![parse_yaml(path, text)?],
        CameraFormat::OpencvXml => vec![parse_opencv_xml(path, text)?],
        CameraFormat::Colmap => parse_colmap(path, text)?,
        CameraFormat::Bop => vec![parse_bop(path, text)?],
        CameraFormat::Toml => {
            let f: CameraFile = toml::from_str(text).map_err(|e| file_err(path, e.to_string()))?;
            vec![f.into_camera().map_err(|e| file_err(path, e.to_string()))?]
        }
        CameraFormat::Json => {
            let f: CameraFile = serde_json::from_str(text).map_err(|e| file_err(path, e.to_string()))?;
            vec![f.into_camera().map_err(|e| file_err(path, e.to_string()))?]
        }
    };
    if cams.is_empty() {
        return Err(file_err(path, "holds no camera"));
    }
    Ok(cams)
}

/// Write a camera in the format its file name implies (see [`CameraFormat::for_output`]),
/// or in `format` when given. The file is written to a temporary name and renamed.
pub fn save_camera(cam: &Camera, path: &Path, format: Option<CameraFormat>) -> Result<(), CameraError> {
    let format = format
        .or_else(|| CameraFormat::for_output(path))
        .ok_or_else(|| file_err(path, "cannot tell the output format from the extension"))?;
    let text = format_camera(cam, format).map_err(|e| file_err(path, e.to_string()))?;
    photopose_io::atomic::write_bytes(path, text.as_bytes()).map_err(|e| file_err(path, e.to_string()))
}

/// Render a camera as text in `format`.
pub fn format_camera(cam: &Camera, format: CameraFormat) -> Result<String, CameraError> {
    Ok(match format {
        CameraFormat::OpencvYaml => write_opencv_yaml(cam),
        CameraFormat::OpencvXml => write_opencv_xml(cam),
        CameraFormat::Ros => write_ros(cam),
        CameraFormat::Colmap => write_colmap(cam),
        CameraFormat::Bop => write_bop(cam)?,
        CameraFormat::Toml => toml::to_string(&CameraFile::from(cam)).expect("camera serialises"),
        CameraFormat::Json => serde_json::to_string_pretty(&CameraFile::from(cam)).expect("camera serialises") + "\n",
    })
}

// ------------------------------------------------------------------------------------------
// photopose TOML / JSON

/// photopose's own camera file (TOML or JSON). Unknown keys are rejected.
///
/// ```toml
/// width = 640
/// height = 480
/// fx = 535.9
/// fy = 535.9
/// cx = 342.3
/// cy = 235.6
/// model = "brown_conrady"            # pinhole | brown_conrady | rational
/// distortion = [-0.27, -0.04, 0.0018, -0.0003, 0.24]   # k1 k2 p1 p2 k3 [k4 k5 k6]
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px (OpenCV convention: top-left pixel centre at 0).
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Distortion model name from the model table.
    pub model: DistortionModel,
    /// The model's parameters in OpenCV order.
    #[serde(default)]
    pub distortion: Vec<f64>,
}

impl From<&Camera> for CameraFile {
    fn from(c: &Camera) -> Self {
        Self {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            model: c.distortion.model(),
            distortion: c.distortion.params().to_vec(),
        }
    }
}

impl CameraFile {
    /// Validate into a [`Camera`].
    pub fn into_camera(self) -> Result<Camera, CameraError> {
        let d = Distortion::new(self.model, &self.distortion)?;
        Camera::new(self.width, self.height, self.fx, self.fy, self.cx, self.cy, d)
    }
}

// ------------------------------------------------------------------------------------------
// OpenCV FileStorage YAML and ROS camera_info

fn parse_yaml(path: &Path, text: &str) -> Result<Camera, CameraError> {
    // OpenCV writes `%YAML:1.0`, which is not a valid YAML 1.2 directive: drop it.
    let body: String = if text.trim_start().starts_with("%YAML") {
        text.trim_start().split_once('\n').map(|x| x.1).unwrap_or("").to_string()
    } else {
        text.to_string()
    };
    let root: serde_yaml::Value =
        serde_yaml::from_str(&body).map_err(|e| file_err(path, format!("invalid YAML: {e}")))?;
    let map = root.as_mapping().ok_or_else(|| file_err(path, "top level is not a mapping"))?;
    fn lookup<'a>(
        map: &'a serde_yaml::Mapping,
        names: &[&'static str],
    ) -> Option<(&'static str, &'a serde_yaml::Value)> {
        names.iter().find_map(|n| map.get(*n).map(|v| (*n, v)))
    }
    let get = |names: &[&'static str]| lookup(map, names);
    let int = |names: &[&'static str]| -> Result<u32, CameraError> {
        let (name, v) = get(names).ok_or_else(|| file_err(path, format!("missing field `{}`", names[0])))?;
        v.as_u64()
            .and_then(|x| u32::try_from(x).ok())
            .ok_or_else(|| file_err(path, format!("field `{name}`: expected a positive integer, got {v:?}")))
    };
    let width = int(&["image_width", "Image_Width", "width"])?;
    let height = int(&["image_height", "Image_Height", "height"])?;
    let (kname, kval) =
        get(&["camera_matrix", "Camera_Matrix", "K"]).ok_or_else(|| file_err(path, "missing field `camera_matrix`"))?;
    let k = yaml_matrix(path, kname, kval)?;
    let distortion = match get(&["distortion_coefficients", "Distortion_Coefficients", "D"]) {
        Some((dname, dval)) => {
            let d = yaml_matrix(path, dname, dval)?;
            if d.rows != 1 && d.cols != 1 && !d.data.is_empty() {
                return Err(file_err(path, format!("field `{dname}`: expected a vector, got {}x{}", d.rows, d.cols)));
            }
            if let Some(model) = map.get("distortion_model").and_then(|m| m.as_str()) {
                ros_distortion(path, model, &d.data)?
            } else {
                Distortion::from_opencv(&d.data).map_err(|e| file_err(path, format!("field `{dname}`: {e}")))?
            }
        }
        None => Distortion::none(),
    };
    camera_from_k(path, kname, width, height, &k, distortion)
}

fn ros_distortion(path: &Path, model: &str, d: &[f64]) -> Result<Distortion, CameraError> {
    let want = match model {
        "plumb_bob" => DistortionModel::BrownConrady,
        "rational_polynomial" => DistortionModel::Rational,
        "none" | "" => DistortionModel::Pinhole,
        other => {
            return Err(file_err(
                path,
                format!("field `distortion_model`: `{other}` is not supported (plumb_bob, rational_polynomial)"),
            ));
        }
    };
    let mut p = d.to_vec();
    if want == DistortionModel::BrownConrady && p.len() == 4 {
        p.push(0.0);
    }
    if p.len() != want.num_params() {
        return Err(file_err(
            path,
            format!("field `distortion_coefficients`: {model} takes {} values, got {}", want.num_params(), d.len()),
        ));
    }
    Distortion::new(want, &p).map_err(|e| file_err(path, format!("field `distortion_coefficients`: {e}")))
}

struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

fn yaml_matrix(path: &Path, name: &str, v: &serde_yaml::Value) -> Result<Matrix, CameraError> {
    let v = match v {
        serde_yaml::Value::Tagged(t) => &t.value,
        other => other,
    };
    let bad = |msg: String| file_err(path, format!("field `{name}`: {msg}"));
    let data_v = v.get("data").ok_or_else(|| bad("missing `data`".into()))?;
    let seq = data_v.as_sequence().ok_or_else(|| bad("`data` is not a list".into()))?;
    let data = seq
        .iter()
        .enumerate()
        .map(|(i, x)| x.as_f64().ok_or_else(|| bad(format!("data[{i}] = {x:?} is not a number"))))
        .collect::<Result<Vec<_>, _>>()?;
    let dim = |key: &str| -> Result<Option<usize>, CameraError> {
        match v.get(key) {
            None => Ok(None),
            Some(x) => x.as_u64().map(|n| Some(n as usize)).ok_or_else(|| bad(format!("`{key}` is not an integer"))),
        }
    };
    let rows = dim("rows")?.unwrap_or(1);
    let cols = dim("cols")?.unwrap_or(data.len());
    matrix(rows, cols, data).map_err(bad)
}

fn camera_from_k(
    path: &Path,
    field: &str,
    width: u32,
    height: u32,
    k: &Matrix,
    distortion: Distortion,
) -> Result<Camera, CameraError> {
    if k.rows != 3 || k.cols != 3 {
        return Err(file_err(path, format!("field `{field}`: expected a 3x3 matrix, got {}x{}", k.rows, k.cols)));
    }
    let d = &k.data;
    if d[1] != 0.0 || d[3] != 0.0 || d[6] != 0.0 || d[7] != 0.0 || d[8] != 1.0 {
        return Err(file_err(
            path,
            format!("field `{field}`: not an intrinsic matrix [fx 0 cx; 0 fy cy; 0 0 1] (skew is not supported)"),
        ));
    }
    // Camera's own errors name the quantity (fx, image side, lens model).
    Camera::new(width, height, d[0], d[4], d[2], d[5], distortion).map_err(|e| file_err(path, e.to_string()))
}

fn yaml_list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
    format!("[ {} ]", items.join(", "))
}

fn write_opencv_yaml(c: &Camera) -> String {
    let d = opencv_coeffs(c);
    let mut s = String::from("%YAML:1.0\n---\n");
    let _ = writeln!(s, "image_width: {}", c.width);
    let _ = writeln!(s, "image_height: {}", c.height);
    let _ = writeln!(
        s,
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {}",
        yaml_list(&c.k_row_major())
    );
    let _ = writeln!(
        s,
        "distortion_coefficients: !!opencv-matrix\n   rows: {}\n   cols: 1\n   dt: d\n   data: {}",
        d.len(),
        yaml_list(&d)
    );
    s
}

/// OpenCV's coefficient vector for a camera: 5 values for pinhole and Brown-Conrady, 8 for
/// rational.
fn opencv_coeffs(c: &Camera) -> Vec<f64> {
    match c.distortion.model() {
        DistortionModel::Pinhole => vec![0.0; 5],
        _ => c.distortion.params().to_vec(),
    }
}

fn write_ros(c: &Camera) -> String {
    let (model, d) = match c.distortion.model() {
        DistortionModel::Rational => ("rational_polynomial", c.distortion.params().to_vec()),
        _ => ("plumb_bob", opencv_coeffs(c)),
    };
    let p = [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0];
    let mut s = String::new();
    let _ = writeln!(s, "image_width: {}\nimage_height: {}\ncamera_name: photopose", c.width, c.height);
    let _ = writeln!(s, "camera_matrix:\n  rows: 3\n  cols: 3\n  data: {}", yaml_list(&c.k_row_major()));
    let _ = writeln!(s, "distortion_model: {model}");
    let _ = writeln!(s, "distortion_coefficients:\n  rows: 1\n  cols: {}\n  data: {}", d.len(), yaml_list(&d));
    let _ = writeln!(
        s,
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {}",
        yaml_list(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    );
    let _ = writeln!(s, "projection_matrix:\n  rows: 3\n  cols: 4\n  data: {}", yaml_list(&p));
    s
}

// ------------------------------------------------------------------------------------------
// OpenCV FileStorage XML

type XmlNode<'a, 'i> = roxmltree::Node<'a, 'i>;

/// The first child element with one of `names`, and the name it has.
fn xml_child<'a, 'i>(node: XmlNode<'a, 'i>, names: &[&str]) -> Option<(String, XmlNode<'a, 'i>)> {
    photopose_io::xml::child(node, names).map(|n| (n.tag_name().name().to_string(), n))
}

fn parse_opencv_xml(path: &Path, text: &str) -> Result<Camera, CameraError> {
    let doc = photopose_io::xml::parse(text).map_err(|e| file_err(path, e.to_string()))?;
    let storage = doc.root_element();
    if storage.tag_name().name() != "opencv_storage" {
        return Err(file_err(path, "no <opencv_storage> element"));
    }
    let int = |names: &[&str]| -> Result<u32, CameraError> {
        let (name, n) =
            xml_child(storage, names).ok_or_else(|| file_err(path, format!("missing field `{}`", names[0])))?;
        let t = photopose_io::xml::text(n);
        t.parse().map_err(|_| file_err(path, format!("field `{name}`: `{t}` is not a positive integer")))
    };
    let (kname, knode) = xml_child(storage, &["camera_matrix", "Camera_Matrix"])
        .ok_or_else(|| file_err(path, "missing field `camera_matrix`"))?;
    let width = int(&["image_width", "Image_Width"])?;
    let height = int(&["image_height", "Image_Height"])?;
    let k = xml_matrix(path, &kname, knode)?;
    let distortion = match xml_child(storage, &["distortion_coefficients", "Distortion_Coefficients"]) {
        Some((dname, dnode)) => {
            let d = xml_matrix(path, &dname, dnode)?;
            Distortion::from_opencv(&d.data).map_err(|e| file_err(path, format!("field `{dname}`: {e}")))?
        }
        None => Distortion::none(),
    };
    camera_from_k(path, &kname, width, height, &k, distortion)
}

fn xml_matrix(path: &Path, name: &str, node: XmlNode) -> Result<Matrix, CameraError> {
    let bad = |msg: String| file_err(path, format!("field `{name}`: {msg}"));
    let dim = |key: &str| -> Result<usize, CameraError> {
        let (_, n) = xml_child(node, &[key]).ok_or_else(|| bad(format!("missing <{key}>")))?;
        photopose_io::xml::text(n).parse().map_err(|_| bad(format!("<{key}> is not an integer")))
    };
    let (rows, cols) = (dim("rows")?, dim("cols")?);
    let (_, data) = xml_child(node, &["data"]).ok_or_else(|| bad("missing <data>".into()))?;
    let data = photopose_io::xml::text(data)
        .split_whitespace()
        .enumerate()
        .map(|(i, t)| t.parse::<f64>().map_err(|_| bad(format!("data[{i}] = `{t}` is not a number"))))
        .collect::<Result<Vec<_>, _>>()?;
    matrix(rows, cols, data).map_err(bad)
}

/// A matrix whose declared size matches its data (checked without overflow).
fn matrix(rows: usize, cols: usize, data: Vec<f64>) -> Result<Matrix, String> {
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(format!("{rows}x{cols} matrix but {} data values", data.len()));
    }
    Ok(Matrix { rows, cols, data })
}

fn write_opencv_xml(c: &Camera) -> String {
    let mat = |name: &str, rows: usize, cols: usize, v: &[f64]| {
        let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        format!(
            "<{name} type_id=\"opencv-matrix\">\n  <rows>{rows}</rows>\n  <cols>{cols}</cols>\n  <dt>d</dt>\n  <data>\n    {}</data></{name}>\n",
            items.join(" ")
        )
    };
    let d = opencv_coeffs(c);
    format!(
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>{}</image_width>\n<image_height>{}</image_height>\n{}{}</opencv_storage>\n",
        c.width,
        c.height,
        mat("camera_matrix", 3, 3, &c.k_row_major()),
        mat("distortion_coefficients", d.len(), 1, &d)
    )
}

// ------------------------------------------------------------------------------------------
// COLMAP cameras.txt

/// COLMAP's camera models that map onto photopose's table, with their parameter counts.
const COLMAP_MODELS: [(&str, usize); 6] =
    [("SIMPLE_PINHOLE", 3), ("PINHOLE", 4), ("SIMPLE_RADIAL", 4), ("RADIAL", 5), ("OPENCV", 8), ("FULL_OPENCV", 12)];

fn parse_colmap(path: &Path, text: &str) -> Result<Vec<Camera>, CameraError> {
    let mut cams = BTreeMap::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |msg: String| file_err(path, format!("line {}: {msg}", lineno + 1));
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() < 4 {
            return Err(at("expected `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`".into()));
        }
        let id: u64 = tok[0].parse().map_err(|_| at(format!("CAMERA_ID `{}` is not an integer", tok[0])))?;
        let model = tok[1];
        let &(_, n) = COLMAP_MODELS.iter().find(|(m, _)| *m == model).ok_or_else(|| {
            at(format!(
                "model `{model}` is not supported (supported: {})",
                COLMAP_MODELS.iter().map(|(m, _)| *m).collect::<Vec<_>>().join(", ")
            ))
        })?;
        let w: u32 = tok[2].parse().map_err(|_| at(format!("WIDTH `{}` is not an integer", tok[2])))?;
        let h: u32 = tok[3].parse().map_err(|_| at(format!("HEIGHT `{}` is not an integer", tok[3])))?;
        let p = tok[4..]
            .iter()
            .map(|t| t.parse::<f64>().map_err(|_| at(format!("parameter `{t}` is not a number"))))
            .collect::<Result<Vec<_>, _>>()?;
        if p.len() != n {
            return Err(at(format!("{model} takes {n} parameters, got {}", p.len())));
        }
        // COLMAP puts the centre of the top-left pixel at (0.5, 0.5); OpenCV at (0, 0).
        let (fx, fy, cx, cy, d) = match model {
            "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], Distortion::none()),
            "PINHOLE" => (p[0], p[1], p[2], p[3], Distortion::none()),
            "SIMPLE_RADIAL" => (p[0], p[0], p[1], p[2], Distortion::brown_conrady(p[3], 0.0, 0.0, 0.0, 0.0)),
            "RADIAL" => (p[0], p[0], p[1], p[2], Distortion::brown_conrady(p[3], p[4], 0.0, 0.0, 0.0)),
            "OPENCV" => (p[0], p[1], p[2], p[3], Distortion::brown_conrady(p[4], p[5], p[6], p[7], 0.0)),
            // FULL_OPENCV without the denominator terms is plain Brown-Conrady.
            _ if p[9] == 0.0 && p[10] == 0.0 && p[11] == 0.0 => {
                (p[0], p[1], p[2], p[3], Distortion::brown_conrady(p[4], p[5], p[6], p[7], p[8]))
            }
            _ => (
                p[0],
                p[1],
                p[2],
                p[3],
                Distortion::new(DistortionModel::Rational, &[p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11]])
                    .map_err(|e| at(e.to_string()))?,
            ),
        };
        let cam = Camera::new(w, h, fx, fy, cx - 0.5, cy - 0.5, d).map_err(|e| at(e.to_string()))?;
        if cams.insert(id, cam).is_some() {
            return Err(at(format!("CAMERA_ID {id} appears twice")));
        }
    }
    if cams.is_empty() {
        return Err(file_err(path, "no camera lines"));
    }
    Ok(cams.into_values().collect())
}

fn write_colmap(c: &Camera) -> String {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = c.distortion.coeffs();
    let (cx, cy) = (c.cx + 0.5, c.cy + 0.5);
    let (model, params): (&str, Vec<f64>) = match c.distortion.model() {
        DistortionModel::Pinhole => ("PINHOLE", vec![c.fx, c.fy, cx, cy]),
        DistortionModel::BrownConrady if k3 == 0.0 => ("OPENCV", vec![c.fx, c.fy, cx, cy, k1, k2, p1, p2]),
        _ => ("FULL_OPENCV", vec![c.fx, c.fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]),
    };
    let p: Vec<String> = params.iter().map(|x| format!("{x:?}")).collect();
    format!(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n1 {model} {} {} {}\n",
        c.width,
        c.height,
        p.join(" ")
    )
}

// ------------------------------------------------------------------------------------------
// BOP camera.json

#[derive(Serialize, Deserialize)]
struct BopCamera {
    cx: f64,
    cy: f64,
    #[serde(default = "one", skip_deserializing)]
    depth_scale: f64,
    fx: f64,
    fy: f64,
    height: u32,
    width: u32,
}

fn one() -> f64 {
    1.0
}

fn parse_bop(path: &Path, text: &str) -> Result<Camera, CameraError> {
    let b: BopCamera = serde_json::from_str(text).map_err(|e| file_err(path, format!("BOP camera.json: {e}")))?;
    Camera::pinhole(b.width, b.height, b.fx, b.fy, b.cx, b.cy).map_err(|e| file_err(path, e.to_string()))
}

fn write_bop(c: &Camera) -> Result<String, CameraError> {
    if !c.distortion.is_identity() {
        return Err(CameraError::Invalid(
            "BOP camera.json has no distortion terms; undistort the images first or pick another format".into(),
        ));
    }
    let b = BopCamera { cx: c.cx, cy: c.cy, depth_scale: 1.0, fx: c.fx, fy: c.fy, height: c.height, width: c.width };
    Ok(serde_json::to_string_pretty(&b).expect("serialises") + "\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cams() -> Vec<Camera> {
        vec![
            Camera::pinhole(640, 480, 500.5, 501.25, 319.75, 241.125).unwrap(),
            Camera::new(
                2448,
                2048,
                3500.1,
                3502.2,
                1230.3,
                1019.7,
                Distortion::brown_conrady(-0.02, 0.01, 1e-4, -2e-4, 0.0),
            )
            .unwrap(),
            Camera::new(
                640,
                480,
                535.9,
                535.9,
                342.3,
                235.6,
                Distortion::brown_conrady(-0.27, -0.04, 0.0018, -0.0003, 0.24),
            )
            .unwrap(),
            Camera::new(
                1280,
                960,
                900.0,
                905.0,
                641.0,
                478.0,
                Distortion::new(DistortionModel::Rational, &[0.3, -0.1, 5e-4, -3e-4, 0.02, 0.55, -0.05, 0.01]).unwrap(),
            )
            .unwrap(),
        ]
    }

    fn same(a: &Camera, b: &Camera, tol: f64) -> bool {
        a.width == b.width
            && a.height == b.height
            && (a.fx - b.fx).abs() <= tol
            && (a.fy - b.fy).abs() <= tol
            && (a.cx - b.cx).abs() <= tol
            && (a.cy - b.cy).abs() <= tol
            && a.distortion.coeffs().iter().zip(b.distortion.coeffs()).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn every_format_round_trips() {
        let p = Path::new("mem");
        for cam in cams() {
            for f in CameraFormat::ALL {
                assert_eq!(f.name().parse::<CameraFormat>(), Ok(f));
                let text = match format_camera(&cam, f) {
                    Ok(t) => t,
                    Err(_) => {
                        assert_eq!(f, CameraFormat::Bop);
                        assert!(!cam.distortion.is_identity());
                        continue;
                    }
                };
                let back = parse_cameras(p, &text, f).unwrap_or_else(|e| panic!("{f:?}: {e}\n{text}"));
                // COLMAP adds and subtracts 0.5, which can cost an ulp.
                assert!(same(&cam, &back[0], 1e-12), "{f:?}: {cam:?} vs {:?}", back[0]);
            }
        }
    }

    #[test]
    fn colmap_pixel_centre_converted() {
        let text = "# c\n3 SIMPLE_RADIAL 640 480 500 320 240 -0.1\n1 PINHOLE 100 80 50 51 50 40\n";
        let cams = parse_colmap(Path::new("cameras.txt"), text).unwrap();
        // Sorted by CAMERA_ID.
        assert_eq!(cams[0].width, 100);
        assert_eq!((cams[0].cx, cams[0].cy), (49.5, 39.5));
        assert_eq!((cams[1].fx, cams[1].fy, cams[1].cx, cams[1].cy), (500.0, 500.0, 319.5, 239.5));
        assert_eq!(cams[1].distortion.params(), &[-0.1, 0.0, 0.0, 0.0, 0.0]);
        // A COLMAP camera whose principal point is the image centre in COLMAP terms is the
        // centre in OpenCV terms too: (w/2, h/2) -> (w/2 - 0.5, h/2 - 0.5).
        let e = parse_colmap(Path::new("cameras.txt"), "1 THIN_PRISM_FISHEYE 1 1 1").unwrap_err();
        assert!(e.to_string().contains("cameras.txt: line 1: model `THIN_PRISM_FISHEYE`"), "{e}");
        let e = parse_colmap(Path::new("cameras.txt"), "1 PINHOLE 10 10 1 2 3").unwrap_err();
        assert!(e.to_string().contains("takes 4 parameters"), "{e}");
    }

    #[test]
    fn every_colmap_model() {
        let text = "1 SIMPLE_PINHOLE 100 80 50 50 40\n2 RADIAL 100 80 60 50 40 -0.1 0.02\n3 OPENCV 100 80 60 61 50 40 -0.1 0.02 0.001 -0.002\n4 FULL_OPENCV 100 80 60 61 50 40 -0.1 0.02 0.001 -0.002 0.003 0.1 0.01 0.001\n";
        let c = parse_colmap(Path::new("cameras.txt"), text).unwrap();
        assert_eq!((c[0].fx, c[0].fy, c[0].cx, c[0].cy), (50.0, 50.0, 49.5, 39.5));
        assert_eq!(c[0].distortion.model(), DistortionModel::Pinhole);
        assert_eq!(c[1].distortion.params(), &[-0.1, 0.02, 0.0, 0.0, 0.0]);
        assert_eq!((c[2].fx, c[2].fy), (60.0, 61.0));
        assert_eq!(c[2].distortion.params(), &[-0.1, 0.02, 0.001, -0.002, 0.0]);
        assert_eq!(c[3].distortion.model(), DistortionModel::Rational);
        assert_eq!(c[3].distortion.params(), &[-0.1, 0.02, 0.001, -0.002, 0.003, 0.1, 0.01, 0.001]);
    }

    #[test]
    fn opencv_xml_with_old_names() {
        let text = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<Image_Width>640</Image_Width>\n<Image_Height>480</Image_Height>\n<Camera_Matrix type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n  <data>\n    6.5746697944293521e+002 0. 3.1950000000000000e+002 0.\n    6.5746697944293521e+002 2.3950000000000000e+002 0. 0. 1.</data></Camera_Matrix>\n<Distortion_Coefficients type_id=\"opencv-matrix\">\n  <rows>5</rows>\n  <cols>1</cols>\n  <dt>d</dt>\n  <data>\n    -4.1802327176423804e-001 5.0715244063187526e-001 0. 0.\n    -5.7843597214487474e-001</data></Distortion_Coefficients>\n</opencv_storage>\n";
        let c = parse_opencv_xml(Path::new("out_camera_data.xml"), text).unwrap();
        assert_eq!((c.width, c.fx, c.cx, c.cy), (640, 6.5746697944293521e+002, 319.5, 239.5));
        assert_eq!(
            c.distortion.params(),
            &[-4.1802327176423804e-001, 5.0715244063187526e-001, 0.0, 0.0, -5.7843597214487474e-001]
        );
    }

    #[test]
    fn ros_camera_info() {
        let text = "image_width: 640\nimage_height: 480\ncamera_name: c\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0, 0, 0]\n";
        let c = parse_cameras(Path::new("info.yaml"), text, CameraFormat::Ros).unwrap();
        assert_eq!(c[0].distortion.params(), &[-0.1, 0.01, 0.0, 0.0, 0.0]);
        let bad = text.replace("plumb_bob", "equidistant");
        let e = parse_cameras(Path::new("info.yaml"), &bad, CameraFormat::Ros).unwrap_err();
        assert!(e.to_string().contains("distortion_model"), "{e}");
    }

    #[test]
    fn malformed_files_name_the_field() {
        let p = Path::new("calib.yml");
        let e = parse_yaml(p, "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n").unwrap_err();
        assert_eq!(e.to_string(), "calib.yml: missing field `camera_matrix`");
        let e = parse_yaml(
            p,
            "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [1, 0, 2, 0, 1]\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("field `camera_matrix`: 3x3 matrix but 5 data values"), "{e}");
        let e = parse_yaml(p, "image_width: -3\n").unwrap_err();
        assert!(e.to_string().contains("field `image_width`"), "{e}");
        let e = parse_opencv_xml(Path::new("c.xml"), "<?xml version=\"1.0\"?>\n<opencv_storage><image_width>640")
            .unwrap_err();
        assert!(e.to_string().starts_with("c.xml:"), "{e}");
        let e = parse_cameras(
            Path::new("c.toml"),
            "width = 1\nheight = 1\nfx = 1\nfy = 1\ncx = 0\ncy = 0\nmodel = \"pinhole\"\nextra = 1\n",
            CameraFormat::Toml,
        )
        .unwrap_err();
        assert!(e.to_string().contains("extra"), "{e}");
    }
}
