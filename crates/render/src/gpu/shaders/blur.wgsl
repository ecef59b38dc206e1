// Separable Gaussian blur of the linear HDR image (optical blur before the sensor): `fs_blur`
// runs along x; the post pass applies the same kernel along y as it reads the result.

struct Blur {
    // x: the kernel's parameter s (px; exp(-k^2 / 2 s^2)), y: radius (px)
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> blur: Blur;
@group(0) @binding(1) var src: texture_2d<f32>;

@fragment
fn fs_blur(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<i32>(textureDimensions(src));
    let p = vec2<i32>(frag.xy);
    let sigma = blur.params.x;
    let r = i32(blur.params.y);
    var acc = vec4<f32>(0.0);
    var wsum = 0.0;
    for (var k = -r; k <= r; k = k + 1) {
        let q = clamp(p + vec2<i32>(k, 0), vec2<i32>(0), size - vec2<i32>(1));
        let w = exp(-0.5 * f32(k * k) / (sigma * sigma));
        acc = acc + w * textureLoad(src, q, 0);
        wsum = wsum + w;
    }
    return acc / wsum;
}
