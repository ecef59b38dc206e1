// photopose background image pass (drawn first into the colour target of the undistorted view).
@group(0) @binding(0) var bg_tex: texture_2d<f32>;
@group(0) @binding(1) var bg_sampler: sampler;

struct BgOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_background(@builtin(vertex_index) i: u32) -> BgOut {
    var o: BgOut;
    o.clip = full_screen(i, 1.0);
    o.uv = vec2<f32>(o.clip.x + 1.0, 1.0 - o.clip.y) * 0.5;
    return o;
}

@fragment
fn fs_background(i: BgOut) -> @location(0) vec4<f32> {
    // Alpha 0: no surface (the defocus pass reads camera depth from alpha).
    return vec4<f32>(textureSampleLevel(bg_tex, bg_sampler, i.uv, 0.0).rgb, 0.0);
}
