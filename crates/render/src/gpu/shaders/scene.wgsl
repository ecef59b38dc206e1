// photopose geometry passes, in the OpenCV camera frame of the (undistorted) view.
// `fs_gbuffer` writes what shading and the labels need at each pixel centre, in one 8-byte
// target: camera-z depth (mm), the draw slot (which names the object and its material) and
// the smooth camera-frame normal; and the UV where a material needs it. Shading happens
// afterwards, once per pixel (shade.wgsl), so its cost does not depend on how many
// triangles cover a pixel. `vs_shadow` is the depth-only pass from
// a shadow-casting light; `fs_id_only` draws the full-silhouette (instance) masks.

// The start of shade.wgsl's `Frame`.
struct Frame {
    clip_from_cam: mat4x4<f32>,
    shadows: array<ShadowMap, MAX_SHADOW_MAPS>,
};

struct Object {
    cam_from_model: mat4x4<f32>,
    id: vec4<u32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(1) @binding(0) var<uniform> object: Object;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) p_cam: vec3<f32>,
    @location(1) n_cam: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // 1 + the index of the draw (object and material) in this frame's draw table.
    @location(3) @interpolate(flat) slot: u32,
};

@vertex
fn vs_main(v: VsIn, @builtin(instance_index) slot: u32) -> VsOut {
    var o: VsOut;
    let p = object.cam_from_model * vec4<f32>(v.position, 1.0);
    o.p_cam = p.xyz;
    o.n_cam = (object.cam_from_model * vec4<f32>(v.normal, 0.0)).xyz;
    o.uv = v.uv;
    o.slot = slot;
    o.clip = frame.clip_from_cam * p;
    return o;
}

// Depth-only pass from one light into its shadow map; the instance index is the layer.
@vertex
fn vs_shadow(@location(0) position: vec3<f32>, @builtin(instance_index) layer: u32) -> @builtin(position) vec4<f32> {
    let p = object.cam_from_model * vec4<f32>(position, 1.0);
    return frame.shadows[min(layer, MAX_SHADOW_MAPS - 1u)].clip_from_cam * p;
}

// Octahedral encoding of a unit vector in [-1, 1]^2.
fn oct_encode(n: vec3<f32>) -> vec2<f32> {
    let p = n.xy / (abs(n.x) + abs(n.y) + abs(n.z));
    let folded = (1.0 - abs(p.yx)) * select(vec2<f32>(-1.0), vec2<f32>(1.0), p >= vec2<f32>(0.0));
    return select(folded, p, n.z >= 0.0);
}

struct GbufOut {
    // x: camera-z depth (f32 bits, mm), y: draw slot (bits 0-9; 0: nothing) and the smooth
    // camera-frame normal (turned towards the camera on back faces), octahedral, as two
    // 11-bit unorms (common.wgsl `gbuf_slot`, `gbuf_normal`).
    @location(0) g: vec2<u32>,
};

struct GbufUvOut {
    @location(0) g: vec2<u32>,
    @location(1) uv: vec2<f32>,
};

fn pack_slot_normal(slot: u32, n: vec3<f32>) -> u32 {
    let q = vec2<u32>(round(clamp(oct_encode(n) * 0.5 + vec2<f32>(0.5), vec2<f32>(0.0), vec2<f32>(1.0)) * 2047.0));
    return slot | (q.x << 10u) | (q.y << 21u);
}

fn gbuffer(i: VsOut, front: bool) -> GbufOut {
    var o: GbufOut;
    var n = normalize(i.n_cam);
    if (!front) { n = -n; }
    o.g = vec2<u32>(bitcast<u32>(i.p_cam.z), pack_slot_normal(i.slot, n));
    return o;
}

@fragment
fn fs_gbuffer(i: VsOut, @builtin(front_facing) front: bool) -> GbufOut {
    return gbuffer(i, front);
}

// With UVs, for frames with a UV-textured material.
@fragment
fn fs_gbuffer_uv(i: VsOut, @builtin(front_facing) front: bool) -> GbufUvOut {
    let g = gbuffer(i, front);
    var o: GbufUvOut;
    o.g = g.g;
    o.uv = i.uv;
    return o;
}

// The instance masks' id image (y: the object id).
@fragment
fn fs_id_only(i: VsOut) -> @location(0) vec2<u32> {
    return vec2<u32>(0u, object.id.x);
}
