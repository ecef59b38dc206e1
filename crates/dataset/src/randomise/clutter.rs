//! What a sample's lamps and clutter are: the records `[randomise]` draws and labels keep.

use serde::{Deserialize, Serialize};

/// A lamp drawn by `extra_lamps`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lamp {
    /// The direction its light travels, world frame (unit; downwards).
    pub direction: [f32; 3],
    /// Its irradiance, as `lights.key_irradiance`.
    pub irradiance: f32,
}

/// Where a piece of clutter is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClutterRole {
    /// Standing on the stage beside the part.
    Distractor,
    /// Between the camera and the part.
    Occluder,
}

/// The shape of a piece of clutter, centred on its model origin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClutterShape {
    /// A cube of edge `size_mm`.
    Box,
    /// A cylinder of diameter and height `size_mm`, its axis along model z.
    Cylinder,
    /// A sphere of diameter `size_mm`.
    Sphere,
}

impl ClutterShape {
    /// All shapes, in the order draws index them.
    pub const ALL: [ClutterShape; 3] = [ClutterShape::Box, ClutterShape::Cylinder, ClutterShape::Sphere];
}

/// One piece of clutter a sample drew.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clutter {
    /// Distractor or occluder.
    pub role: ClutterRole,
    /// Its shape.
    pub shape: ClutterShape,
    /// Its size, mm.
    pub size_mm: f32,
    /// Its linear-RGB colour (one of the palette's).
    pub color: [f32; 3],
    /// The uniforms its placement is made from (see `scene::place_clutter`).
    pub place: [f32; 6],
    /// Where it was drawn: its model (centred at the origin) in the OpenCV camera frame, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cam_from_model: Option<photopose_render::pose::Isometry3>,
}
