// photopose post pass (a full-screen fragment pass over the output): resample the undistorted
// view through the lens table (colour: bilinear from the 2 x 2 blocks resolve.wgsl made of
// half-rate shading, a tent filter of four bilinear taps for a view shaded per sample, or
// one tap; labels: one view sample, never blended, see `label_texel`) and apply the
// sensor model (vignetting, exposure, Poisson-Gaussian noise, gain, sRGB or linear
// encoding, 8 or 16 bit quantisation). Writes tightly packed buffers for readback.

// Pipeline-overridable switches (llvmpipe runs untaken branches, so the code of options a
// frame does not use is compiled out): lens table (distorting camera), resolved blocks
// (half-rate shading), tent filter (supersampled view shaded per sample), sensor noise, grey, sRGB encoding, 16-bit output, normals output.
override TABLE: bool = false;
// The radiance was shaded at half rate and resolved into 2 x 2 blocks of the view
// (resolve.wgsl): one bilinear tap between block centres.
override RESOLVED: bool = false;
override TENT: bool = false;
override NOISE: bool = false;
override GREY: bool = false;
override SRGB: bool = false;
override WIDE: bool = false;
override NORMALS: bool = false;
// The radiance was resampled and blurred along x at output resolution (`blurred_in`); the
// post pass blurs along y with the same kernel.
override BLURRED: bool = false;

// buffer_types.rs `PostU`, field by field.
struct Post {
    output_size: vec2<u32>,
    view_size: vec2<u32>,
    // fx, fy, cx, cy of the view camera
    view_intrinsics: vec4<f32>,
    // radiance that fills the well
    exposure: f32,
    gain: f32,
    // e-
    full_well: f32,
    // e-
    read_noise: f32,
    // 0 none, 1 full cos^4
    vignetting: f32,
    view_per_output: f32,
    // the pinhole offset (see `lookup`)
    pinhole_offset: f32,
    seed: u32,
    // 255 or 65535
    max_dn: u32,
    // The optical blur's kernel: parameter s (px; exp(-k^2 / 2 s^2)) and radius (px)
    blur_s: f32,
    blur_radius: f32,
    // the tone curve: dn^(1 / gamma)
    gamma: f32,
};

@group(0) @binding(0) var<uniform> post: Post;
// The lens table: per output pixel (row-major) the view coordinate its ray lands on
// (x < -1e8: off the lens model).
@group(0) @binding(1) var<storage, read> lut: array<vec2<f32>>;
@group(0) @binding(2) var hdr: texture_2d<f32>;
// The radiance in output pixels after the optical blur (read when BLURRED).
@group(0) @binding(3) var blurred_in: texture_2d<f32>;
// The G-buffer (x: depth, f32 bits, mm; y: draw slot and smooth normal, common.wgsl
// `gbuf_slot`, `gbuf_normal`), or the instance pass's ids (y: object id).
@group(0) @binding(4) var dis_in: texture_2d<u32>;
@group(0) @binding(5) var lin: sampler;

// The frame's draw table: the object id of slot s is draws[s - 1].object_id.
@group(1) @binding(0) var<storage, read> draws: array<Draw>;

// 8 bit: one RGBA8 word per pixel; 16 bit: two words (RG, BA).
@group(0) @binding(8) var<storage, read_write> out_color: array<u32>;
@group(0) @binding(9) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(10) var<storage, read_write> out_ids: array<u32>;
@group(0) @binding(11) var<storage, read_write> out_normals: array<vec4<f32>>;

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
    var s: Sample;
    if (!TABLE) {
        // Pinhole: the view is aligned, output u is view k u + offset (k = 1: u itself).
        s.valid = true;
        s.uv_px = vec2<f32>(p) * post.view_per_output + vec2<f32>(post.pinhole_offset);
        return s;
    }
    let m = lut[p.y * post.output_size.x + p.x];
    s.valid = m.x > -1.0e8;
    s.uv_px = m;
    return s;
}

// The view texel at `uv` of a valid lookup, or (-1, -1) outside the view.
fn texel_at(s: Sample, uv: vec2<f32>) -> vec2<i32> {
    let t = vec2<i32>(round(uv));
    if (!s.valid || t.x < 0 || t.y < 0 || t.x >= i32(post.view_size.x) || t.y >= i32(post.view_size.y)) {
        return vec2<i32>(-1);
    }
    return t;
}

// The nearest view texel of a valid lookup, or (-1, -1) outside the view.
fn nearest(s: Sample) -> vec2<i32> {
    return texel_at(s, s.uv_px);
}

// Interleaved gradient noise (Jimenez 2014): a value in [0, 1) per pixel, evenly spread
// over every small neighbourhood.
fn ign(p: vec2<f32>) -> f32 {
    return fract(52.9829189 * fract(dot(p, vec2<f32>(0.06711056, 0.00583715))));
}

// The view texel whose label an output pixel takes. Through the lens table a pixel's ray
// lands between texels at an offset that changes slowly over the image, so rounding to the
// nearest texel would move every boundary nearby by the same fraction of a texel (masks
// off by up to half a texel, a quarter pixel at 2x). Rounding after a per-pixel offset
// spread evenly over one texel picks each neighbour with its bilinear weight, so masks keep
// their area and centroid; boundaries vary by at most one texel, pixel to pixel. Aligned
// pinhole views land on texels and round exactly.
fn label_texel(s: Sample, p: vec2<u32>) -> vec2<i32> {
    if (!TABLE) { return nearest(s); }
    let pf = vec2<f32>(p);
    let j = vec2<f32>(ign(pf), ign(pf.yx + vec2<f32>(37.0, 11.0))) - vec2<f32>(0.5);
    return texel_at(s, s.uv_px + j);
}

// The object id of a G-buffer texel.
fn object_id(dis: vec2<u32>) -> u32 {
    let slot = gbuf_slot(dis.y);
    return select(0u, draws[max(slot, 1u) - 1u].object_id, slot != 0u);
}

fn labels(p: vec2<u32>, s: Sample, i: u32) {
    var depth = 0.0;
    var id = 0u;
    var normal = vec4<f32>(0.0);
    var t = label_texel(s, p);
    if (t.x >= 0) {
        var dis = textureLoad(dis_in, t, 0).xy;
        id = object_id(dis);
        // Depth and normal from the nearest texel where it shows the same object (the
        // tangent-plane correction below is smallest there).
        if (TABLE) {
            let tn = nearest(s);
            if (tn.x >= 0) {
                let dn = textureLoad(dis_in, tn, 0).xy;
                if (object_id(dn) == id) { t = tn; dis = dn; }
            }
        }
        let d = bitcast<f32>(dis.x);
        let slot = gbuf_slot(dis.y);
        let n = gbuf_normal(dis.y);
        if (NORMALS && slot != 0u) { normal = vec4<f32>(n, 0.0); }
        depth = d;
        // Depth along this pixel's ray: intersect it with the tangent plane of the surface
        // seen at the nearest sample (z along a ray r = (x, y, 1) is n.p / n.r; the smooth
        // normal: the G-buffer keeps no face normal, and the two agree on flat faces). Not
        // needed where the lens table lands on sample positions (pinhole views).
        if (TABLE && slot != 0u) {
            let r_t = vec3<f32>((vec2<f32>(t) - post.view_intrinsics.zw) / post.view_intrinsics.xy, 1.0);
            let r_o = vec3<f32>((s.uv_px - post.view_intrinsics.zw) / post.view_intrinsics.xy, 1.0);
            let denom = dot(n, r_o);
            if (abs(denom) > 1e-4) {
                let z = d * dot(n, r_t) / denom;
                // Keep the estimate only where it is a small correction (not across edges).
                if (abs(z - d) < 0.05 * d) { depth = z; }
            }
        }
    }
    out_depth[i] = depth;
    out_ids[i] = id;
    if (NORMALS) { out_normals[i] = normal; }
}

fn radiance(s: Sample) -> vec3<f32> {
    if (TENT) {
        // Tent filter over the output pixel: four bilinear taps a quarter pixel off centre.
        let inv = 1.0 / vec2<f32>(post.view_size);
        let c = s.uv_px + vec2<f32>(0.5);
        let o = 0.25 * post.view_per_output;
        var acc = textureSampleLevel(hdr, lin, (c + vec2<f32>(-o, -o)) * inv, 0.0).rgb;
        acc = acc + textureSampleLevel(hdr, lin, (c + vec2<f32>(o, -o)) * inv, 0.0).rgb;
        acc = acc + textureSampleLevel(hdr, lin, (c + vec2<f32>(-o, o)) * inv, 0.0).rgb;
        acc = acc + textureSampleLevel(hdr, lin, (c + vec2<f32>(o, o)) * inv, 0.0).rgb;
        return 0.25 * acc;
    }
    if (!RESOLVED) {
        let inv = 1.0 / vec2<f32>(post.view_size);
        return textureSampleLevel(hdr, lin, (s.uv_px + vec2<f32>(0.5)) * inv, 0.0).rgb;
    }
    // Block b covers view samples 2b and 2b + 1, so its centre is view coordinate 2b + 0.5:
    // view coordinate x is block coordinate x / 2 - 0.25, and block texel b is centred at
    // normalised coordinate (b + 0.5) / size.
    let inv = 1.0 / vec2<f32>(textureDimensions(hdr));
    return textureSampleLevel(hdr, lin, (0.5 * s.uv_px + vec2<f32>(0.25)) * inv, 0.0).rgb;
}

fn color(p: vec2<u32>, s: Sample, i: u32) {
    let max_dn = post.max_dn;
    var q = vec3<u32>(0u);
    if (s.valid) {
        var rad: vec3<f32>;
        if (BLURRED) {
            let r = i32(post.blur_radius);
            let last = i32(post.output_size.y) - 1;
            var acc = vec3<f32>(0.0);
            var wsum = 0.0;
            for (var k = -r; k <= r; k = k + 1) {
                let w = exp(-0.5 * f32(k * k) / (post.blur_s * post.blur_s));
                acc = acc + w * textureLoad(blurred_in, vec2<i32>(i32(p.x), clamp(i32(p.y) + k, 0, last)), 0).rgb;
                wsum = wsum + w;
            }
            rad = acc / wsum;
        } else {
            rad = radiance(s);
        }
        // Natural vignetting: cos^4 of the ray angle, blended by strength.
        let n = (s.uv_px - post.view_intrinsics.zw) / post.view_intrinsics.xy;
        let c2 = 1.0 / (1.0 + dot(n, n));
        rad = rad * mix(1.0, c2 * c2, post.vignetting);
        if (GREY) {
            rad = vec3<f32>(dot(rad, vec3<f32>(0.2126, 0.7152, 0.0722)));
        }
        let full_well = post.full_well;
        var e = max(rad, vec3<f32>(0.0)) * (full_well / post.exposure);
        if (NOISE) {
            // Shot noise (Gaussian approximation of Poisson, variance e) plus read noise
            // (variance r^2) are independent Gaussians: one normal per channel with
            // variance e + r^2.
            let h1 = pcg3d(vec3<u32>(p.x, p.y, post.seed));
            let g1 = gauss2(h1);
            var g = vec3<f32>(g1.x);
            if (!GREY) {
                let g2 = gauss2(pcg3d(h1 ^ vec3<u32>(0x9e3779b9u)));
                g = vec3<f32>(g1.x, g1.y, g2.x);
            }
            e = e + sqrt(e + post.read_noise * post.read_noise) * g;
        }
        var dn = clamp(e / full_well * post.gain, vec3<f32>(0.0), vec3<f32>(1.0));
        if (post.gamma != 1.0) {
            dn = pow(max(dn, vec3<f32>(1e-12)), vec3<f32>(1.0 / post.gamma));
        }
        if (SRGB) {
            dn = vec3<f32>(srgb_encode(dn.x), srgb_encode(dn.y), srgb_encode(dn.z));
        }
        q = vec3<u32>(round(dn * f32(max_dn)));
    }
    if (!WIDE) {
        out_color[i] = q.x | (q.y << 8u) | (q.z << 16u) | (max_dn << 24u);
    } else {
        out_color[2u * i] = q.x | (q.y << 16u);
        out_color[2u * i + 1u] = q.z | (max_dn << 16u);
    }
}

// The outputs go to the storage buffers; the render target is a placeholder.
@fragment
fn fs_post(@builtin(position) frag: vec4<f32>) -> @location(0) u32 {
    let p = vec2<u32>(frag.xy);
    let i = p.y * post.output_size.x + p.x;
    let s = lookup(p);
    color(p, s, i);
    labels(p, s, i);
    return 0u;
}

// The view's radiance resampled into output pixels (black off the lens model), for the
// optical blur.
@fragment
fn fs_resample(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let s = lookup(vec2<u32>(frag.xy));
    if (!s.valid) { return vec4<f32>(0.0); }
    return vec4<f32>(radiance(s), 1.0);
}

// Instance masks: the id image only.
@fragment
fn fs_ids(@builtin(position) frag: vec4<f32>) -> @location(0) u32 {
    let p = vec2<u32>(frag.xy);
    let t = label_texel(lookup(p), p);
    var id = 0u;
    if (t.x >= 0) { id = textureLoad(dis_in, t, 0).y; }
    out_ids[p.y * post.output_size.x + p.x] = id;
    return 0u;
}
