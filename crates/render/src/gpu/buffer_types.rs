//! GPU buffer types: the uniform and vertex layouts the WGSL shaders declare, field by
//! field (`#[repr(C)]`, 16-byte rows; the shaders' comments say what each slot holds).

use bytemuck::{Pod, Zeroable};

pub(super) const MAX_LIGHTS: usize = 32;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct LightU {
    pub(super) position: [f32; 4],
    pub(super) color: [f32; 4],
    pub(super) spot: [f32; 4],
    pub(super) spot2: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct FrameU {
    pub(super) clip_from_cam: [[f32; 4]; 4],
    pub(super) light_clip_from_cam: [[f32; 4]; 4],
    pub(super) ambient: [f32; 4],
    pub(super) counts: [u32; 4],
    pub(super) shadow: [f32; 4],
    pub(super) lights: [LightU; MAX_LIGHTS],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct ObjectU {
    pub(super) cam_from_model: [[f32; 4]; 4],
    pub(super) id: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct MaterialU {
    pub(super) base_color: [f32; 4],
    pub(super) params: [f32; 4],
    pub(super) flags: [u32; 4],
}

/// One draw (an object's group) of a frame, as the shading pass reads it.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct DrawU {
    /// cam_from_model's rotation columns and translation.
    pub(super) rotation: [[f32; 4]; 3],
    pub(super) translation: [f32; 4],
    /// The material's index in this frame, the object id.
    pub(super) material: [u32; 4],
}

/// The shading passes' view intrinsics and size.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct PassU {
    pub(super) intr: [f32; 4],
    pub(super) sizes: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct PostU {
    pub(super) sizes: [u32; 4],
    pub(super) intr: [f32; 4],
    pub(super) sensor: [f32; 4],
    pub(super) sensor2: [f32; 4],
    pub(super) flags: [u32; 4],
    pub(super) flags2: [u32; 4],
    /// The blur kernel: parameter s, radius (see `discrete_gaussian_parameter`).
    pub(super) blur: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct Vertex {
    pub(super) position: [f32; 3],
    pub(super) normal: [f32; 3],
    pub(super) uv: [f32; 2],
}
