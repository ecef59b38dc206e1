//! The input limits. Every reader checks its sizes against these before it allocates or
//! asks the GPU for anything; [`TABLE`] lists them for the documentation and `photopose
//! doctor --limits`.

/// Longest side of any image (calibration, render target, texture, photograph), pixels.
/// The renderer also checks the device's own 2D texture limit, which may be lower.
pub const MAX_IMAGE_SIDE: u64 = 16_384;
/// Pixels of any image (width x height): 2^26, about 67 Mpx (13 times the rig's 5 Mpx).
pub const MAX_IMAGE_PIXELS: u64 = 1 << 26;
/// Triangles of a mesh.
pub const MAX_TRIANGLES: u64 = 20_000_000;
/// Vertices of a mesh.
pub const MAX_VERTICES: u64 = 60_000_000;
/// Bytes of a mesh file.
pub const MAX_MESH_FILE_BYTES: u64 = 2 << 30;
/// Node instances visited while flattening a glTF scene graph (a DAG can expand
/// exponentially; a cycle is refused on its own).
pub const MAX_SCENE_NODES: u64 = 100_000;
/// Lights in one frame (key, fill, ring lamps and extra lights together).
pub const MAX_LIGHTS: u64 = 32;
/// Background photographs one rig's `[randomise]` folder may hold.
pub const MAX_BACKGROUND_IMAGES: u64 = 256;
/// Samples in one dataset.
pub const MAX_SAMPLES: u64 = 10_000_000;
/// Points of a measured or synthesised surface.
pub const MAX_SURFACE_POINTS: u64 = 1 << 25;
/// Side of a synthesised texture tile, texels.
pub const MAX_TEXTURE_SIDE: u64 = 4_096;
/// Powder particles placed on one synthesised tile.
pub const MAX_POWDER_PARTICLES: u64 = 20_000_000;
/// Bytes a compressed stream or archive member may expand to.
pub const MAX_DECOMPRESSED_BYTES: u64 = 1 << 30;
/// Bytes of an XML document (calibrations, X3P main.xml: metadata, never bulk data).
pub const MAX_XML_BYTES: u64 = 16 << 20;
/// Bytes of a text or JSON file read whole (calibrations, poses, rigs, labels, manifests).
pub const MAX_TEXT_BYTES: u64 = 256 << 20;
/// Nesting depth of an XML document.
pub const MAX_XML_DEPTH: u64 = 64;
/// Nodes (elements, text, attributes) of an XML document.
pub const MAX_XML_NODES: u64 = 1_000_000;
/// Trainable parameters of a network bundle (4 bytes each).
pub const MAX_NET_PARAMETERS: u64 = 200_000_000;
/// Supersampling factor of a render (per axis).
pub const MAX_SUPERSAMPLE: u64 = 8;

/// Every limit: name, value, unit, what it bounds.
pub const TABLE: &[(&str, u64, &str, &str)] = &[
    ("MAX_IMAGE_SIDE", MAX_IMAGE_SIDE, "px", "longest side of any image"),
    ("MAX_IMAGE_PIXELS", MAX_IMAGE_PIXELS, "px", "width x height of any image"),
    ("MAX_TRIANGLES", MAX_TRIANGLES, "triangles", "triangles of a mesh"),
    ("MAX_VERTICES", MAX_VERTICES, "vertices", "vertices of a mesh"),
    ("MAX_MESH_FILE_BYTES", MAX_MESH_FILE_BYTES, "bytes", "size of a mesh file"),
    ("MAX_SCENE_NODES", MAX_SCENE_NODES, "nodes", "glTF node instances after flattening"),
    ("MAX_LIGHTS", MAX_LIGHTS, "lights", "lights in one frame"),
    (
        "MAX_BACKGROUND_IMAGES",
        MAX_BACKGROUND_IMAGES,
        "images",
        "background photographs in a rig's `[randomise]` folder",
    ),
    ("MAX_SAMPLES", MAX_SAMPLES, "samples", "samples in one dataset"),
    ("MAX_SURFACE_POINTS", MAX_SURFACE_POINTS, "points", "points of a surface"),
    ("MAX_TEXTURE_SIDE", MAX_TEXTURE_SIDE, "texels", "side of a synthesised texture"),
    ("MAX_POWDER_PARTICLES", MAX_POWDER_PARTICLES, "particles", "powder particles on one tile"),
    ("MAX_DECOMPRESSED_BYTES", MAX_DECOMPRESSED_BYTES, "bytes", "expanded size of a compressed stream"),
    ("MAX_TEXT_BYTES", MAX_TEXT_BYTES, "bytes", "text or JSON file read whole"),
    ("MAX_XML_BYTES", MAX_XML_BYTES, "bytes", "XML document"),
    ("MAX_XML_DEPTH", MAX_XML_DEPTH, "levels", "nesting depth of an XML document"),
    ("MAX_XML_NODES", MAX_XML_NODES, "nodes", "nodes of an XML document"),
    ("MAX_NET_PARAMETERS", MAX_NET_PARAMETERS, "parameters", "trainable parameters of a bundle"),
    ("MAX_SUPERSAMPLE", MAX_SUPERSAMPLE, "x", "supersampling factor per axis"),
];

/// A value above its limit.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} is {value}, above the limit of {limit} ({name})")]
pub struct Exceeded {
    /// The field or quantity, as the user would name it.
    pub field: String,
    /// Its value.
    pub value: u128,
    /// The limit.
    pub limit: u64,
    /// The limit's name in [`TABLE`].
    pub name: &'static str,
}

/// Check `value` (of `field`) against the limit called `name` in [`TABLE`].
///
/// # Panics
/// If `name` is not in [`TABLE`] (a programming error, caught by the tests).
pub fn check_limit(field: impl Into<String>, value: impl Into<u128>, name: &'static str) -> Result<(), Exceeded> {
    let limit = limit(name);
    let value = value.into();
    if value > limit as u128 {
        return Err(Exceeded { field: field.into(), value, limit, name });
    }
    Ok(())
}

/// The value of the limit called `name`.
///
/// # Panics
/// If `name` is not in [`TABLE`].
pub fn limit(name: &str) -> u64 {
    TABLE.iter().find(|l| l.0 == name).map(|l| l.1).unwrap_or_else(|| panic!("no limit named {name}"))
}

/// The table as Markdown (name, value, unit, what it bounds).
pub fn markdown() -> String {
    let mut s = String::from("| limit | value | unit | bounds |\n|---|---|---|---|\n");
    for (name, value, unit, what) in TABLE {
        s.push_str(&format!("| `{name}` | {value} | {unit} | {what} |\n"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_names_each_constant_once() {
        let mut names: Vec<_> = TABLE.iter().map(|l| l.0).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), TABLE.len());
        assert_eq!(limit("MAX_LIGHTS"), MAX_LIGHTS);
    }

    #[test]
    fn the_documented_table_is_the_code_table() {
        let doc = include_str!("../../../docs/hardening.md");
        assert!(doc.contains(&markdown()), "docs/hardening.md: paste `photopose doctor --limits` into its table");
    }

    #[test]
    fn check_names_field_value_and_limit() {
        assert!(check_limit("ring_lamps", 32u64, "MAX_LIGHTS").is_ok());
        let e = check_limit("rig.toml: lights.ring_lamps", 1_000_000_000_000u64, "MAX_LIGHTS").unwrap_err();
        let s = e.to_string();
        assert!(s.contains("rig.toml: lights.ring_lamps") && s.contains("1000000000000") && s.contains("32"), "{s}");
    }
}
