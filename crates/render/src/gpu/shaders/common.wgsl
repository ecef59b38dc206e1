// Shared by the full-screen passes (prepended to background, blur, defocus, post, resolve
// and shade.wgsl).

// One draw (an object's group) of the frame's draw table (renderer.rs `DrawU`).
struct Draw {
    // cam_from_model = [r | t] (rigid: model_from_cam = [r^T | -r^T t])
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
    t: vec4<f32>,
    // index of the draw's material in this frame
    material: u32,
    object_id: u32,
    _pad: vec2<u32>,
};

// Vertex i (0, 1, 2) of a triangle covering the whole target, at depth z.
fn full_screen(i: u32, z: f32) -> vec4<f32> {
    let x = f32((i << 1u) & 2u);
    let y = f32(i & 2u);
    return vec4<f32>(x * 2.0 - 1.0, 1.0 - y * 2.0, z, 1.0);
}

@vertex
fn vs_full(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    return full_screen(i, 0.0);
}

// The G-buffer's second word (scene.wgsl `pack_slot_normal`): the draw slot in bits 0-9,
// the smooth camera-frame normal, octahedral, as two 11-bit unorms in bits 10-20 and 21-31.
fn gbuf_slot(w: u32) -> u32 {
    return w & 0x3ffu;
}

fn gbuf_normal(w: u32) -> vec3<f32> {
    let e = vec2<f32>(f32((w >> 10u) & 0x7ffu), f32(w >> 21u)) * (2.0 / 2047.0) - vec2<f32>(1.0);
    return oct_decode(e);
}

// The inverse of scene.wgsl's octahedral encoding of unit vectors.
fn oct_decode(e: vec2<f32>) -> vec3<f32> {
    var n = vec3<f32>(e, 1.0 - abs(e.x) - abs(e.y));
    let t = max(-n.z, 0.0);
    n.x = n.x + select(t, -t, n.x >= 0.0);
    n.y = n.y + select(t, -t, n.y >= 0.0);
    return normalize(n);
}
