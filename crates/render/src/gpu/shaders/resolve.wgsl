// photopose resolve of half-rate shading (a full-screen pass over the 2 x 2 blocks of the
// supersampled view): the anti-aliased radiance of block b is the mean of its four samples'
// radiance. Shading ran once per block, at its top-left sample 2b (shade.wgsl, `rate` 2), so
// every sample takes the shading of the nearest shading samples that see the same surface
// (same draw slot, depth within 2%): sample 2b itself; 2b + (1, 0) between 2b and
// 2b + (2, 0); 2b + (1, 1) among the four around it. Coverage is per sample, shading per
// block and surface, as with MSAA. A sample no shading sample around it shares a surface
// with (a sliver below a block wide) takes its own block's shading.
// Alpha: the camera depth at the block's shading sample (0: background), for the defocus.

// x: depth (f32 bits, mm), y: draw slot and normal (the G-buffer, supersampled view)
@group(0) @binding(0) var dis_in: texture_2d<u32>;
// Each block's shading sample (shade.wgsl's `pack_shading`): radiance r, g (two halves),
// b (f32 bits); its camera depth (f32 bits) and draw slot
@group(0) @binding(1) var shaded: texture_2d<u32>;
// Nearest, for gathering a block's four G-buffer samples in one fetch per component.
@group(0) @binding(2) var gather: sampler;

// Does the shading sample with (depth bits, slot) `c` see the surface of the sample `s`?
fn same_surface(s: vec2<u32>, c: vec2<u32>) -> f32 {
    let zs = bitcast<f32>(s.x);
    let zc = bitcast<f32>(c.x);
    return select(0.0, 1.0, s.y == c.y && abs(zs - zc) <= 0.02 * zs);
}

fn radiance(s: vec4<u32>) -> vec3<f32> {
    return vec3<f32>(unpack2x16float(s.x), bitcast<f32>(s.y));
}

@fragment
fn fs_resolve(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let b = vec2<i32>(frag.xy);
    let last_block = vec2<i32>(textureDimensions(shaded)) - vec2<i32>(1);
    // The shading samples of this block and of its neighbours along +x, +y and both, each
    // with its depth and slot.
    let bx = min(b + vec2<i32>(1, 0), last_block);
    let by = min(b + vec2<i32>(0, 1), last_block);
    let bxy = min(b + vec2<i32>(1, 1), last_block);
    let t00 = textureLoad(shaded, b, 0);
    let t10 = textureLoad(shaded, bx, 0);
    let t01 = textureLoad(shaded, by, 0);
    let t11 = textureLoad(shaded, bxy, 0);
    let c00 = t00.zw;
    let c10 = t10.zw;
    let c01 = t01.zw;
    let c11 = t11.zw;
    let s00 = radiance(t00);
    let s10 = radiance(t10);
    let s01 = radiance(t01);
    let s11 = radiance(t11);
    // The block's other three samples in two gathers (depth bits, slot): components
    // x: (0, 1), y: (1, 1), z: (1, 0) (clamped at the view's last row and column).
    let at = vec2<f32>(2 * b + vec2<i32>(1)) / vec2<f32>(textureDimensions(dis_in));
    let gz = textureGather(0, dis_in, gather, at);
    let gs = textureGather(1, dis_in, gather, at);
    let e10 = vec2<u32>(gz.z, gbuf_slot(gs.z));
    let e01 = vec2<u32>(gz.x, gbuf_slot(gs.x));
    let e11 = vec2<u32>(gz.y, gbuf_slot(gs.y));

    // Sample (1, 0): between the shading samples of b and bx.
    let wa = vec2<f32>(same_surface(e10, c00), same_surface(e10, c10));
    let ra = select(s00, (wa.x * s00 + wa.y * s10) / (wa.x + wa.y), wa.x + wa.y > 0.0);
    // Sample (0, 1): between b and by.
    let wb = vec2<f32>(same_surface(e01, c00), same_surface(e01, c01));
    let rb = select(s00, (wb.x * s00 + wb.y * s01) / (wb.x + wb.y), wb.x + wb.y > 0.0);
    // Sample (1, 1): among all four.
    let wc = vec4<f32>(same_surface(e11, c00), same_surface(e11, c10), same_surface(e11, c01), same_surface(e11, c11));
    let nc = wc.x + wc.y + wc.z + wc.w;
    let rc = select(s00, (wc.x * s00 + wc.y * s10 + wc.z * s01 + wc.w * s11) / nc, nc > 0.0);
    return vec4<f32>(0.25 * (s00 + ra + rb + rc), bitcast<f32>(t00.z));
}
