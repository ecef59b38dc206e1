// One light's shadow frustum (buffer_types.rs `ShadowU`), shared by scene.wgsl (the shadow
// passes) and shade.wgsl (the lookups): layer k of the shadow-map array belongs to light k.

const MAX_SHADOW_MAPS: u32 = 17u;

struct ShadowMap {
    clip_from_cam: mat4x4<f32>,
    // the lookup's depth bias (NDC)
    bias: f32,
    // the layer was drawn (1/0)
    on: u32,
    _pad0: u32,
    _pad1: u32,
};

