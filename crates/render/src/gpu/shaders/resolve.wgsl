// photopose resolve of half-rate shading (a full-screen pass over the 2 x 2 blocks of the
// supersampled view): the anti-aliased radiance of block b is the mean of its four samples'
// radiance. Shading ran once per block, at its top-left sample 2b (shade.wgsl, `rate` 2), so
// every sample takes the shading of the nearest shading samples that see the same surface
// (same draw slot, depth within 2%): sample 2b itself; 2b + (1, 0) between 2b and
// 2b + (2, 0); 2b + (1, 1) among the four around it. Coverage is per sample, shading per
// block and surface, as with MSAA. A sample no shading sample around it shares a surface
// with (a sliver below a block wide) takes its own block's shading.
// Alpha: the camera depth at the block's shading sample (0: background), for the defocus.

// x: depth (f32 bits, mm), y: draw slot (the G-buffer, supersampled view)
@group(0) @binding(0) var dis_in: texture_2d<u32>;
// rgb: radiance of each block's shading sample, a: its camera depth
@group(0) @binding(1) var shaded: texture_2d<f32>;
// Nearest, for gathering a block's four G-buffer samples in one fetch per component.
@group(0) @binding(2) var gather: sampler;

// Does the shading sample with G-buffer entry `c` see the surface of the sample `s`?
fn same_surface(s: vec4<u32>, c: vec4<u32>) -> f32 {
    let zs = bitcast<f32>(s.x);
    let zc = bitcast<f32>(c.x);
    return select(0.0, 1.0, s.y == c.y && abs(zs - zc) <= 0.02 * zs);
}

@fragment
fn fs_resolve(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let b = vec2<i32>(frag.xy);
    let last_block = vec2<i32>(textureDimensions(shaded)) - vec2<i32>(1);
    let last_sample = vec2<i32>(textureDimensions(dis_in)) - vec2<i32>(1);
    // The shading samples of this block and of its neighbours along +x, +y and both.
    let bx = min(b + vec2<i32>(1, 0), last_block);
    let by = min(b + vec2<i32>(0, 1), last_block);
    let bxy = min(b + vec2<i32>(1, 1), last_block);
    // The block's four samples in two gathers (depth bits, slot): components x: (0, 1),
    // y: (1, 1), z: (1, 0), w: (0, 0) (clamped at the view's last row and column).
    let at = vec2<f32>(2 * b + vec2<i32>(1)) / vec2<f32>(textureDimensions(dis_in));
    let gz = textureGather(0, dis_in, gather, at);
    let gs = textureGather(1, dis_in, gather, at);
    let c00 = vec4<u32>(gz.w, gs.w, 0u, 0u);
    let e10 = vec4<u32>(gz.z, gs.z, 0u, 0u);
    let e01 = vec4<u32>(gz.x, gs.x, 0u, 0u);
    let e11 = vec4<u32>(gz.y, gs.y, 0u, 0u);
    let c10 = textureLoad(dis_in, min(2 * bx, last_sample), 0);
    let c01 = textureLoad(dis_in, min(2 * by, last_sample), 0);
    let c11 = textureLoad(dis_in, min(2 * bxy, last_sample), 0);
    let s00 = textureLoad(shaded, b, 0);
    let s10 = textureLoad(shaded, bx, 0).rgb;
    let s01 = textureLoad(shaded, by, 0).rgb;
    let s11 = textureLoad(shaded, bxy, 0).rgb;

    // Sample (1, 0): between the shading samples of b and bx.
    let wa = vec2<f32>(same_surface(e10, c00), same_surface(e10, c10));
    let ra = select(s00.rgb, (wa.x * s00.rgb + wa.y * s10) / (wa.x + wa.y), wa.x + wa.y > 0.0);
    // Sample (0, 1): between b and by.
    let wb = vec2<f32>(same_surface(e01, c00), same_surface(e01, c01));
    let rb = select(s00.rgb, (wb.x * s00.rgb + wb.y * s01) / (wb.x + wb.y), wb.x + wb.y > 0.0);
    // Sample (1, 1): among all four.
    let wc = vec4<f32>(same_surface(e11, c00), same_surface(e11, c10), same_surface(e11, c01), same_surface(e11, c11));
    let nc = wc.x + wc.y + wc.z + wc.w;
    let rc = select(s00.rgb, (wc.x * s00.rgb + wc.y * s10 + wc.z * s01 + wc.w * s11) / nc, nc > 0.0);
    return vec4<f32>(0.25 * (s00.rgb + ra + rb + rc), s00.a);
}
