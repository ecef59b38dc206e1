// photopose thin-lens defocus: each pixel of the view gathers the radiance of the pixels on
// its circle of confusion. The CoC radius of a surface at camera depth z (mm) is
// r(z) = k |1 - S / z| view pixels (S: the focused distance; k from the focal length,
// f-number and pixel pitch, see `SensorModel`); background pixels (no surface) are at
// infinity, r = k. A sample q contributes to p when its own circle covers p, so sharp
// surfaces do not smear onto their surroundings.

struct Defocus {
    // x: k (view pixels), y: focused distance S (mm), z: largest radius (view pixels)
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> dof: Defocus;
// rgb: radiance, a: camera depth of the surface (mm; 0: none), as the shading pass writes it
@group(0) @binding(1) var src: texture_2d<f32>;

// Taps per gathered disc: about one per 1.5 px^2 of the circle, at most MAX_SAMPLES (a loop
// with fewer trips costs less also in llvmpipe, which runs a loop while any lane needs it).
const MAX_SAMPLES: f32 = 48.0;
const GOLDEN_ANGLE: f32 = 2.39996323;

fn coc(z: f32) -> f32 {
    var r = dof.params.x;
    if (z > 0.0) { r = dof.params.x * abs(1.0 - dof.params.y / z); }
    return min(r, dof.params.z);
}

@fragment
fn fs_defocus(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<i32>(textureDimensions(src));
    let p = vec2<i32>(frag.xy);
    let own = textureLoad(src, p, 0);
    let r = coc(own.a);
    // Vogel's spiral: n points spread evenly over the disc of radius r (none when sharp).
    let n = u32(select(clamp(ceil(2.0 * r * r), 8.0, MAX_SAMPLES), 0.0, r < 0.5));
    var acc = own.rgb;
    var wsum = 1.0;
    for (var k = 0u; k < n; k = k + 1u) {
        let t = (f32(k) + 0.5) / f32(n);
        let a = f32(k) * GOLDEN_ANGLE;
        let d = r * sqrt(t) * vec2<f32>(cos(a), sin(a));
        let q = clamp(p + vec2<i32>(round(d)), vec2<i32>(0), size - vec2<i32>(1));
        // The sample counts where its own circle reaches this pixel (half a pixel of slack).
        let c = textureLoad(src, q, 0);
        let w = select(0.0, 1.0, coc(c.a) + 0.5 >= length(d));
        acc = acc + w * c.rgb;
        wsum = wsum + w;
    }
    return vec4<f32>(acc / wsum, own.a);
}
