//! GPU buffer types: the uniform, storage and vertex layouts the WGSL shaders declare,
//! field by field and in the same order (`#[repr(C)]`, padded to 16-byte rows as WGSL's
//! uniform layout places them; `_pad` fields are unused).

use bytemuck::{Pod, Zeroable};

pub(super) const MAX_LIGHTS: usize = 32;
pub(super) use crate::{MAX_POINT_SHADOWS, MAX_SHADOW_MAPS};

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
/// One light in the camera frame (shade.wgsl `Light`).
pub(super) struct LightU {
    /// Position (mm), w 1; or the direction towards a directional light, w 0.
    pub(super) position: [f32; 4],
    /// Intensity (point, spot: falls off with d^2) or irradiance (directional); w unused.
    pub(super) color: [f32; 4],
    /// A spot light's axis (unit).
    pub(super) spot_axis: [f32; 3],
    /// Cosine of a spot light's outer cone angle; -2 for other lights.
    pub(super) cos_outer: f32,
    /// Cosine of a spot light's inner cone angle.
    pub(super) cos_inner: f32,
    pub(super) _pad: [f32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
/// One light's shadow map (scene.wgsl and shade.wgsl `ShadowMap`): layer k of the shadow
/// map array belongs to light k of the frame's order.
pub(super) struct ShadowU {
    /// Camera frame to the light's shadow-map clip space.
    pub(super) clip_from_cam: [[f32; 4]; 4],
    /// The lookup's depth bias (NDC).
    pub(super) bias: f32,
    /// The layer was drawn (1/0): the light casts a shadow.
    pub(super) on: u32,
    pub(super) _pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
/// The frame's projection, shadow maps and lights (scene.wgsl and shade.wgsl `Frame`).
pub(super) struct FrameU {
    pub(super) clip_from_cam: [[f32; 4]; 4],
    pub(super) shadows: [ShadowU; MAX_SHADOW_MAPS],
    /// Ambient radiance, rgb; w unused.
    pub(super) ambient: [f32; 4],
    pub(super) light_count: u32,
    /// Lights 1.. below this index have a shadow-map layer (points only; 1: none).
    pub(super) shadowed_end: u32,
    /// Lights 1.. are sorted by kind: points below `points_end`, spots below `spots_end`,
    /// then directional lights.
    pub(super) points_end: u32,
    pub(super) spots_end: u32,
    /// One shadow-map texel in texture coordinates.
    pub(super) shadow_texel: f32,
    pub(super) _pad: [f32; 3],
    pub(super) lights: [LightU; MAX_LIGHTS],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
/// One object's pose and id (scene.wgsl `Object`).
pub(super) struct ObjectU {
    pub(super) cam_from_model: [[f32; 4]; 4],
    pub(super) id: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
/// A material's factors and texture switches (shade.wgsl `Material`).
pub(super) struct MaterialU {
    /// Linear base colour, rgb; w unused.
    pub(super) base_color: [f32; 4],
    pub(super) metallic: f32,
    pub(super) roughness: f32,
    /// Triplanar tile size, mm.
    pub(super) tile_mm: f32,
    /// Scale of the normal maps' tangential components.
    pub(super) normal_strength: f32,
    /// Has a UV base-colour texture (1/0).
    pub(super) uv_texture: u32,
    /// Has triplanar maps (1/0).
    pub(super) triplanar: u32,
    /// Triplanar layers: 1 or 3 (up-skin, walls, down-skin).
    pub(super) layer_count: u32,
    pub(super) _pad: u32,
}

/// One draw (an object's group) of a frame, as the shading pass reads it.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct DrawU {
    /// cam_from_model's rotation columns and translation.
    pub(super) rotation: [[f32; 4]; 3],
    pub(super) translation: [f32; 4],
    /// The material's index in this frame.
    pub(super) material: u32,
    pub(super) object_id: u32,
    pub(super) _pad: [u32; 2],
}

/// The shading passes' view intrinsics and size.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct PassU {
    /// fx, fy, cx, cy of the view.
    pub(super) intr: [f32; 4],
    pub(super) view_size: [u32; 2],
    /// View samples per shading pixel along x and y: 1, or 2 at half rate.
    pub(super) rate: u32,
    pub(super) _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
/// The post pass's sizes, view and sensor (post.wgsl `Post`; its switches are override
/// constants, see `PostKey`).
pub(super) struct PostU {
    pub(super) output_size: [u32; 2],
    pub(super) view_size: [u32; 2],
    /// fx, fy, cx, cy of the view camera.
    pub(super) view_intrinsics: [f32; 4],
    /// The radiance that fills the well.
    pub(super) exposure: f32,
    pub(super) gain: f32,
    /// Electrons.
    pub(super) full_well: f32,
    /// Electrons.
    pub(super) read_noise: f32,
    /// 0 none, 1 full cos^4.
    pub(super) vignetting: f32,
    /// View pixels per output pixel.
    pub(super) view_per_output: f32,
    /// A pinhole's view is aligned: output u is view `view_per_output` u + this.
    pub(super) pinhole_offset: f32,
    /// The sensor noise's seed.
    pub(super) seed: u32,
    /// 255 or 65535.
    pub(super) max_dn: u32,
    /// The optical blur's sampled Gaussian: parameter s and radius, px (see
    /// `discrete_gaussian_parameter`).
    pub(super) blur_s: f32,
    pub(super) blur_radius: f32,
    /// The tone curve's exponent (`SensorModel::gamma`).
    pub(super) gamma: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct Vertex {
    pub(super) position: [f32; 3],
    pub(super) normal: [f32; 3],
    pub(super) uv: [f32; 2],
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sizes WGSL's uniform layout gives the shaders' structs (16-byte rows).
    #[test]
    fn sizes_match_the_shaders_layout() {
        assert_eq!(std::mem::size_of::<LightU>(), 64);
        assert_eq!(std::mem::size_of::<ShadowU>(), 80);
        assert_eq!(std::mem::size_of::<FrameU>(), 64 + MAX_SHADOW_MAPS * 80 + 3 * 16 + MAX_LIGHTS * 64);
        assert_eq!(std::mem::size_of::<MaterialU>(), 48);
        assert_eq!(std::mem::size_of::<DrawU>(), 80);
        assert_eq!(std::mem::size_of::<PassU>(), 32);
        assert_eq!(std::mem::size_of::<PostU>(), 80);
        assert_eq!(std::mem::offset_of!(LightU, cos_inner), 48);
        assert_eq!(std::mem::offset_of!(PostU, blur_s), 68);
    }
}
