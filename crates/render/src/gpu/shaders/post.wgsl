// photopose post pass: resample the undistorted render through the lens mapping (bilinear
// for colour, nearest for depth and ids) and apply the sensor model (vignetting, exposure,
// Poisson-Gaussian noise, gain, sRGB or linear encoding, 8 or 16 bit quantisation).

struct Post {
    // x, y: output size; z, w: undistorted (input) size
    sizes: vec4<u32>,
    // fx_u, fy_u, cx_u, cy_u of the undistorted render camera
    intr: vec4<f32>,
    // x: exposure (radiance that fills the well), y: gain, z: full well (e-), w: read noise (e-)
    sensor: vec4<f32>,
    // x: vignetting strength (0 none, 1 full cos^4), y: noise on (1) / off (0)
    sensor2: vec4<f32>,
    // x: seed, y: grey (1) / rgb (0), z: max DN (255 or 65535), w: sRGB encode (1) / linear (0)
    flags: vec4<u32>,
};

@group(0) @binding(0) var<uniform> post: Post;
@group(0) @binding(1) var lut: texture_2d<f32>;
@group(0) @binding(2) var hdr: texture_2d<f32>;
@group(0) @binding(3) var depth_in: texture_2d<f32>;
@group(0) @binding(4) var ids_in: texture_2d<u32>;
@group(0) @binding(5) var lin: sampler;
@group(0) @binding(6) var normals_in: texture_2d<f32>;
@group(0) @binding(7) var face_normals_in: texture_2d<f32>;

@vertex
fn vs_full(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = f32((i << 1u) & 2u);
    let y = f32(i & 2u);
    return vec4<f32>(x * 2.0 - 1.0, 1.0 - y * 2.0, 0.0, 1.0);
}

// PCG-based 3D hash (Jarzynski & Olano 2020).
fn pcg3d(v_in: vec3<u32>) -> vec3<u32> {
    var v = v_in * 1664525u + 1013904223u;
    v.x += v.y * v.z; v.y += v.z * v.x; v.z += v.x * v.y;
    v = v ^ (v >> vec3<u32>(16u));
    v.x += v.y * v.z; v.y += v.z * v.x; v.z += v.x * v.y;
    return v;
}

fn gauss2(h: vec3<u32>) -> vec2<f32> {
    let u1 = max(f32(h.x >> 8u) / 16777216.0, 1e-7);
    let u2 = f32(h.y >> 8u) / 16777216.0;
    let r = sqrt(-2.0 * log(u1));
    return vec2<f32>(r * cos(6.2831853 * u2), r * sin(6.2831853 * u2));
}

fn srgb_encode(c: f32) -> f32 {
    if (c <= 0.0031308) { return 12.92 * c; }
    return 1.055 * pow(c, 1.0 / 2.4) - 0.055;
}

struct Sample {
    valid: bool,
    uv_px: vec2<f32>,
};

fn lookup(p: vec2<u32>) -> Sample {
    let m = textureLoad(lut, vec2<i32>(p), 0).xy;
    var s: Sample;
    s.valid = m.x > -1.0e8;
    s.uv_px = m;
    return s;
}

struct LabelsOut {
    @location(0) depth_mm: f32,
    @location(1) id: u32,
    @location(2) normal: vec4<f32>,
};

// Depth and ids: nearest texel of the undistorted render, never blended.
@fragment
fn fs_labels(@builtin(position) frag: vec4<f32>) -> LabelsOut {
    var o: LabelsOut;
    o.depth_mm = 0.0;
    o.id = 0u;
    o.normal = vec4<f32>(0.0);
    let s = lookup(vec2<u32>(frag.xy));
    if (!s.valid) { return o; }
    let t = vec2<i32>(round(s.uv_px));
    if (t.x < 0 || t.y < 0 || t.x >= i32(post.sizes.z) || t.y >= i32(post.sizes.w)) { return o; }
    let d = textureLoad(depth_in, t, 0).x;
    o.id = textureLoad(ids_in, t, 0).x;
    o.normal = textureLoad(normals_in, t, 0);
    // Exact depth on the facet: intersect this pixel's ray with the tangent plane of the
    // surface seen at the nearest texel (z along a ray r = (x, y, 1) is n.p / n.r).
    let n = textureLoad(face_normals_in, t, 0).xyz;
    let r_t = vec3<f32>((vec2<f32>(t) - post.intr.zw) / post.intr.xy, 1.0);
    let r_o = vec3<f32>((s.uv_px - post.intr.zw) / post.intr.xy, 1.0);
    let denom = dot(n, r_o);
    o.depth_mm = d;
    if (d > 0.0 && abs(denom) > 1e-4) {
        let z = d * dot(n, r_t) / denom;
        // Keep the facet estimate only where it is a small correction (not across edges).
        if (abs(z - d) < 0.05 * d) { o.depth_mm = z; }
    }
    return o;
}

// Instance masks: the id image only.
@fragment
fn fs_ids(@builtin(position) frag: vec4<f32>) -> @location(0) u32 {
    let s = lookup(vec2<u32>(frag.xy));
    if (!s.valid) { return 0u; }
    let t = vec2<i32>(round(s.uv_px));
    if (t.x < 0 || t.y < 0 || t.x >= i32(post.sizes.z) || t.y >= i32(post.sizes.w)) { return 0u; }
    return textureLoad(ids_in, t, 0).x;
}

@fragment
fn fs_color(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<u32> {
    let p = vec2<u32>(frag.xy);
    let s = lookup(p);
    if (!s.valid) { return vec4<u32>(0u, 0u, 0u, post.flags.z); }
    let uv = (s.uv_px + vec2<f32>(0.5)) / vec2<f32>(post.sizes.zw);
    var rad = textureSampleLevel(hdr, lin, uv, 0.0).rgb;
    // Natural vignetting: cos^4 of the ray angle, blended by strength.
    let n = (s.uv_px - post.intr.zw) / post.intr.xy;
    let c2 = 1.0 / (1.0 + dot(n, n));
    rad = rad * mix(1.0, c2 * c2, post.sensor2.x);
    if (post.flags.y == 1u) {
        rad = vec3<f32>(dot(rad, vec3<f32>(0.2126, 0.7152, 0.0722)));
    }
    let full_well = post.sensor.z;
    var e = max(rad, vec3<f32>(0.0)) * (full_well / post.sensor.x);
    if (post.sensor2.y > 0.5) {
        let h1 = pcg3d(vec3<u32>(p.x, p.y, post.flags.x));
        let h2 = pcg3d(h1 ^ vec3<u32>(0x9e3779b9u));
        let h3 = pcg3d(h2 ^ vec3<u32>(0x85ebca6bu));
        let g1 = gauss2(h1);
        let g2 = gauss2(h2);
        let g3 = gauss2(h3);
        // Six independent normals: shot noise per channel, then read noise per channel.
        var shot = vec3<f32>(g1.x, g1.y, g2.x);
        var read = vec3<f32>(g2.y, g3.x, g3.y);
        if (post.flags.y == 1u) {
            shot = vec3<f32>(g1.x);
            read = vec3<f32>(g1.y);
        }
        // Shot noise (Gaussian approximation of Poisson, sd sqrt(e)) plus read noise.
        e = e + sqrt(e) * shot + post.sensor.w * read;
    }
    var dn = clamp(e / full_well * post.sensor.y, vec3<f32>(0.0), vec3<f32>(1.0));
    if (post.flags.w == 1u) {
        dn = vec3<f32>(srgb_encode(dn.x), srgb_encode(dn.y), srgb_encode(dn.z));
    }
    let q = vec3<u32>(round(dn * f32(post.flags.z)));
    return vec4<u32>(q, post.flags.z);
}

