// photopose scene pass: metallic-roughness PBR (GGX distribution, Smith-Schlick geometry,
// Schlick Fresnel) in the OpenCV camera frame. Materials use the mesh's UVs for a base
// colour texture, or triplanar projection in model millimetres for surface maps (albedo,
// roughness, normal), blended between up-skin, wall and down-skin layers by the model-frame
// normal against the build direction (+z). Point, spot and directional lights; a shadow
// map for light 0. `fs_color` shades; `fs_labels` writes camera-z depth (mm), the object id
// and the camera-frame normal.

const PI: f32 = 3.14159265358979;

// Pipeline-overridable switches: each material kind gets its own pipeline, so the code of
// features a material does not use is compiled out (llvmpipe runs untaken branches).
override UV_TEXTURE: bool = false;
override TRIPLANAR: bool = false;
override SHADOWS: bool = false;
const MAX_LIGHTS: u32 = 32u;

struct Light {
    // xyz: position (camera frame, mm), or direction towards the light when w == 0
    position: vec4<f32>,
    // rgb: intensity (point/spot: per steradian, falls off with d^2; directional: irradiance)
    color: vec4<f32>,
    // xyz: spot axis (camera frame, unit); w: cos of the outer cone angle (-2: not a spot)
    spot: vec4<f32>,
    // x: cos of the inner cone angle
    spot2: vec4<f32>,
};

struct Frame {
    clip_from_cam: mat4x4<f32>,
    light_clip_from_cam: mat4x4<f32>,
    ambient: vec4<f32>,
    // x: light count, y: shadow on light 0 (1/0)
    counts: vec4<u32>,
    // x: depth bias, y: shadow-map texel size
    shadow: vec4<f32>,
    lights: array<Light, MAX_LIGHTS>,
};

struct Object {
    cam_from_model: mat4x4<f32>,
    id: vec4<u32>,
};

struct Material {
    base_color: vec4<f32>,
    // x: metallic, y: roughness, z: tile size in mm (triplanar), w: normal strength
    params: vec4<f32>,
    // x: has UV base-colour texture, y: has triplanar maps, z: layer count (1 or 3)
    flags: vec4<u32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var shadow_map: texture_depth_2d;
@group(0) @binding(2) var shadow_sampler: sampler_comparison;
@group(1) @binding(0) var<uniform> object: Object;
@group(2) @binding(0) var<uniform> material: Material;
@group(2) @binding(1) var base_tex: texture_2d<f32>;
@group(2) @binding(2) var albedo_maps: texture_2d_array<f32>;
@group(2) @binding(3) var rough_maps: texture_2d_array<f32>;
@group(2) @binding(4) var normal_maps: texture_2d_array<f32>;
@group(2) @binding(5) var tex_sampler: sampler;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) p_cam: vec3<f32>,
    @location(1) n_cam: vec3<f32>,
    @location(2) p_model: vec3<f32>,
    @location(3) n_model: vec3<f32>,
    @location(4) uv: vec2<f32>,
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    let p = object.cam_from_model * vec4<f32>(v.position, 1.0);
    o.p_cam = p.xyz;
    o.n_cam = (object.cam_from_model * vec4<f32>(v.normal, 0.0)).xyz;
    o.p_model = v.position;
    o.n_model = v.normal;
    o.uv = v.uv;
    o.clip = frame.clip_from_cam * p;
    return o;
}

// Depth-only pass from light 0 (the shadow map); uses frame.light_clip_from_cam.
@vertex
fn vs_shadow(v: VsIn) -> @builtin(position) vec4<f32> {
    let p = object.cam_from_model * vec4<f32>(v.position, 1.0);
    return frame.light_clip_from_cam * p;
}

fn d_ggx(nh: f32, a: f32) -> f32 {
    let a2 = a * a;
    let d = nh * nh * (a2 - 1.0) + 1.0;
    return a2 / (PI * d * d);
}

fn g_schlick(x: f32, k: f32) -> f32 {
    return x / (x * (1.0 - k) + k);
}

struct Surface {
    albedo: vec3<f32>,
    roughness: f32,
    n_model: vec3<f32>,
};

fn layer_weights(nz: f32, layers: u32) -> vec3<f32> {
    if (layers < 3u) { return vec3<f32>(1.0, 0.0, 0.0); }
    let up = smoothstep(0.35, 0.65, nz);
    let down = smoothstep(0.35, 0.65, -nz);
    return vec3<f32>(up, max(1.0 - up - down, 0.0), down);
}

// Sample one projection plane of every layer, blended by the layer weights.
fn sample_plane(uv: vec2<f32>, lw: vec3<f32>, layers: u32) -> array<vec4<f32>, 3> {
    var albedo = vec4<f32>(0.0);
    var rough = vec4<f32>(0.0);
    var normal = vec4<f32>(0.0);
    for (var l = 0u; l < max(min(layers, 3u), 1u); l = l + 1u) {
        let w = lw[l];
        if (w <= 0.0) { continue; }
        albedo = albedo + w * textureSample(albedo_maps, tex_sampler, uv, l);
        rough = rough + w * textureSample(rough_maps, tex_sampler, uv, l);
        normal = normal + w * textureSample(normal_maps, tex_sampler, uv, l);
    }
    return array<vec4<f32>, 3>(albedo, rough, normal);
}

fn surface(i: VsOut, n_model_in: vec3<f32>) -> Surface {
    var s: Surface;
    s.albedo = material.base_color.rgb;
    s.roughness = material.params.y;
    s.n_model = n_model_in;
    if (UV_TEXTURE) {
        s.albedo = s.albedo * textureSample(base_tex, tex_sampler, i.uv).rgb;
    }
    if (TRIPLANAR) {
        let n = n_model_in;
        // Blend weights; small ones are cut to zero so their planes are not sampled.
        var bw = pow(abs(n), vec3<f32>(4.0));
        bw = bw / max(bw.x + bw.y + bw.z, 1e-6);
        bw = max(bw - vec3<f32>(0.05), vec3<f32>(0.0));
        bw = bw / max(bw.x + bw.y + bw.z, 1e-6);
        let lw = layer_weights(n.z, material.flags.z);
        let p = i.p_model / material.params.z;
        // Projection planes: x uses (z, y), y uses (x, z), z uses (x, y).
        var sx = array<vec4<f32>, 3>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.5, 0.5, 1.0, 0.0));
        var sy = sx;
        var sz = sx;
        if (bw.x > 0.0) { sx = sample_plane(p.zy, lw, material.flags.z); }
        if (bw.y > 0.0) { sy = sample_plane(p.xz, lw, material.flags.z); }
        if (bw.z > 0.0) { sz = sample_plane(p.xy, lw, material.flags.z); }
        let albedo = sx[0].rgb * bw.x + sy[0].rgb * bw.y + sz[0].rgb * bw.z;
        let rough = sx[1].r * bw.x + sy[1].r * bw.y + sz[1].r * bw.z;
        s.albedo = s.albedo * albedo;
        s.roughness = s.roughness * rough;
        // Whiteout blend of tangent-space normals onto each projection axis.
        let k = material.params.w;
        var tx = (sx[2].xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
        var ty = (sy[2].xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
        var tz = (sz[2].xyz * 2.0 - 1.0) * vec3<f32>(k, k, 1.0);
        tx = vec3<f32>(tx.xy + n.zy, abs(tx.z) * n.x);
        ty = vec3<f32>(ty.xy + n.xz, abs(ty.z) * n.y);
        tz = vec3<f32>(tz.xy + n.xy, abs(tz.z) * n.z);
        s.n_model = normalize(tx.zyx * bw.x + ty.xzy * bw.y + tz.xyz * bw.z);
    }
    return s;
}

fn shadow_factor(p_cam: vec3<f32>, n_cam: vec3<f32>, l: vec3<f32>) -> f32 {
    if (!SHADOWS || frame.counts.y == 0u) { return 1.0; }
    let c = frame.light_clip_from_cam * vec4<f32>(p_cam, 1.0);
    if (c.w <= 0.0) { return 1.0; }
    let ndc = c.xyz / c.w;
    let uv = vec2<f32>(ndc.x * 0.5 + 0.5, 0.5 - ndc.y * 0.5);
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0))) { return 1.0; }
    let slope = 1.0 - max(dot(n_cam, l), 0.0);
    let ref_depth = ndc.z - frame.shadow.x * (1.0 + 4.0 * slope);
    // One bilinear comparison tap: 2x2 percentage-closer filtering in hardware.
    return textureSampleCompareLevel(shadow_map, shadow_sampler, uv, ref_depth);
}

@fragment
fn fs_color(i: VsOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    return shade(i, front);
}

fn shade(i: VsOut, front: bool) -> vec4<f32> {
    var n_model = normalize(i.n_model);
    var n_geo = normalize(i.n_cam);
    if (!front) { n_model = -n_model; n_geo = -n_geo; }
    let s = surface(i, n_model);
    let n = normalize((object.cam_from_model * vec4<f32>(s.n_model, 0.0)).xyz);
    let v = normalize(-i.p_cam);
    let metallic = material.params.x;
    let rough = clamp(s.roughness, 0.03, 1.0);
    let a = rough * rough;
    let f0 = mix(vec3<f32>(0.04), s.albedo, metallic);
    let nv = max(dot(n, v), 1e-4);
    let kk = (rough + 1.0) * (rough + 1.0) / 8.0;
    var lo = vec3<f32>(0.0);
    for (var k = 0u; k < min(frame.counts.x, MAX_LIGHTS); k = k + 1u) {
        let light = frame.lights[k];
        var l: vec3<f32>;
        var radiance = light.color.rgb;
        if (light.position.w == 0.0) {
            l = normalize(light.position.xyz);
        } else {
            let lp = light.position.xyz - i.p_cam;
            let dist2 = max(dot(lp, lp), 1e-6);
            l = lp / sqrt(dist2);
            radiance = radiance / dist2;
            if (light.spot.w > -1.5) {
                let cd = dot(-l, light.spot.xyz);
                radiance = radiance * smoothstep(light.spot.w, light.spot2.x, cd);
            }
        }
        let nl = dot(n, l);
        if (nl <= 0.0 || dot(n_geo, l) <= 0.0) { continue; }
        if (k == 0u) {
            radiance = radiance * shadow_factor(i.p_cam, n_geo, l);
        }
        let h = normalize(l + v);
        let nh = max(dot(n, h), 0.0);
        let vh = max(dot(v, h), 0.0);
        let m = 1.0 - vh;
        let m2 = m * m;
        let f = f0 + (vec3<f32>(1.0) - f0) * (m2 * m2 * m);
        let g = g_schlick(nv, kk) * g_schlick(nl, kk);
        let spec = d_ggx(nh, a) * g * f / (4.0 * nv * nl + 1e-6);
        let diffuse = (vec3<f32>(1.0) - f) * (1.0 - metallic) * s.albedo / PI;
        lo = lo + (diffuse + spec) * radiance * nl;
    }
    lo = lo + frame.ambient.rgb * mix(s.albedo, f0, metallic);
    return vec4<f32>(lo, 1.0);
}

struct LabelsOut {
    @location(0) depth_mm: f32,
    @location(1) id: u32,
    @location(2) normal: vec4<f32>,
    // The flat face normal (from screen-space derivatives), for exact depth resampling.
    @location(3) face_normal: vec4<f32>,
};

// The label values of a fragment (derivatives inside: call in uniform control flow).
fn labels(i: VsOut, front: bool) -> LabelsOut {
    var o: LabelsOut;
    o.depth_mm = i.p_cam.z;
    o.id = object.id.x;
    var n = normalize(i.n_cam);
    if (!front) { n = -n; }
    o.normal = vec4<f32>(n, 0.0);
    var fnrm = normalize(cross(dpdx(i.p_cam), dpdy(i.p_cam)));
    if (dot(fnrm, i.p_cam) > 0.0) { fnrm = -fnrm; }
    o.face_normal = vec4<f32>(fnrm, 0.0);
    return o;
}

@fragment
fn fs_labels(i: VsOut, @builtin(front_facing) front: bool) -> LabelsOut {
    return labels(i, front);
}

struct ColorLabelsOut {
    @location(0) color: vec4<f32>,
    @location(1) depth_mm: f32,
    @location(2) id: u32,
    @location(3) normal: vec4<f32>,
    @location(4) face_normal: vec4<f32>,
};

// Colour and labels in one geometry pass (single-sampled targets only: the labels must be
// exact pixel-centre values, never multisampled).
@fragment
fn fs_color_labels(i: VsOut, @builtin(front_facing) front: bool) -> ColorLabelsOut {
    let l = labels(i, front);
    var o: ColorLabelsOut;
    o.depth_mm = l.depth_mm;
    o.id = l.id;
    o.normal = l.normal;
    o.face_normal = l.face_normal;
    o.color = shade(i, front);
    return o;
}

@fragment
fn fs_id_only(i: VsOut) -> @location(0) u32 {
    return object.id.x;
}
