// photopose deferred shading: a full-screen pass per material, kept to its material's
// samples by the stencil the G-buffer pass writes (full rate) or to its blocks by the
// classify pass's depth codes (half rate, below). Metallic-roughness PBR (GGX distribution,
// exact Smith geometry, Schlick Fresnel) of every G-buffer sample drawn with one material,
// in the OpenCV camera frame. Materials use the mesh's UVs for a base-colour texture, or
// triplanar projection in model millimetres for surface maps (albedo, roughness, normal),
// blended between up-skin, wall and down-skin layers by the model-frame normal against the
// build direction (+z). Point, spot and directional lights; shadow maps for light 0 and,
// with `point_shadows`, for the point lights.
// Texture footprints come from ray differentials on the tangent plane of the pixel's
// (smooth) normal, so mip selection needs no screen-space derivatives.

const PI: f32 = 3.14159265358979;

// Pipeline-overridable switches: each material kind gets its own pipeline, so the code of
// features a material does not use is compiled out (llvmpipe runs untaken branches).
override UV_TEXTURE: bool = false;
override TRIPLANAR: bool = false;
override SHADOWS: bool = false;
// Supersampled views pick one projection plane and one layer per pixel at random, in
// proportion to their blend weights (the resolve filter averages the choices), instead of
// sampling and blending all of them.
override STOCHASTIC: bool = false;
const MAX_LIGHTS: u32 = 32u;

struct Light {
    // xyz: position (camera frame, mm), or direction towards the light when w == 0
    position: vec4<f32>,
    // rgb: intensity (point/spot: per steradian, falls off with d^2; directional: irradiance)
    color: vec4<f32>,
    // spot axis (camera frame, unit)
    spot_axis: vec3<f32>,
    // cos of the outer cone angle (-2: not a spot)
    cos_outer: f32,
    cos_inner: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
};

struct Frame {
    clip_from_cam: mat4x4<f32>,
    shadows: array<ShadowMap, MAX_SHADOW_MAPS>,
    ambient: vec4<f32>,
    light_count: u32,
    // lights 1.. below this have a shadow-map layer (points only; 1: none)
    shadowed_end: u32,
    // lights 1.. are sorted by kind: points up to points_end, spots up to spots_end, then
    // directional lights
    points_end: u32,
    spots_end: u32,
    shadow_texel: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
    lights: array<Light, MAX_LIGHTS>,
};

struct Material {
    base_color: vec4<f32>,
    metallic: f32,
    roughness: f32,
    // triplanar tile size, mm
    tile_mm: f32,
    normal_strength: f32,
    // has a UV base-colour texture (1/0)
    uv_texture: u32,
    // has triplanar maps (1/0)
    triplanar: u32,
    // 1 or 3
    layer_count: u32,
    _pad: u32,
};

fn cam_from_model_dir(d: Draw, v: vec3<f32>) -> vec3<f32> {
    return d.r0.xyz * v.x + d.r1.xyz * v.y + d.r2.xyz * v.z;
}

fn model_from_cam_dir(d: Draw, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(d.r0.xyz, v), dot(d.r1.xyz, v), dot(d.r2.xyz, v));
}

struct Pass {
    // fx, fy, cx, cy of the view
    intr: vec4<f32>,
    view_size: vec2<u32>,
    // view samples per shading pixel along x and y (1, or 2 when shading runs at half rate:
    // one shading per 2 x 2 block of the supersampled view, at its top-left sample)
    rate: u32,
    _pad: u32,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var shadow_map: texture_depth_2d_array;
@group(0) @binding(2) var shadow_sampler: sampler_comparison;
@group(1) @binding(0) var<uniform> pass_: Pass;
// The G-buffer (scene.wgsl): x: depth (f32 bits, mm), y: draw slot and smooth normal
// (common.wgsl `gbuf_slot`, `gbuf_normal`)
@group(1) @binding(4) var dis_in: texture_2d<u32>;
@group(1) @binding(5) var uvs_in: texture_2d<f32>;
@group(1) @binding(6) var<storage, read> draws: array<Draw>;
@group(2) @binding(0) var<uniform> material: Material;
@group(2) @binding(1) var base_tex: texture_2d<f32>;
// rgb: albedo (sRGB texture), a: roughness factor (linear)
@group(2) @binding(2) var surface_maps: texture_2d_array<f32>;
@group(2) @binding(3) var normal_maps: texture_2d_array<f32>;
@group(2) @binding(4) var tex_sampler: sampler;

struct Surface {
    albedo: vec3<f32>,
    roughness: f32,
    n_model: vec3<f32>,
};

// Two uniform numbers in [0, 1) from a pixel (PCG-style integer hash).
fn hash2(p: vec2<u32>) -> vec2<f32> {
    var v = p * 1664525u + 1013904223u;
    v.x += v.y * 1664525u;
    v.y += v.x * 1664525u;
    v = v ^ (v >> vec2<u32>(16u));
    v.x += v.y * 1664525u;
    v.y += v.x * 1664525u;
    v = v ^ (v >> vec2<u32>(16u));
    return vec2<f32>(v >> vec2<u32>(8u)) / 16777216.0;
}

fn layer_weights(nz: f32, layers: u32) -> vec3<f32> {
    if (layers < 3u) { return vec3<f32>(1.0, 0.0, 0.0); }
    let up = smoothstep(0.35, 0.65, nz);
    let down = smoothstep(0.35, 0.65, -nz);
    return vec3<f32>(up, max(1.0 - up - down, 0.0), down);
}

// Sample one projection plane of every layer, blended by the layer weights. `gx`, `gy`:
// the texture-coordinate footprint of the pixel along the view's x and y.
fn sample_plane(uv: vec2<f32>, gx: vec2<f32>, gy: vec2<f32>, lw: vec3<f32>, layers: u32) -> array<vec4<f32>, 2> {
    var surf = vec4<f32>(0.0);
    var normal = vec4<f32>(0.0);
    for (var l = 0u; l < max(min(layers, 3u), 1u); l = l + 1u) {
        let w = lw[l];
        if (w <= 0.0) { continue; }
        surf = surf + w * textureSampleGrad(surface_maps, tex_sampler, uv, l, gx, gy);
        normal = normal + w * textureSampleGrad(normal_maps, tex_sampler, uv, l, gx, gy);
    }
    return array<vec4<f32>, 2>(surf, normal);
}

struct Pixel {
    // view pixel
    pixel: vec2<i32>,
    p_cam: vec3<f32>,
    // smooth normal (camera frame), towards the camera
    n_cam: vec3<f32>,
    p_model: vec3<f32>,
    n_model: vec3<f32>,
    // model-frame footprint of the pixel on its tangent plane along view x and y
    dpx_model: vec3<f32>,
    dpy_model: vec3<f32>,
    uv: vec2<f32>,
    duvx: vec2<f32>,
    duvy: vec2<f32>,
};

fn surface(i: Pixel) -> Surface {
    var s: Surface;
    s.albedo = material.base_color.rgb;
    s.roughness = material.roughness;
    s.n_model = i.n_model;
    if (UV_TEXTURE) {
        s.albedo = s.albedo * textureSampleGrad(base_tex, tex_sampler, i.uv, i.duvx, i.duvy).rgb;
    }
    if (TRIPLANAR) {
        let n = i.n_model;
        // Blend weights, sharpened (|n|^8) and with small ones cut to zero so that most
        // pixels sample one plane and only a narrow band around the 45-degree lines two.
        let n2 = n * n;
        let n4 = n2 * n2;
        var bw = n4 * n4;
        bw = bw / max(bw.x + bw.y + bw.z, 1e-6);
        bw = max(bw - vec3<f32>(0.1), vec3<f32>(0.0));
        bw = bw / max(bw.x + bw.y + bw.z, 1e-6);
        let lw = layer_weights(n.z, material.layer_count);
        let k_tile = 1.0 / material.tile_mm;
        let p = i.p_model * k_tile;
        let gx = i.dpx_model * k_tile;
        let gy = i.dpy_model * k_tile;
        // Projection planes: x uses (z, y), y uses (x, z), z uses (x, y).
        var sx = array<vec4<f32>, 2>(vec4<f32>(0.0), vec4<f32>(0.5, 0.5, 1.0, 0.0));
        var sy = sx;
        var sz = sx;
        let layers = material.layer_count;
        if (STOCHASTIC) {
            // One plane and one layer, chosen by a per-pixel hash against the weights;
            // branch-free, so exactly two texture fetches run.
            let u = hash2(vec2<u32>(i.pixel));
            let layer = select(select(2u, 1u, u.y < lw.x + lw.y), 0u, u.y < lw.x);
            let on_x = u.x < bw.x;
            let on_y = !on_x && u.x < bw.x + bw.y;
            let uv = select(select(p.xy, p.xz, on_y), p.zy, on_x);
            let g1 = select(select(gx.xy, gx.xz, on_y), gx.zy, on_x);
            let g2 = select(select(gy.xy, gy.xz, on_y), gy.zy, on_x);
            let surf = textureSampleGrad(surface_maps, tex_sampler, uv, layer, g1, g2);
            let nm = textureSampleGrad(normal_maps, tex_sampler, uv, layer, g1, g2);
            s.albedo = s.albedo * surf.rgb;
            s.roughness = s.roughness * surf.a;
            // Whiteout blend onto the chosen projection axis.
            let k = material.normal_strength;
            let t = (nm.xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
            let n_in = select(select(n.xy, n.xz, on_y), n.zy, on_x);
            let n_ax = select(select(n.z, n.y, on_y), n.x, on_x);
            let w = vec3<f32>(t.xy + n_in, abs(t.z) * n_ax);
            s.n_model = normalize(select(select(w, w.xzy, on_y), w.zyx, on_x));
            return s;
        } else {
            if (bw.x > 0.0) { sx = sample_plane(p.zy, gx.zy, gy.zy, lw, layers); }
            if (bw.y > 0.0) { sy = sample_plane(p.xz, gx.xz, gy.xz, lw, layers); }
            if (bw.z > 0.0) { sz = sample_plane(p.xy, gx.xy, gy.xy, lw, layers); }
        }
        let albedo = sx[0].rgb * bw.x + sy[0].rgb * bw.y + sz[0].rgb * bw.z;
        let rough = sx[0].a * bw.x + sy[0].a * bw.y + sz[0].a * bw.z;
        s.albedo = s.albedo * albedo;
        s.roughness = s.roughness * rough;
        // Whiteout blend of tangent-space normals onto each projection axis.
        let k = material.normal_strength;
        var tx = (sx[1].xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
        var ty = (sy[1].xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
        var tz = (sz[1].xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
        tx = vec3<f32>(tx.xy + n.zy, abs(tx.z) * n.x);
        ty = vec3<f32>(ty.xy + n.xz, abs(ty.z) * n.y);
        tz = vec3<f32>(tz.xy + n.xy, abs(tz.z) * n.z);
        s.n_model = normalize(tx.zyx * bw.x + ty.xzy * bw.y + tz.xyz * bw.z);
    }
    return s;
}

// How much of the light arriving along `l` reaches p_cam past the shadow map of `layer`.
fn shadow_factor(p_cam: vec3<f32>, n_cam: vec3<f32>, l: vec3<f32>, layer: u32) -> f32 {
    let sm = frame.shadows[min(layer, MAX_SHADOW_MAPS - 1u)];
    if (!SHADOWS || sm.on == 0u) { return 1.0; }
    let c = sm.clip_from_cam * vec4<f32>(p_cam, 1.0);
    if (c.w <= 0.0) { return 1.0; }
    let ndc = c.xyz / c.w;
    let uv = vec2<f32>(ndc.x * 0.5 + 0.5, 0.5 - ndc.y * 0.5);
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0))) { return 1.0; }
    let slope = 1.0 - max(dot(n_cam, l), 0.0);
    let ref_depth = ndc.z - sm.bias * (1.0 + 4.0 * slope);
    // One bilinear comparison tap: 2x2 percentage-closer filtering in hardware.
    return textureSampleCompareLevel(shadow_map, shadow_sampler, uv, layer, ref_depth);
}

struct Brdf {
    n: vec3<f32>,
    n_geo: vec3<f32>,
    v: vec3<f32>,
    albedo: vec3<f32>,
    f0: vec3<f32>,
    metallic: f32,
    // GGX alpha squared, and the view's Smith term nv + sqrt(a2 + (1 - a2) nv^2)
    a2: f32,
    gv: f32,
};

// Reflected radiance from light arriving along `l` with `radiance` (irradiance at normal
// incidence).
fn reflect_light(b: Brdf, l: vec3<f32>, radiance: vec3<f32>) -> vec3<f32> {
    let nl = dot(b.n, l);
    if (nl <= 0.0 || dot(b.n_geo, l) <= 0.0) { return vec3<f32>(0.0); }
    let h = normalize(l + b.v);
    let nh = max(dot(b.n, h), 0.0);
    let vh = max(dot(b.v, h), 0.0);
    let m = 1.0 - vh;
    let m2 = m * m;
    let f = b.f0 + (vec3<f32>(1.0) - b.f0) * (m2 * m2 * m);
    // GGX D times the exact (separable) Smith G over 4 nv nl, in one division, as path
    // tracers have it: G1(x) = 2 x / (x + sqrt(a2 + (1 - a2) x^2)), so
    // G / (4 nv nl) = 1 / ((nl + sqrt(a2 + (1 - a2) nl^2)) (nv + sqrt(a2 + (1 - a2) nv^2))).
    let d = nh * nh * (b.a2 - 1.0) + 1.0;
    let spec = b.a2 / (PI * d * d * (nl + sqrt(b.a2 + (1.0 - b.a2) * nl * nl)) * b.gv);
    let diffuse = (vec3<f32>(1.0) - f) * (1.0 - b.metallic) * b.albedo / PI;
    return (diffuse + f * spec) * radiance * nl;
}

fn shade(i: Pixel, draw: Draw) -> vec3<f32> {
    let s = surface(i);
    var b: Brdf;
    b.n = normalize(cam_from_model_dir(draw, s.n_model));
    b.n_geo = i.n_cam;
    b.v = normalize(-i.p_cam);
    b.metallic = material.metallic;
    let rough = clamp(s.roughness, 0.03, 1.0);
    let a = rough * rough;
    b.a2 = a * a;
    b.albedo = s.albedo;
    b.f0 = mix(vec3<f32>(0.04), s.albedo, b.metallic);
    let nv = max(dot(b.n, b.v), 1e-4);
    b.gv = nv + sqrt(b.a2 + (1.0 - b.a2) * nv * nv);
    var lo = frame.ambient.rgb * mix(s.albedo, b.f0, b.metallic);
    let count = min(frame.light_count, MAX_LIGHTS);
    // Light 0, of any kind, casts a shadow. llvmpipe runs every branch, so the other
    // lights come sorted by kind, each kind in its own loop without branches on the kind.
    if (count > 0u) {
        let light = frame.lights[0];
        var l = normalize(light.position.xyz);
        var radiance = light.color.rgb;
        if (light.position.w != 0.0) {
            let lp = light.position.xyz - i.p_cam;
            let dist2 = max(dot(lp, lp), 1e-6);
            l = lp * inverseSqrt(dist2);
            radiance = radiance / dist2;
            if (light.cos_outer > -1.5) {
                radiance = radiance * smoothstep(light.cos_outer, light.cos_inner, dot(-l, light.spot_axis));
            }
        }
        lo = lo + reflect_light(b, l, radiance * shadow_factor(i.p_cam, b.n_geo, l, 0u));
    }
    let points_end = min(frame.points_end, count);
    let spots_end = min(frame.spots_end, count);
    // The point lights with a shadow-map layer of their own (`point_shadows`), then the rest.
    let shadowed_end = min(frame.shadowed_end, points_end);
    for (var k = 1u; k < shadowed_end; k = k + 1u) {
        let light = frame.lights[k];
        let lp = light.position.xyz - i.p_cam;
        let inv_d2 = 1.0 / max(dot(lp, lp), 1e-6);
        let l = lp * sqrt(inv_d2);
        lo = lo + reflect_light(b, l, light.color.rgb * (inv_d2 * shadow_factor(i.p_cam, b.n_geo, l, k)));
    }
    for (var k = max(shadowed_end, 1u); k < points_end; k = k + 1u) {
        let light = frame.lights[k];
        let lp = light.position.xyz - i.p_cam;
        let inv_d2 = 1.0 / max(dot(lp, lp), 1e-6);
        lo = lo + reflect_light(b, lp * sqrt(inv_d2), light.color.rgb * inv_d2);
    }
    for (var k = max(points_end, 1u); k < spots_end; k = k + 1u) {
        let light = frame.lights[k];
        let lp = light.position.xyz - i.p_cam;
        let inv_d2 = 1.0 / max(dot(lp, lp), 1e-6);
        let l = lp * sqrt(inv_d2);
        let cone = smoothstep(light.cos_outer, light.cos_inner, dot(-l, light.spot_axis));
        lo = lo + reflect_light(b, l, light.color.rgb * (inv_d2 * cone));
    }
    for (var k = max(spots_end, 1u); k < count; k = k + 1u) {
        let light = frame.lights[k];
        lo = lo + reflect_light(b, normalize(light.position.xyz), light.color.rgb);
    }
    return lo;
}

fn inside(q: vec2<i32>) -> bool {
    return q.x >= 0 && q.y >= 0 && q.x < i32(pass_.view_size.x) && q.y < i32(pass_.view_size.y);
}

// UV change to the neighbour shading sample along `d` (one-sided where only one neighbour
// is the same draw).
fn uv_step(p: vec2<i32>, d: vec2<i32>, slot: u32, uv: vec2<f32>) -> vec2<f32> {
    if (inside(p + d) && gbuf_slot(textureLoad(dis_in, p + d, 0).y) == slot) {
        return textureLoad(uvs_in, p + d, 0).xy - uv;
    }
    if (inside(p - d) && gbuf_slot(textureLoad(dis_in, p - d, 0).y) == slot) {
        return uv - textureLoad(uvs_in, p - d, 0).xy;
    }
    return vec2<f32>(0.0);
}

// The radiance of the view sample that shading pixel `frag` stands for (w: camera depth,
// 0 for the background), and its draw slot.
struct Shaded {
    radiance: vec4<f32>,
    slot: u32,
};

fn shade_sample(frag: vec4<f32>) -> Shaded {
    // The view sample this shading pixel stands for, and the spacing of shading samples.
    // Texture footprints stay those of one view sample (at half rate the resolve and the
    // output resampling filter over the block; a block-sized footprint blurred textures
    // visibly).
    let rate = i32(pass_.rate);
    let p = vec2<i32>(frag.xy) * rate;
    let dis = textureLoad(dis_in, p, 0);
    let slot = gbuf_slot(dis.y);
    let draw = draws[max(slot, 1u) - 1u];
    let intr = pass_.intr;
    let z = bitcast<f32>(dis.x);
    // The pixel centre's ray (OpenCV: pixel (u, v) is at integer coordinates).
    let r = vec3<f32>((vec2<f32>(p) - intr.zw) / intr.xy, 1.0);
    var px: Pixel;
    px.pixel = p;
    px.p_cam = z * r;
    px.n_cam = gbuf_normal(dis.y);
    px.p_model = model_from_cam_dir(draw, px.p_cam - draw.t.xyz);
    px.n_model = normalize(model_from_cam_dir(draw, px.n_cam));
    // Ray differentials on the tangent plane n.p = n.p0 (the smooth normal's: texture
    // footprints only pick mip levels): dp/du = z/fx (e_x - r n_x / n.r).
    let nf = px.n_cam;
    let nr = dot(nf, r);
    let inv = select(0.0, 1.0 / nr, abs(nr) > 0.05);
    let dpx = z / intr.x * (vec3<f32>(1.0, 0.0, 0.0) - r * (nf.x * inv));
    let dpy = z / intr.y * (vec3<f32>(0.0, 1.0, 0.0) - r * (nf.y * inv));
    px.dpx_model = model_from_cam_dir(draw, dpx);
    px.dpy_model = model_from_cam_dir(draw, dpy);
    if (UV_TEXTURE) {
        px.uv = textureLoad(uvs_in, p, 0).xy;
        px.duvx = uv_step(p, vec2<i32>(rate, 0), slot, px.uv) / f32(rate);
        px.duvy = uv_step(p, vec2<i32>(0, rate), slot, px.uv) / f32(rate);
    }
    return Shaded(vec4<f32>(shade(px, draw), z), slot);
}

// Full rate: alpha carries the camera depth (mm) for the defocus pass; 0 is the background.
@fragment
fn fs_shade(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    return shade_sample(frag).radiance;
}

// Half rate, the shading samples' target (resolve.wgsl reads it): radiance (r, g as two
// halves, b as f32 bits), the shading sample's camera depth (f32 bits) and draw slot.
fn pack_shading(rgb: vec3<f32>, z: f32, slot: u32) -> vec4<u32> {
    return vec4<u32>(pack2x16float(rgb.xy), bitcast<u32>(rgb.z), bitcast<u32>(z), slot);
}

@fragment
fn fs_shade_half(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<u32> {
    let s = shade_sample(frag);
    return pack_shading(s.radiance.rgb, s.radiance.w, s.slot);
}

// Half-rate shading selects each material's shading pixels by depth: `fs_classify` writes
// the depth code of the material seen at each block's shading sample, and material m's pass
// draws its full-screen triangle at that code with the depth test Equal, so early depth
// testing skips every other pixel (llvmpipe runs untaken branches, but skips pixels that
// fail early tests). Codes are exact in f32 and Depth32Float.
fn material_code(m: u32) -> f32 {
    return f32(m + 1u) / 512.0;
}

// The full-screen triangle at material m's code.
@vertex
fn vs_material(@builtin(vertex_index) i: u32, @builtin(instance_index) m: u32) -> @builtin(position) @invariant vec4<f32> {
    return full_screen(i, material_code(m));
}

// With an image background the classify pass also writes every shading sample's background
// radiance, depth and slot (the material passes then overwrite the samples on objects); a
// colour background is the clear value of that target (`fs_classify_code`).
@group(2) @binding(0) var bg_tex: texture_2d<f32>;
@group(2) @binding(1) var bg_sampler: sampler;

struct Classified {
    @location(0) shading: vec4<u32>,
    @builtin(frag_depth) code: f32,
};

@fragment
fn fs_classify(@builtin(position) frag: vec4<f32>) -> Classified {
    let p = vec2<i32>(frag.xy) * i32(pass_.rate);
    let g = textureLoad(dis_in, p, 0);
    // Stretched over the view, as the full-rate background pass draws it.
    let uv = (vec2<f32>(p) + vec2<f32>(0.5)) / vec2<f32>(pass_.view_size);
    let bg = textureSampleLevel(bg_tex, bg_sampler, uv, 0.0).rgb;
    var o: Classified;
    o.shading = pack_shading(bg, bitcast<f32>(g.x), gbuf_slot(g.y));
    o.code = block_code(gbuf_slot(g.y));
    return o;
}

fn block_code(slot: u32) -> f32 {
    return select(material_code(draws[max(slot, 1u) - 1u].material), 1.0, slot == 0u);
}

@fragment
fn fs_classify_code(@builtin(position) frag: vec4<f32>) -> @builtin(frag_depth) f32 {
    return block_code(gbuf_slot(textureLoad(dis_in, vec2<i32>(frag.xy) * i32(pass_.rate), 0).y));
}
