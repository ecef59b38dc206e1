// photopose forward pass: metallic-roughness PBR (GGX, Smith-Schlick, Schlick Fresnel) in
// the OpenCV camera frame, writing colour, camera-z depth (mm) and the object id.

const PI: f32 = 3.14159265358979;
const MAX_LIGHTS: u32 = 32u;

struct Light {
    // xyz: position in the camera frame (mm); w: unused.
    position: vec4<f32>,
    // rgb: radiant intensity (linear units per steradian at 1 mm); w: unused.
    color: vec4<f32>,
};

struct Frame {
    clip_from_cam: mat4x4<f32>,
    ambient: vec4<f32>,
    light_count: vec4<u32>,
    lights: array<Light, MAX_LIGHTS>,
};

struct Object {
    cam_from_model: mat4x4<f32>,
    base_color: vec4<f32>,
    // x: metallic, y: roughness
    params: vec4<f32>,
    id: vec4<u32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(1) @binding(0) var<uniform> object: Object;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) p_cam: vec3<f32>,
    @location(1) n_cam: vec3<f32>,
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    let p = object.cam_from_model * vec4<f32>(v.position, 1.0);
    o.p_cam = p.xyz;
    o.n_cam = (object.cam_from_model * vec4<f32>(v.normal, 0.0)).xyz;
    o.clip = frame.clip_from_cam * p;
    return o;
}

struct FsOut {
    @location(0) color: vec4<f32>,
    @location(1) depth_mm: f32,
    @location(2) id: u32,
};

fn d_ggx(nh: f32, a: f32) -> f32 {
    let a2 = a * a;
    let d = nh * nh * (a2 - 1.0) + 1.0;
    return a2 / (PI * d * d);
}

fn g_schlick(x: f32, k: f32) -> f32 {
    return x / (x * (1.0 - k) + k);
}

@fragment
fn fs_main(i: VsOut, @builtin(front_facing) front: bool) -> FsOut {
    var n = normalize(i.n_cam);
    if (!front) { n = -n; }
    let v = normalize(-i.p_cam); // the camera sits at the origin
    let base = object.base_color.rgb;
    let metallic = object.params.x;
    let rough = clamp(object.params.y, 0.03, 1.0);
    let a = rough * rough;
    let f0 = mix(vec3<f32>(0.04), base, metallic);
    let nv = max(dot(n, v), 1e-4);
    var lo = vec3<f32>(0.0);
    for (var k = 0u; k < min(frame.light_count.x, MAX_LIGHTS); k = k + 1u) {
        let lp = frame.lights[k].position.xyz - i.p_cam;
        let dist2 = max(dot(lp, lp), 1e-6);
        let l = lp / sqrt(dist2);
        let nl = dot(n, l);
        if (nl <= 0.0) { continue; }
        let h = normalize(l + v);
        let nh = max(dot(n, h), 0.0);
        let vh = max(dot(v, h), 0.0);
        let f = f0 + (vec3<f32>(1.0) - f0) * pow(1.0 - vh, 5.0);
        let kk = (rough + 1.0) * (rough + 1.0) / 8.0;
        let g = g_schlick(nv, kk) * g_schlick(nl, kk);
        let spec = d_ggx(nh, a) * g * f / (4.0 * nv * nl + 1e-6);
        let diffuse = (vec3<f32>(1.0) - f) * (1.0 - metallic) * base / PI;
        lo = lo + (diffuse + spec) * frame.lights[k].color.rgb * nl / dist2;
    }
    lo = lo + frame.ambient.rgb * mix(base, f0, metallic);
    var o: FsOut;
    o.color = vec4<f32>(lo, 1.0);
    o.depth_mm = i.p_cam.z;
    o.id = object.id.x;
    return o;
}
