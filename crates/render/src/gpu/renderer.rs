//! The renderer: owns the device, the pipelines and the targets frames reuse.
//!
//! A frame is drawn in the undistorted pinhole view of the camera ([`UndistortedView`]),
//! with 2x2 samples per output pixel for anti-aliased colour. Passes, all in one
//! submission: an optional shadow pass for light 0; one geometry pass that writes the
//! G-buffer at every sample (camera-z depth, draw slot and smooth normal in 8 bytes; UV) and
//! a stencil of the material; deferred PBR shading, so its cost is per pixel, not per
//! triangle (CAD meshes put many triangles in a pixel). With MSAA, shading runs once per
//! 2x2 block: a classify pass writes each block's background and, as a depth code, the
//! material at its top-left sample; one full-screen pass per material shades the blocks
//! whose code passes an Equal depth test; a resolve pass gives every sample the shading of
//! the nearest block that sees its surface and averages each block (with a colour
//! background these block passes run only over the rectangle the objects can reach).
//! Otherwise (no MSAA, or `sample_shading`) the background is drawn and one full-screen
//! pass per material shades every sample, kept to its material by the stencil. Then
//! optional defocus and optical blur; per object an id-only pass for full-silhouette masks;
//! and the post pass, which resamples everything into the distorted output through the
//! exact lens table (bilinear colour from the blocks, or tent-filtered from per-sample
//! shading; nearest labels) and applies the sensor model, writing tightly packed buffers
//! that one copy moves into the frame's staging buffer.
//!
//! Meshes, materials and the lens table are uploaded once; per frame only uniforms and the
//! draw table are written. [`Renderer::submit`] returns a [`FrameTicket`] that owns the
//! frame's staging buffer, so the next frame can be drawn while this one is read back
//! ([`Renderer::collect`]); [`Renderer::render`] does both.

use std::sync::Arc;

use bytemuck::Zeroable;
use glam::{DMat3, DMat4, DQuat, DVec2, DVec3};
use wgpu::util::DeviceExt;

use super::binding::*;
use super::buffer_types::*;
use super::scene::{Background, Light, RenderOptions, Scene};
use super::{GpuContext, GpuError};
use crate::camera::Camera;
use crate::lens::UndistortedView;
use crate::mesh::{Material, Mesh};
use crate::pose::Isometry3;

const HDR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
/// The G-buffer, 8 bytes per view sample: camera-z depth (f32 bits, mm); the draw slot (10
/// bits) and the smooth normal octahedral-encoded in two 11-bit unorms (about 1e-3 rad) in
/// one word (common.wgsl). Also the instance passes' id images (object id in y).
const DIS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
/// UVs as f32: half floats cannot address single texels of large textures.
const UV_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Float;
/// The shadow map.
const SHADOW_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The view's depth buffer, with the stencil that holds each pixel's material (1 + index).
const ZBUF_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth24PlusStencil8;
/// Half-rate shading samples: radiance, depth and draw slot, packed (shade.wgsl's
/// `pack_shading`).
const SHADING_SAMPLES_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Uint;
/// Half-rate shading: each shading pixel's material, as a depth code (see shade.wgsl).
const CLASS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Placeholder target of the post passes (their outputs are storage buffers).
const POST_TARGET_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Uint;
/// At most this many materials in one frame (the stencil is 8 bits).
const MAX_MATERIALS: usize = 255;
/// At most this many draws (object groups) in one frame (the G-buffer's slot has 10 bits).
const MAX_DRAWS: usize = 1023;

/// The G-buffer targets, in `fs_gbuffer_uv`'s location order: depth, slot and normals; UV
/// (`fs_gbuffer` writes the first).
fn gbuffer_targets() -> [Option<wgpu::ColorTargetState>; 2] {
    [DIS_FORMAT, UV_FORMAT]
        .map(|format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL }))
}
/// Meshes with more triangles cast their shadow from a copy simplified to about this many.
const SHADOW_PROXY_TRIANGLES: usize = 8_192;
/// The shadow proxy stays within this fraction of the mesh's diameter (0.05%:
/// 0.05 mm on a 100 mm part, below a shadow-map texel of the fitted frustum).
const SHADOW_PROXY_ERROR: f64 = 5e-4;
/// Near and far clip planes, mm. f32 depth keeps ordering well below 0.01 mm at rig
/// distances; the depth *values* come from the camera-z target, not the depth buffer.
const NEAR_MM: f64 = 1.0;
const FAR_MM: f64 = 1.0e5;

/// The clip-space matrix of a pinhole camera for wgpu (NDC y up, depth 0..1), from OpenCV
/// intrinsics: pixel centre (u, v) maps to framebuffer position (u + 0.5, v + 0.5).
pub fn clip_from_cam(cam: &Camera, near: f64, far: f64) -> DMat4 {
    let (w, h) = (cam.width as f64, cam.height as f64);
    let a = far / (far - near);
    DMat4::from_cols_array(&[
        2.0 * cam.fx / w,
        0.0,
        0.0,
        0.0,
        0.0,
        -2.0 * cam.fy / h,
        0.0,
        0.0,
        2.0 * (cam.cx + 0.5) / w - 1.0,
        1.0 - 2.0 * (cam.cy + 0.5) / h,
        a,
        1.0,
        0.0,
        0.0,
        -a * near,
        0.0,
    ])
}

/// The rectangle of 2 x 2 blocks of the undistorted `view` (x, y, width, height) outside of
/// which none of `objects` (cam_from_model, model-frame box, model-frame bounding sphere)
/// covers a sample: per object, the bounding rectangles of its model-frame box and of the
/// camera-aligned cube around its bounding sphere, projected into the view (both hold its
/// projection, so their intersection does), united over the objects and widened by one
/// block on each side. The whole view where a box reaches the near plane
/// (its projection is unbounded); width 0 when every object lies outside the view.
fn object_blocks(
    view: &Camera,
    objects: impl IntoIterator<Item = (Isometry3, (DVec3, DVec3), (DVec3, f64))>,
) -> [u32; 4] {
    let (bw, bh) = (view.width.div_ceil(2), view.height.div_ceil(2));
    // Framebuffer coordinates of the view (pixel u's centre is at u + 0.5) of the corners
    // of the box [a, b] mapped by `f`; `None` where one reaches the near plane.
    let rect = |a: DVec3, b: DVec3, f: &dyn Fn(DVec3) -> DVec3| {
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for k in 0..8 {
            let p = f(DVec3::new(
                if k & 1 == 0 { a.x } else { b.x },
                if k & 2 == 0 { a.y } else { b.y },
                if k & 4 == 0 { a.z } else { b.z },
            ));
            if p.z <= NEAR_MM {
                return None;
            }
            let q = DVec2::new(view.fx * p.x / p.z + view.cx + 0.5, view.fy * p.y / p.z + view.cy + 0.5);
            lo = lo.min(q);
            hi = hi.max(q);
        }
        Some((lo, hi))
    };
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for (cam_from_model, (a, b), (centre, r)) in objects {
        if a.x > b.x {
            continue; // no vertices
        }
        let c = cam_from_model.transform_point(centre);
        let boxed = rect(a, b, &|p| cam_from_model.transform_point(p));
        let sphere = rect(c - DVec3::splat(r), c + DVec3::splat(r), &|p| p);
        let (l, h) = match (boxed, sphere) {
            (Some(x), Some(y)) => (x.0.max(y.0), x.1.min(y.1)),
            (Some(x), None) | (None, Some(x)) => x,
            (None, None) => return [0, 0, bw, bh],
        };
        lo = lo.min(l);
        hi = hi.max(h);
    }
    // In blocks, widened by one block for rounding (vertices are transformed in f32).
    let x0 = ((lo.x / 2.0).floor() - 1.0).clamp(0.0, bw as f64);
    let y0 = ((lo.y / 2.0).floor() - 1.0).clamp(0.0, bh as f64);
    let x1 = ((hi.x / 2.0).ceil() + 1.0).clamp(0.0, bw as f64);
    let y1 = ((hi.y / 2.0).ceil() + 1.0).clamp(0.0, bh as f64);
    if !(x1 > x0 && y1 > y0) {
        return [0, 0, 0, 0];
    }
    [x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32]
}

/// One layer of triplanar surface maps (all layers of a set share one size).
#[derive(Debug, Clone)]
pub struct SurfaceLayer {
    /// Albedo variation, sRGB-encoded; multiplies the material's base colour.
    pub albedo: image::RgbaImage,
    /// Roughness factor, linear 0..255 for 0..1; multiplies the material's roughness.
    pub roughness: image::GrayImage,
    /// Tangent-space normal map, (n + 1) / 2: x along the image's columns (+u), y along its
    /// rows (+v), z out of the surface (as [`photopose_texture::maps`] writes them).
    pub normal: image::RgbaImage,
}

impl SurfaceMaps {
    /// Maps made by the texture crate: one set (every orientation) or three (up-skin,
    /// walls, down-skin, in that order). Albedo and roughness are absolute, so use them with
    /// [`MaterialDesc::textured_metal`] (base colour and roughness factors of 1).
    pub fn from_texture(sets: &[photopose_texture::maps::MapSet]) -> Result<Self, GpuError> {
        use photopose_texture::pbf::Skin;
        let ok = match sets {
            [_] => true,
            [a, b, c] => (a.skin, b.skin, c.skin) == (Skin::Up, Skin::Wall, Skin::Down),
            _ => false,
        };
        if !ok || sets.iter().any(|s| s.size != sets[0].size || s.texel_mm != sets[0].texel_mm) {
            return Err(GpuError::Operation(
                "surface maps: give one set, or up, wall and down sets of one size and texel".into(),
            ));
        }
        let layers = sets
            .iter()
            .map(|s| SurfaceLayer {
                albedo: s.albedo_image(),
                roughness: s.roughness_image(),
                normal: s.normal_image(),
            })
            .collect();
        Ok(Self { layers, mm_per_texel: sets[0].texel_mm, normal_strength: 1.0 })
    }
}

/// Surface maps applied by triplanar projection in model millimetres: one layer for every
/// orientation, or three (up-skin, walls, down-skin) blended by the model-frame normal
/// against the build direction +z.
#[derive(Debug, Clone)]
pub struct SurfaceMaps {
    /// One or three layers.
    pub layers: Vec<SurfaceLayer>,
    /// Physical size of a texel, mm.
    pub mm_per_texel: f64,
    /// Scale of the normal map's tangential components (1 = as stored).
    pub normal_strength: f32,
}

/// A material description to upload.
#[derive(Debug, Clone)]
pub struct MaterialDesc {
    /// Linear base colour (for metals, F0).
    pub base_color: [f32; 3],
    /// Metalness 0..1.
    pub metallic: f32,
    /// Perceptual roughness 0..1.
    pub roughness: f32,
    /// Base-colour texture sampled with the mesh's UVs (sRGB RGBA8).
    pub base_color_texture: Option<Arc<image::RgbaImage>>,
    /// Triplanar surface maps (used instead of UVs; CAD meshes have none).
    pub maps: Option<SurfaceMaps>,
}

impl MaterialDesc {
    /// As-built Ti-64: F0 about (0.54, 0.50, 0.45) linear, fully metallic, rough.
    pub fn ti64() -> Self {
        Self { base_color: [0.54, 0.50, 0.45], metallic: 1.0, roughness: 0.45, base_color_texture: None, maps: None }
    }
    /// A metal whose colour and roughness come entirely from its surface maps (factors 1).
    pub fn textured_metal(maps: SurfaceMaps) -> Self {
        Self { base_color: [1.0; 3], metallic: 1.0, roughness: 1.0, base_color_texture: None, maps: Some(maps) }
    }
    /// A dielectric of one colour.
    pub fn matte(base_color: [f32; 3], roughness: f32) -> Self {
        Self { base_color, metallic: 0.0, roughness, base_color_texture: None, maps: None }
    }
    fn from_mesh_material(m: &Material, has_uvs: bool) -> Self {
        Self {
            base_color: [m.base_color[0], m.base_color[1], m.base_color[2]],
            metallic: m.metallic,
            roughness: m.roughness,
            base_color_texture: if has_uvs { m.base_color_texture.clone() } else { None },
            maps: None,
        }
    }
}

/// A material on the GPU.
pub struct GpuMaterial {
    bind_group: wgpu::BindGroup,
    /// Which shader variant draws it (bit 0: UV texture, bit 1: triplanar maps).
    kind: usize,
}

/// A mesh on the GPU, with its own materials: uploaded once, drawn in many frames.
pub struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    groups: Vec<(std::ops::Range<u32>, usize)>,
    materials: Vec<GpuMaterial>,
    /// Bounding sphere in the model frame (centre, radius), for shadow frusta and the view's
    /// object rectangle.
    sphere: (DVec3, f64),
    /// Bounding box in the model frame (min, max corners), for the view's object rectangle.
    bbox: (DVec3, DVec3),
    triangles: usize,
    /// Closed meshes are drawn with back faces culled.
    closed: bool,
    /// What the shadow pass draws for large meshes: a simplified copy (vertices, indices,
    /// index count); `None` draws the mesh itself.
    shadow_proxy: Option<(wgpu::Buffer, wgpu::Buffer, u32)>,
}

impl GpuMesh {
    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.triangles
    }

    /// Number of triangles the shadow pass draws (fewer than [`GpuMesh::triangles`] when a
    /// large mesh casts its shadow from a simplified copy).
    pub fn shadow_triangles(&self) -> usize {
        self.shadow_proxy.as_ref().map_or(self.triangles, |p| p.2 as usize / 3)
    }
}

/// A rendered frame, read back.
pub struct Frame {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// The sensor's image (RGB or grey, 8 or 16 bit).
    pub color: image::DynamicImage,
    /// Camera-frame z of the visible surface, mm (OpenCV frame, BOP's depth); 0 = nothing.
    pub depth_mm: Vec<f32>,
    /// Id of the visible object per pixel (0 = background): the visible masks.
    pub ids: Vec<u32>,
    /// Per object (id, full-silhouette mask ignoring occlusion), when asked for.
    pub instance_masks: Vec<(u32, Vec<bool>)>,
    /// Camera-frame unit normals of the visible surface, when asked for.
    pub normals: Option<Vec<[f32; 3]>>,
}

impl Frame {
    /// The visible mask of one object.
    pub fn visible_mask(&self, id: u32) -> Vec<bool> {
        self.ids.iter().map(|&i| i == id).collect()
    }
}

/// The radius of the sampled blur kernel of parameter `s`: 3 s, less where the taps beyond
/// would weigh under 1e-3 of the centre (small kernels).
fn blur_radius(s: f64) -> i64 {
    let negligible = s * (2.0 * 1000f64.ln()).sqrt();
    ((3.0 * s).ceil() as i64).min((negligible.floor() as i64).max(1))
}

/// The parameter s of the sampled kernel exp(-k^2 / (2 s^2)), |k| <= [`blur_radius`], that
/// blur.wgsl uses, chosen so that the kernel's variance is `sigma`^2 px^2. Sampling the
/// Gaussian at integer pixels with s = sigma loses variance below about 1 px (at sigma 0.4
/// the kernel's variance would be half of sigma^2).
fn discrete_gaussian_parameter(sigma: f32) -> f32 {
    let variance = |s: f64| {
        let r = blur_radius(s);
        let (mut w, mut m2) = (0.0, 0.0);
        for k in -r..=r {
            let g = (-0.5 * (k * k) as f64 / (s * s)).exp();
            w += g;
            m2 += g * (k * k) as f64;
        }
        m2 / w
    };
    let target = sigma as f64 * sigma as f64;
    // The variance rises monotonically with s; bisect between sigma and sigma + 1.
    let (mut lo, mut hi) = (sigma as f64, sigma as f64 + 1.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if variance(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)) as f32
}

/// Textures and output buffers for one (camera, anti-aliasing) configuration.
struct Targets {
    camera: Camera,
    /// The options these targets were made for (msaa, sample shading, supersample).
    key: (u32, bool, f64),
    view: UndistortedView,
    /// The radiance the post pass reads: the shading target, or with half-rate shading the
    /// resolved 2 x 2 blocks of the view.
    hdr_view: wgpu::TextureView,
    /// Half-rate shading (MSAA without sample shading), one pixel per 2 x 2 block of the view.
    half: Option<HalfRate>,
    zbuf_view: wgpu::TextureView,
    dis_view: wgpu::TextureView,
    uvs_view: wgpu::TextureView,
    inst_view: wgpu::TextureView,
    /// The post pass's outputs: colour (two words per pixel at most), depth, ids, normals,
    /// and one object's full-silhouette ids.
    out: [wgpu::Buffer; 5],
    post_buf: wgpu::Buffer,
    /// The shading passes' G-buffer inputs (rebuilt when the draw table grows).
    shade_bg: wgpu::BindGroup,
    post_target: wgpu::TextureView,
    post_bg: wgpu::BindGroup,
    post_dof_bg: wgpu::BindGroup,
    /// Defocused radiance, and the defocus pass's inputs.
    dof_view: wgpu::TextureView,
    dof_bg: wgpu::BindGroup,
    post_inst_bg: wgpu::BindGroup,
    /// Optical blur at output resolution: the resampled radiance and that blurred along x
    /// (the post pass's binding 3; it blurs along y itself), and the blur pass's inputs.
    out_radiance: [wgpu::TextureView; 2],
    blur_bg: wgpu::BindGroup,
}

/// The targets of half-rate shading: shading samples, their material codes, and the
/// resolve pass's inputs.
struct HalfRate {
    shade_view: wgpu::TextureView,
    class_view: wgpu::TextureView,
    resolve_bg: wgpu::BindGroup,
}

struct Shadow {
    size: u32,
    view: wgpu::TextureView,
}

/// A frame submitted by [`Renderer::submit`], read back by [`Renderer::collect`]. It owns
/// its staging buffer, so several frames can be in flight; dropping it discards the frame.
pub struct FrameTicket {
    /// The renderer that submitted it ([`Renderer::collect`] refuses others' tickets).
    owner: usize,
    staging: wgpu::Buffer,
    submission: wgpu::SubmissionIndex,
    mapped: std::sync::mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>,
    width: u32,
    height: u32,
    grey: bool,
    bit_depth: u8,
    instance_ids: Vec<u32>,
    layout: StagingLayout,
}

/// The post pass's compile-time switches (post.wgsl's overrides).
#[derive(Clone, Copy, PartialEq, Eq, Debug, Default)]
struct PostKey {
    table: bool,
    /// The radiance is the resolve pass's 2 x 2 blocks (half-rate shading).
    resolved: bool,
    /// Tent filter over a supersampled view shaded per sample.
    tent: bool,
    noise: bool,
    grey: bool,
    srgb: bool,
    wide: bool,
    normals: bool,
    /// The radiance comes blurred at output resolution (binding 3), not from the view.
    blurred: bool,
}

/// Per-pass wall times of a frame, when profiling is on: the encoder is cut after each
/// stage, submitted and waited for (which serialises the frame, so only for profiling).
struct PassTimer {
    on: bool,
    t0: std::time::Instant,
    last: f64,
    marks: Vec<(&'static str, f64)>,
}

impl PassTimer {
    fn new(on: bool) -> Self {
        Self { on, t0: std::time::Instant::now(), last: 0.0, marks: Vec::new() }
    }

    /// Close the stage `name`: submit what `enc` holds and wait for it.
    fn mark(&mut self, name: &'static str, enc: &mut wgpu::CommandEncoder, ctx: &GpuContext) -> Result<(), GpuError> {
        if !self.on {
            return Ok(());
        }
        let done = std::mem::replace(enc, ctx.device.create_command_encoder(&Default::default()));
        ctx.queue.submit([done.finish()]);
        ctx.wait()?;
        let now = self.t0.elapsed().as_secs_f64() * 1e3;
        self.marks.push((name, now - self.last));
        self.last = now;
        Ok(())
    }
}

/// Where each output lies in a frame's staging buffer (bytes).
struct StagingLayout {
    color: (u64, u64),
    depth: (u64, u64),
    ids: (u64, u64),
    normals: (u64, u64),
    instances: u64,
    size: u64,
}

impl StagingLayout {
    fn new(w: u32, h: u32, bit_depth: u8, normals: bool, objects: usize) -> Self {
        let n = w as u64 * h as u64;
        let color = (0, n * if bit_depth > 8 { 8 } else { 4 });
        let depth = (color.1, n * 4);
        let ids = (depth.0 + depth.1, n * 4);
        let normals = (ids.0 + ids.1, if normals { n * 16 } else { 0 });
        let instances = normals.0 + normals.1;
        Self { color, depth, ids, normals, instances, size: instances + objects as u64 * n * 4 }
    }
}

/// Owns the device, pipelines and reusable GPU resources.
pub struct Renderer {
    ctx: GpuContext,
    frame_bgl: wgpu::BindGroupLayout,
    object_bgl: wgpu::BindGroupLayout,
    material_bgl: wgpu::BindGroupLayout,
    shade_bgl: wgpu::BindGroupLayout,
    post_bgl: wgpu::BindGroupLayout,
    bg_bgl: wgpu::BindGroupLayout,
    blur_bgl: wgpu::BindGroupLayout,
    blur_pipeline: wgpu::RenderPipeline,
    dof_bgl: wgpu::BindGroupLayout,
    dof_pipeline: wgpu::RenderPipeline,
    /// Defocus uniforms.
    dof_buf: wgpu::Buffer,
    /// Blur uniforms of the x pass.
    blur_buf: wgpu::Buffer,
    shade_module: wgpu::ShaderModule,
    shade_layout: wgpu::PipelineLayout,
    /// Shading pipelines by (material kind, shadows, stochastic triplanar, half rate), built
    /// on first use.
    shade_pipelines: Vec<((usize, bool, bool, bool), wgpu::RenderPipeline)>,
    /// Half-rate shading: the pass that writes each shading pixel's material code, and the
    /// resolve into 2 x 2 blocks.
    classify_pipeline: [wgpu::RenderPipeline; 2],
    /// The classify pass's background group for colour backgrounds (a dummy image).
    no_background: wgpu::BindGroup,
    resolve_bgl: wgpu::BindGroupLayout,
    resolve_pipeline: wgpu::RenderPipeline,
    bg_pipeline: wgpu::RenderPipeline,
    /// G-buffer ([without, with UVs]), id-only and shadow pipelines: [double-sided, culled].
    gbuffer_pipeline: [[wgpu::RenderPipeline; 2]; 2],
    id_pipeline: [wgpu::RenderPipeline; 2],
    shadow_pipeline: [wgpu::RenderPipeline; 2],
    post_module: wgpu::ShaderModule,
    post_layout: wgpu::PipelineLayout,
    /// Post pipelines by (entry point, switches: see [`PostKey`]), built on first use.
    post_pipelines: Vec<((&'static str, PostKey), wgpu::RenderPipeline)>,
    frame_buf: wgpu::Buffer,
    object_buf: wgpu::Buffer,
    object_bg: wgpu::BindGroup,
    object_stride: u64,
    object_capacity: usize,
    /// The frame's draw table (storage) and the shading passes' uniforms.
    draws_buf: wgpu::Buffer,
    draws_capacity: usize,
    /// The draw table as the post passes bind it (group 1).
    post_draws_bgl: wgpu::BindGroupLayout,
    post_draws_bg: wgpu::BindGroup,
    pass_buf: wgpu::Buffer,
    linear_sampler: wgpu::Sampler,
    gather_sampler: wgpu::Sampler,
    repeat_sampler: wgpu::Sampler,
    shadow_sampler: wgpu::Sampler,
    dummy_2d: wgpu::TextureView,
    dummy_albedo: wgpu::TextureView,
    dummy_normal: wgpu::TextureView,
    shadow: Shadow,
    frame_bg: wgpu::BindGroup,
    /// The shadow pass cannot bind the map it writes: this frame group has a dummy map.
    frame_bg_shadow: wgpu::BindGroup,
    targets: Option<Targets>,
    background: Option<(Arc<image::RgbaImage>, wgpu::BindGroup)>,
    /// Staging buffers of collected frames, for reuse.
    staging_pool: Vec<wgpu::Buffer>,
    /// Unique per renderer, stamped on its tickets.
    id: usize,
    /// Time every pass of the next frames (see [`Renderer::set_pass_timing`]).
    pass_timing: bool,
    last_pass_ms: Vec<(&'static str, f64)>,
}

/// Source of [`Renderer`] ids.
static NEXT_RENDERER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

fn code_att(h: &HalfRate, load: wgpu::LoadOp<f32>) -> Option<wgpu::RenderPassDepthStencilAttachment<'_>> {
    Some(wgpu::RenderPassDepthStencilAttachment {
        view: &h.class_view,
        depth_ops: Some(wgpu::Operations { load, store: wgpu::StoreOp::Store }),
        stencil_ops: None,
    })
}

impl Renderer {
    /// Create the device and every pipeline.
    pub fn new() -> Result<Self, GpuError> {
        let ctx = GpuContext::new()?;
        let d = &ctx.device;
        let float = |filterable| wgpu::TextureSampleType::Float { filterable };
        let d2 = wgpu::TextureViewDimension::D2;
        let arr = wgpu::TextureViewDimension::D2Array;
        let uint = wgpu::TextureSampleType::Uint;
        let bgl = |label, entries: &[wgpu::BindGroupLayoutEntry]| {
            d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(label), entries })
        };
        let frame_bgl = bgl(
            "frame",
            &[
                uniform_entry(0, false),
                texture_entry(1, wgpu::TextureSampleType::Depth, d2),
                sampler_entry(2, wgpu::SamplerBindingType::Comparison),
            ],
        );
        let object_bgl = bgl("object", &[uniform_entry(0, true)]);
        let material_bgl = bgl(
            "material",
            &[
                uniform_entry(0, false),
                texture_entry(1, float(true), d2),
                texture_entry(2, float(true), arr),
                texture_entry(3, float(true), arr),
                sampler_entry(4, wgpu::SamplerBindingType::Filtering),
            ],
        );
        let shade_bgl = bgl(
            "shade",
            &[
                uniform_entry(0, false),
                texture_entry(4, uint, d2),
                texture_entry(5, float(false), d2),
                storage_entry(6, true),
            ],
        );
        let post_bgl = bgl(
            "post",
            &[
                uniform_entry(0, false),
                storage_entry(1, true),
                texture_entry(2, float(true), d2),
                texture_entry(3, float(false), d2),
                texture_entry(4, uint, d2),
                sampler_entry(5, wgpu::SamplerBindingType::Filtering),
                storage_entry(8, false),
                storage_entry(9, false),
                storage_entry(10, false),
                storage_entry(11, false),
            ],
        );
        let bg_bgl = bgl(
            "background",
            &[texture_entry(0, float(true), d2), sampler_entry(1, wgpu::SamplerBindingType::Filtering)],
        );
        let blur_bgl = bgl("blur", &[uniform_entry(0, false), texture_entry(1, float(false), d2)]);
        let dof_bgl = bgl("defocus", &[uniform_entry(0, false), texture_entry(1, float(false), d2)]);
        let resolve_bgl = bgl(
            "resolve",
            &[
                texture_entry(0, uint, d2),
                texture_entry(1, uint, d2),
                sampler_entry(2, wgpu::SamplerBindingType::NonFiltering),
            ],
        );
        // Without naga's injected checks (per access bounds checks, loop counters): llvmpipe
        // runs them per lane, and the device's robust buffer and image access (which wgpu
        // enables on Vulkan) already bounds every access. Our shaders index only within the
        // draw table, the targets and fixed-size arrays.
        let module = |label, src: &str| {
            let desc =
                wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(src.into()) };
            // SAFETY: see above; the WGSL is still validated by naga.
            unsafe { d.create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked()) }
        };
        let scene_module = module("scene", include_str!("shaders/scene.wgsl"));
        let shade_module =
            module("shade", concat!(include_str!("shaders/common.wgsl"), include_str!("shaders/shade.wgsl")));
        let post_module =
            module("post", concat!(include_str!("shaders/common.wgsl"), include_str!("shaders/post.wgsl")));
        let bg_module =
            module("background", concat!(include_str!("shaders/common.wgsl"), include_str!("shaders/background.wgsl")));
        let blur_module =
            module("blur", concat!(include_str!("shaders/common.wgsl"), include_str!("shaders/blur.wgsl")));
        let dof_module =
            module("defocus", concat!(include_str!("shaders/common.wgsl"), include_str!("shaders/defocus.wgsl")));
        let resolve_module =
            module("resolve", concat!(include_str!("shaders/common.wgsl"), include_str!("shaders/resolve.wgsl")));
        let layout = |label, groups: &[&wgpu::BindGroupLayout]| {
            let groups: Vec<Option<&wgpu::BindGroupLayout>> = groups.iter().map(|g| Some(*g)).collect();
            d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &groups,
                immediate_size: 0,
            })
        };
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        // A full-screen pass: `vs_full`/`vs_background` and one fragment entry.
        let screen_pipeline =
            |label, layout: &wgpu::PipelineLayout, module: &wgpu::ShaderModule, vs: &str, fs: &str| {
                Self::screen_pipeline(d, label, layout, module, vs, fs, HDR_FORMAT, None, &[])
            };
        let post_draws_bgl = bgl("post draws", &[storage_entry(0, true)]);
        let post_layout = layout("post", &[&post_bgl, &post_draws_bgl]);
        let blur_pipeline = screen_pipeline("blur", &layout("blur", &[&blur_bgl]), &blur_module, "vs_full", "fs_blur");
        let bg_pipeline = screen_pipeline(
            "background",
            &layout("background", &[&bg_bgl]),
            &bg_module,
            "vs_background",
            "fs_background",
        );
        let dof_pipeline =
            screen_pipeline("defocus", &layout("defocus", &[&dof_bgl]), &dof_module, "vs_full", "fs_defocus");
        let resolve_pipeline =
            screen_pipeline("resolve", &layout("resolve", &[&resolve_bgl]), &resolve_module, "vs_full", "fs_resolve");
        let dof_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("defocus"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let blur_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("blur"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let scene_layout = layout("scene", &[&frame_bgl, &object_bgl]);
        let shade_layout = layout("shade", &[&frame_bgl, &shade_bgl, &material_bgl]);
        // Half rate: [colour background (the pass's clear value; codes only), image background].
        let classify_layout = layout("classify", &[&frame_bgl, &shade_bgl, &bg_bgl]);
        let classify_pipeline = [false, true].map(|image| {
            let write_mask = if image { wgpu::ColorWrites::ALL } else { wgpu::ColorWrites::empty() };
            d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("classify"),
                layout: Some(&classify_layout),
                vertex: wgpu::VertexState {
                    module: &shade_module,
                    entry_point: Some("vs_full"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: CLASS_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Always),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shade_module,
                    entry_point: Some(if image { "fs_classify" } else { "fs_classify_code" }),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: SHADING_SAMPLES_FORMAT,
                        blend: None,
                        write_mask,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        });
        let gbuffer_targets = gbuffer_targets();
        let scene = |fs, targets: &[Option<wgpu::ColorTargetState>], depth: wgpu::DepthStencilState| {
            [false, true]
                .map(|cull| Self::scene_pipeline(d, &scene_layout, &scene_module, fs, targets, depth.clone(), cull))
        };
        let gbuffer_pipeline = [
            scene(Some("fs_gbuffer"), &gbuffer_targets[..1], depth_state(ZBUF_FORMAT, true)),
            scene(Some("fs_gbuffer_uv"), &gbuffer_targets, depth_state(ZBUF_FORMAT, true)),
        ];
        let id_pipeline = scene(Some("fs_id_only"), &[target(DIS_FORMAT)], depth_state(ZBUF_FORMAT, false));
        let shadow_pipeline = scene(None, &[], depth_state(SHADOW_FORMAT, false));

        let frame_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame"),
            size: std::mem::size_of::<FrameU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let align = d.limits().min_uniform_buffer_offset_alignment as u64;
        let object_stride = (std::mem::size_of::<ObjectU>() as u64).div_ceil(align) * align;
        let (object_buf, object_bg) = Self::object_buffer(d, &object_bgl, object_stride, 16);
        let draws_buf = Self::draws_buffer(d, 16);
        let post_draws_bg = Self::draws_group(d, &post_draws_bgl, &draws_buf);
        let pass_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("shading pass"),
            size: std::mem::size_of::<PassU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let sampler = |address: wgpu::AddressMode, mip: wgpu::MipmapFilterMode| {
            d.create_sampler(&wgpu::SamplerDescriptor {
                address_mode_u: address,
                address_mode_v: address,
                address_mode_w: address,
                mag_filter: wgpu::FilterMode::Linear,
                min_filter: wgpu::FilterMode::Linear,
                mipmap_filter: mip,
                // No anisotropic filtering: llvmpipe implements it in software at great cost.
                anisotropy_clamp: 1,
                ..Default::default()
            })
        };
        let linear_sampler = sampler(wgpu::AddressMode::ClampToEdge, wgpu::MipmapFilterMode::Nearest);
        // For textureGather of the G-buffer (a 2 x 2 footprint, no filtering).
        let gather_sampler = d.create_sampler(&wgpu::SamplerDescriptor::default());
        let repeat_sampler = sampler(wgpu::AddressMode::Repeat, wgpu::MipmapFilterMode::Nearest);
        let shadow_sampler = d.create_sampler(&wgpu::SamplerDescriptor {
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let one = |label, format, layers: u32, px: &[u8]| {
            d.create_texture_with_data(
                &ctx.queue,
                &wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: layers },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                },
                wgpu::util::TextureDataOrder::LayerMajor,
                px,
            )
        };
        let arr_view = |t: wgpu::Texture| {
            t.create_view(&wgpu::TextureViewDescriptor {
                dimension: Some(wgpu::TextureViewDimension::D2Array),
                ..Default::default()
            })
        };
        let dummy_2d = one("white", wgpu::TextureFormat::Rgba8UnormSrgb, 1, &[255; 4]).create_view(&Default::default());
        let dummy_albedo = arr_view(one("white arr", wgpu::TextureFormat::Rgba8UnormSrgb, 1, &[255; 4]));
        let dummy_normal = arr_view(one("normal arr", wgpu::TextureFormat::Rgba8Unorm, 1, &[128, 128, 255, 255]));
        let shadow = Self::make_shadow(d, 1);
        let frame_bg = Self::frame_bind_group(d, &frame_bgl, &frame_buf, &shadow.view, &shadow_sampler);
        let no_background = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("no background image"),
            layout: &bg_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: res_view(&dummy_2d) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&linear_sampler) },
            ],
        });
        let frame_bg_shadow =
            Self::frame_bind_group(d, &frame_bgl, &frame_buf, &Self::make_shadow(d, 1).view, &shadow_sampler);
        let mut r = Self {
            shade_pipelines: Vec::new(),
            classify_pipeline,
            no_background,
            resolve_bgl,
            resolve_pipeline,
            ctx,
            frame_bgl,
            object_bgl,
            material_bgl,
            shade_bgl,
            post_bgl,
            bg_bgl,
            blur_bgl,
            blur_pipeline,
            dof_bgl,
            dof_pipeline,
            dof_buf,
            blur_buf,
            shade_module,
            shade_layout,
            bg_pipeline,
            gbuffer_pipeline,
            id_pipeline,
            shadow_pipeline,
            post_module,
            post_layout,
            post_pipelines: Vec::new(),
            frame_buf,
            object_buf,
            object_bg,
            object_stride,
            object_capacity: 16,
            draws_buf,
            draws_capacity: 16,
            post_draws_bgl,
            post_draws_bg,
            pass_buf,
            linear_sampler,
            gather_sampler,
            repeat_sampler,
            shadow_sampler,
            dummy_2d,
            dummy_albedo,
            dummy_normal,
            shadow,
            frame_bg,
            frame_bg_shadow,
            targets: None,
            background: None,
            staging_pool: Vec::new(),
            id: NEXT_RENDERER.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            pass_timing: false,
            last_pass_ms: Vec::new(),
        };
        // The common cases, so that a first frame does not pay for their compilation.
        for kind in [0, 2] {
            r.shade_pipeline(kind, true, true, true);
        }
        Ok(r)
    }

    fn vertex_attrs() -> [wgpu::VertexAttribute; 3] {
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2]
    }

    /// A pipeline over the scene's meshes: `fs` None is the depth-only shadow pass.
    fn scene_pipeline(
        d: &wgpu::Device,
        layout: &wgpu::PipelineLayout,
        module: &wgpu::ShaderModule,
        fs: Option<&str>,
        targets: &[Option<wgpu::ColorTargetState>],
        depth: wgpu::DepthStencilState,
        cull: bool,
    ) -> wgpu::RenderPipeline {
        let attrs = Self::vertex_attrs();
        let shadow = fs.is_none();
        d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(fs.unwrap_or("shadow")),
            layout: Some(layout),
            vertex: wgpu::VertexState {
                module,
                entry_point: Some(if shadow { "vs_shadow" } else { "vs_main" }),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: if shadow { &attrs[..1] } else { &attrs },
                })],
            },
            // Closed meshes cull back faces; open meshes are drawn double-sided so their
            // inside shows (and casts shadows).
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: cull.then_some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(depth),
            multisample: wgpu::MultisampleState::default(),
            fragment: fs.map(|fs| wgpu::FragmentState {
                module,
                entry_point: Some(fs),
                compilation_options: Default::default(),
                targets,
            }),
            multiview_mask: None,
            cache: None,
        })
    }

    /// The shading pipeline of a material kind (bit 0: UV texture, bit 1: triplanar maps),
    /// built once. `stochastic`: one triplanar plane and layer per shading sample, chosen at
    /// random by the blend weights (supersampled views: the resolve filter averages them).
    /// `half_rate`: one shading per 2 x 2 block of the view, selected by the classify pass's
    /// material codes.
    fn shade_pipeline(&mut self, kind: usize, shadows: bool, stochastic: bool, half_rate: bool) -> usize {
        let key = (kind, shadows, stochastic, half_rate);
        if let Some(i) = self.shade_pipelines.iter().position(|(k, _)| *k == key) {
            return i;
        }
        let constants = [
            ("UV_TEXTURE", (kind & 1) as f64),
            ("TRIPLANAR", (kind >> 1 & 1) as f64),
            ("SHADOWS", shadows as u32 as f64),
            ("STOCHASTIC", stochastic as u32 as f64),
        ];
        // Only the pixels whose stencil holds the pass's reference (1 + the material).
        let face = wgpu::StencilFaceState {
            compare: wgpu::CompareFunction::Equal,
            fail_op: wgpu::StencilOperation::Keep,
            depth_fail_op: wgpu::StencilOperation::Keep,
            pass_op: wgpu::StencilOperation::Keep,
        };
        let depth = if half_rate {
            // Only the pixels whose material code is the pass's (vs_material).
            wgpu::DepthStencilState {
                format: CLASS_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::Equal),
                stencil: Default::default(),
                bias: Default::default(),
            }
        } else {
            wgpu::DepthStencilState {
                format: ZBUF_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::Always),
                stencil: wgpu::StencilState { front: face, back: face, read_mask: 0xff, write_mask: 0 },
                bias: Default::default(),
            }
        };
        let p = Self::screen_pipeline(
            &self.ctx.device,
            "shade",
            &self.shade_layout,
            &self.shade_module,
            if half_rate { "vs_material" } else { "vs_full" },
            if half_rate { "fs_shade_half" } else { "fs_shade" },
            if half_rate { SHADING_SAMPLES_FORMAT } else { HDR_FORMAT },
            Some(depth),
            &constants,
        );
        self.shade_pipelines.push((key, p));
        self.shade_pipelines.len() - 1
    }

    fn object_buffer(
        d: &wgpu::Device,
        bgl: &wgpu::BindGroupLayout,
        stride: u64,
        capacity: usize,
    ) -> (wgpu::Buffer, wgpu::BindGroup) {
        let buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("objects"),
            size: stride * capacity as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("objects"),
            layout: bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &buf,
                    offset: 0,
                    size: wgpu::BufferSize::new(std::mem::size_of::<ObjectU>() as u64),
                }),
            }],
        });
        (buf, bg)
    }

    /// The post passes' view of the draw table (object ids by slot).
    fn draws_group(d: &wgpu::Device, layout: &wgpu::BindGroupLayout, draws: &wgpu::Buffer) -> wgpu::BindGroup {
        d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("post draws"),
            layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: draws.as_entire_binding() }],
        })
    }

    /// The shading passes' inputs: pass uniforms, G-buffer targets, the draw table.
    fn shade_group(&self, dis: &wgpu::TextureView, uvs: &wgpu::TextureView) -> wgpu::BindGroup {
        self.ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("shade"),
            layout: &self.shade_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.pass_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 4, resource: res_view(dis) },
                wgpu::BindGroupEntry { binding: 5, resource: res_view(uvs) },
                wgpu::BindGroupEntry { binding: 6, resource: self.draws_buf.as_entire_binding() },
            ],
        })
    }

    fn draws_buffer(d: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
        d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("draws"),
            size: (std::mem::size_of::<DrawU>() * capacity) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// The post pipeline for `entry` ("fs_post", "fs_ids", or "fs_resample": the radiance in
    /// output pixels, for the optical blur) and the frame's switches.
    fn post_pipeline(&mut self, entry: &'static str, key: PostKey) -> usize {
        if let Some(i) = self.post_pipelines.iter().position(|(k, _)| *k == (entry, key)) {
            return i;
        }
        let b = |x: bool| x as u32 as f64;
        let constants = [
            ("TABLE", b(key.table)),
            ("RESOLVED", b(key.resolved)),
            ("TENT", b(key.tent)),
            ("NOISE", b(key.noise)),
            ("GREY", b(key.grey)),
            ("SRGB", b(key.srgb)),
            ("WIDE", b(key.wide)),
            ("NORMALS", b(key.normals)),
            ("BLURRED", b(key.blurred)),
        ];
        let p = Self::screen_pipeline(
            &self.ctx.device,
            entry,
            &self.post_layout,
            &self.post_module,
            "vs_full",
            entry,
            // fs_resample writes radiance; the others write storage buffers.
            if entry == "fs_resample" { HDR_FORMAT } else { POST_TARGET_FORMAT },
            None,
            &constants,
        );
        self.post_pipelines.push(((entry, key), p));
        self.post_pipelines.len() - 1
    }

    /// A full-screen pass (one triangle from `vs`) with one colour target.
    #[allow(clippy::too_many_arguments)]
    fn screen_pipeline(
        d: &wgpu::Device,
        label: &str,
        layout: &wgpu::PipelineLayout,
        module: &wgpu::ShaderModule,
        vs: &str,
        fs: &str,
        format: wgpu::TextureFormat,
        depth: Option<wgpu::DepthStencilState>,
        constants: &[(&str, f64)],
    ) -> wgpu::RenderPipeline {
        d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(layout),
            vertex: wgpu::VertexState {
                module,
                entry_point: Some(vs),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module,
                entry_point: Some(fs),
                compilation_options: wgpu::PipelineCompilationOptions { constants, ..Default::default() },
                targets: &[Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL })],
            }),
            multiview_mask: None,
            cache: None,
        })
    }

    fn make_shadow(d: &wgpu::Device, size: u32) -> Shadow {
        let tex = d.create_texture(&wgpu::TextureDescriptor {
            label: Some("shadow map"),
            size: wgpu::Extent3d { width: size, height: size, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: SHADOW_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        });
        Shadow { size, view: tex.create_view(&Default::default()) }
    }

    fn frame_bind_group(
        d: &wgpu::Device,
        bgl: &wgpu::BindGroupLayout,
        buf: &wgpu::Buffer,
        shadow: &wgpu::TextureView,
        sampler: &wgpu::Sampler,
    ) -> wgpu::BindGroup {
        d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(shadow) },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::Sampler(sampler) },
            ],
        })
    }

    /// The device context (adapter report, device, queue).
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Upload a texture with a full mip chain (box-filtered on the CPU).
    fn upload_layers(
        &self,
        label: &str,
        format: wgpu::TextureFormat,
        layers: &[&[u8]],
        w: u32,
        h: u32,
        bpp: u32,
        array: bool,
    ) -> wgpu::TextureView {
        let levels = 32 - w.max(h).leading_zeros();
        let mut data = Vec::new();
        // LayerMajor: every mip of layer 0, then layer 1, ...
        for px in layers {
            let mut cur = px.to_vec();
            let (mut cw, mut ch) = (w, h);
            for level in 0..levels {
                data.extend_from_slice(&cur);
                if level + 1 == levels {
                    break;
                }
                let (nw, nh) = ((cw / 2).max(1), (ch / 2).max(1));
                let mut next = vec![0u8; (nw * nh * bpp) as usize];
                for y in 0..nh {
                    for x in 0..nw {
                        for c in 0..bpp {
                            let mut sum = 0u32;
                            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                                let sx = (2 * x + dx).min(cw - 1);
                                let sy = (2 * y + dy).min(ch - 1);
                                sum += cur[((sy * cw + sx) * bpp + c) as usize] as u32;
                            }
                            next[((y * nw + x) * bpp + c) as usize] = ((sum + 2) / 4) as u8;
                        }
                    }
                }
                cur = next;
                (cw, ch) = (nw, nh);
            }
        }
        let tex = self.ctx.device.create_texture_with_data(
            &self.ctx.queue,
            &wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: layers.len() as u32 },
                mip_level_count: levels,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            &data,
        );
        tex.create_view(&wgpu::TextureViewDescriptor {
            dimension: Some(if array { wgpu::TextureViewDimension::D2Array } else { wgpu::TextureViewDimension::D2 }),
            ..Default::default()
        })
    }

    /// Upload a material (textures with mip chains); reuse it across frames and meshes.
    pub fn upload_material(&self, desc: &MaterialDesc) -> Result<GpuMaterial, GpuError> {
        let base_view = desc.base_color_texture.as_ref().map(|t| {
            self.upload_layers(
                "base colour",
                wgpu::TextureFormat::Rgba8UnormSrgb,
                &[t.as_raw()],
                t.width(),
                t.height(),
                4,
                false,
            )
        });
        let mut tile_mm = 1.0f32;
        let mut layer_count = 1u32;
        let maps = match &desc.maps {
            Some(m) => {
                if m.layers.len() != 1 && m.layers.len() != 3 {
                    return Err(GpuError::Operation(format!(
                        "surface maps need 1 or 3 layers, got {}",
                        m.layers.len()
                    )));
                }
                let (w, h) = m.layers[0].albedo.dimensions();
                for l in &m.layers {
                    if l.albedo.dimensions() != (w, h)
                        || l.roughness.dimensions() != (w, h)
                        || l.normal.dimensions() != (w, h)
                    {
                        return Err(GpuError::Operation("every surface map of a set must have the same size".into()));
                    }
                }
                if !(m.mm_per_texel > 0.0) {
                    return Err(GpuError::Operation(format!("mm_per_texel must be positive, got {}", m.mm_per_texel)));
                }
                tile_mm = (m.mm_per_texel * w as f64) as f32;
                layer_count = m.layers.len() as u32;
                // Albedo (sRGB) and roughness (linear alpha) in one texture: one fetch for both.
                let surface: Vec<Vec<u8>> = m
                    .layers
                    .iter()
                    .map(|l| {
                        l.albedo
                            .pixels()
                            .zip(l.roughness.pixels())
                            .flat_map(|(a, r)| [a.0[0], a.0[1], a.0[2], r.0[0]])
                            .collect()
                    })
                    .collect();
                let surface: Vec<&[u8]> = surface.iter().map(|v| v.as_slice()).collect();
                let normal: Vec<&[u8]> = m.layers.iter().map(|l| l.normal.as_raw().as_slice()).collect();
                Some((
                    self.upload_layers("surface maps", wgpu::TextureFormat::Rgba8UnormSrgb, &surface, w, h, 4, true),
                    self.upload_layers("normal maps", wgpu::TextureFormat::Rgba8Unorm, &normal, w, h, 4, true),
                    m.normal_strength,
                ))
            }
            None => None,
        };
        let u = MaterialU {
            base_color: [desc.base_color[0], desc.base_color[1], desc.base_color[2], 1.0],
            params: [desc.metallic, desc.roughness, tile_mm, maps.as_ref().map_or(1.0, |m| m.2)],
            flags: [base_view.is_some() as u32, maps.is_some() as u32, layer_count, 0],
        };
        let buf = self.ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("material"),
            contents: bytemuck::bytes_of(&u),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let (a, n) = match &maps {
            Some((a, n, _)) => (a, n),
            None => (&self.dummy_albedo, &self.dummy_normal),
        };
        let bind_group = self.ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("material"),
            layout: &self.material_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(base_view.as_ref().unwrap_or(&self.dummy_2d)) },
                wgpu::BindGroupEntry { binding: 2, resource: res_view(a) },
                wgpu::BindGroupEntry { binding: 3, resource: res_view(n) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::Sampler(&self.repeat_sampler) },
            ],
        });
        Ok(GpuMaterial { bind_group, kind: base_view.is_some() as usize | (maps.is_some() as usize) << 1 })
    }

    /// Upload a mesh with its own materials. Meshes without normals get crease-angle
    /// (30 degree) normals, so CAD edges stay sharp.
    pub fn upload(&self, mesh: &Mesh) -> Result<GpuMesh, GpuError> {
        let owned;
        let mesh = if mesh.normals.is_some() {
            mesh
        } else {
            let mut m = mesh.clone();
            m.compute_normals(30.0);
            owned = m;
            &owned
        };
        let normals = mesh.normals.as_ref().expect("normals computed");
        let verts: Vec<Vertex> = (0..mesh.positions.len())
            .map(|i| Vertex {
                position: mesh.positions[i].to_array(),
                normal: normals[i].to_array(),
                uv: mesh.uvs.as_ref().map_or([0.0; 2], |u| u[i].to_array()),
            })
            .collect();
        let idx: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
        let d = &self.ctx.device;
        let materials = mesh
            .materials
            .iter()
            .map(|m| self.upload_material(&MaterialDesc::from_mesh_material(m, mesh.uvs.is_some())))
            .collect::<Result<Vec<_>, _>>()?;
        let groups = mesh.groups.iter().map(|g| (g.start * 3..(g.start + g.count) * 3, g.material)).collect();
        let shadow_proxy = Self::shadow_proxy(mesh).map(|(v, i)| {
            let n = i.len() as u32;
            let vb = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("shadow proxy vertices"),
                contents: bytemuck::cast_slice(&v),
                usage: wgpu::BufferUsages::VERTEX,
            });
            let ib = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("shadow proxy indices"),
                contents: bytemuck::cast_slice(&i),
                usage: wgpu::BufferUsages::INDEX,
            });
            (vb, ib, n)
        });
        let (lo, hi) = mesh.bbox();
        let centre = (lo + hi) * 0.5;
        let radius = mesh.positions.iter().map(|p| (p.as_dvec3() - centre).length()).fold(0.0, f64::max);
        Ok(GpuMesh {
            vertices: d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vertices"),
                contents: bytemuck::cast_slice(&verts),
                usage: wgpu::BufferUsages::VERTEX,
            }),
            indices: d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("indices"),
                contents: bytemuck::cast_slice(&idx),
                usage: wgpu::BufferUsages::INDEX,
            }),
            groups,
            materials,
            sphere: (centre, radius),
            bbox: (lo, hi),
            triangles: mesh.triangles.len(),
            closed: mesh.is_closed(),
            shadow_proxy,
        })
    }

    /// A large mesh simplified for the shadow pass (meshoptimizer's edge collapse on the
    /// welded positions, within [`SHADOW_PROXY_ERROR`] of the diameter); `None` when the
    /// mesh is small or does not simplify.
    fn shadow_proxy(mesh: &Mesh) -> Option<(Vec<Vertex>, Vec<u32>)> {
        if mesh.triangles.len() <= SHADOW_PROXY_TRIANGLES {
            return None;
        }
        let (positions, ids) = mesh.weld();
        let indices: Vec<u32> = mesh.triangles.iter().flatten().map(|&i| ids[i as usize]).collect();
        let flat: Vec<f32> = positions.iter().flat_map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
        let adapter = meshopt::VertexDataAdapter::new(bytemuck::cast_slice(&flat), 12, 0).ok()?;
        let error = (mesh.diameter() * SHADOW_PROXY_ERROR) as f32;
        let opts = meshopt::SimplifyOptions::ErrorAbsolute;
        let out = meshopt::simplify(&indices, &adapter, SHADOW_PROXY_TRIANGLES * 3, error, opts, None);
        if out.is_empty() || out.len() * 10 > indices.len() * 9 {
            return None;
        }
        let vertices = positions
            .iter()
            .map(|p| Vertex { position: p.as_vec3().to_array(), normal: [0.0; 3], uv: [0.0; 2] })
            .collect();
        Some((vertices, out))
    }

    /// The view a camera is drawn in: supersampled 2x2 (or `supersample` for a distorting
    /// camera) when anti-aliasing is asked for.
    fn plan_view(&self, camera: &Camera, opts: &RenderOptions) -> Result<UndistortedView, GpuError> {
        let s = match (camera.distortion.is_identity(), opts.msaa == 4) {
            (true, true) => 2.0,
            (true, false) => 1.0,
            (false, true) => opts.supersample.max(2.0),
            (false, false) => opts.supersample,
        };
        let max_dim = self.ctx.device.limits().max_texture_dimension_2d;
        if camera.width.max(camera.height) > max_dim {
            return Err(GpuError::Invalid(format!(
                "the camera's {}x{} image exceeds this device's 2D texture limit of {max_dim} px",
                camera.width, camera.height
            )));
        }
        UndistortedView::plan(camera, s, max_dim)
            .map_err(|e| GpuError::Invalid(format!("the camera's undistorted view: {e}")))
    }

    fn ensure_targets(&mut self, camera: &Camera, opts: &RenderOptions) -> Result<(), GpuError> {
        let key =
            (opts.msaa, opts.sample_shading, if camera.distortion.is_identity() { 0.0 } else { opts.supersample });
        if self.targets.as_ref().is_some_and(|t| t.camera == *camera && t.key == key) {
            return Ok(());
        }
        let view = self.plan_view(camera, opts)?;
        let d = &self.ctx.device;
        let (vw, vh) = (view.camera.width, view.camera.height);
        let (ow, oh) = (camera.width, camera.height);
        let tex = |label, format, w, h, usage| {
            d.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        use wgpu::TextureUsages as U;
        let rt = U::RENDER_ATTACHMENT | U::TEXTURE_BINDING;
        let v = |t: wgpu::Texture| t.create_view(&Default::default());
        // MSAA shades at half rate: one shading pixel per 2 x 2 block of the view.
        let half_rate = opts.msaa == 4 && !opts.sample_shading && view.supersample >= 1.5;
        let (rw, rh) = if half_rate { (vw.div_ceil(2), vh.div_ceil(2)) } else { (vw, vh) };
        let hdr_view = v(tex("radiance", HDR_FORMAT, rw, rh, rt));
        let zbuf_view = v(tex("zbuf", ZBUF_FORMAT, vw, vh, U::RENDER_ATTACHMENT));
        let dis_view = v(tex("g-buffer: depth, slot and normal", DIS_FORMAT, vw, vh, rt));
        let uvs_view = v(tex("uvs", UV_FORMAT, vw, vh, rt));
        let inst_view = v(tex("instance ids", DIS_FORMAT, vw, vh, rt));
        // The lens table, computed once per camera through Camera::undistort.
        let table = view.remap_table(camera);
        let lut: Vec<f32> = table
            .iter()
            .flat_map(|p| match p {
                Some(q) => [q.x as f32, q.y as f32],
                None => [-1.0e9, -1.0e9],
            })
            .collect();
        // A storage buffer (row-major, one vec2 per output pixel): llvmpipe reads it faster
        // than the same data as an Rg32Float texture.
        let lut_buf = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("lens table"),
            contents: bytemuck::cast_slice(&lut),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let post_target = v(tex("post target", POST_TARGET_FORMAT, ow, oh, U::RENDER_ATTACHMENT));
        let post_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("post"),
            size: std::mem::size_of::<PostU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let n = ow as u64 * oh as u64;
        let out = [8, 4, 4, 16, 4].map(|bpp| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("post output"),
                size: n * bpp,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        });
        // Optical blur in output pixels: resampled radiance -> (along x) -> (along y, in post).
        let out_radiance = [0, 1].map(|_| v(tex("output radiance", HDR_FORMAT, ow, oh, rt)));
        let post_group = |ids: &wgpu::TextureView, hdr: &wgpu::TextureView, ids_out: &wgpu::Buffer| {
            let e = |binding, resource| wgpu::BindGroupEntry { binding, resource };
            d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("post"),
                layout: &self.post_bgl,
                entries: &[
                    e(0, post_buf.as_entire_binding()),
                    e(1, lut_buf.as_entire_binding()),
                    e(2, res_view(hdr)),
                    e(3, res_view(&out_radiance[1])),
                    e(4, res_view(ids)),
                    e(5, wgpu::BindingResource::Sampler(&self.linear_sampler)),
                    e(8, out[0].as_entire_binding()),
                    e(9, out[1].as_entire_binding()),
                    e(10, ids_out.as_entire_binding()),
                    e(11, out[3].as_entire_binding()),
                ],
            })
        };
        let dof_view = v(tex("defocused", HDR_FORMAT, rw, rh, rt));
        let dof_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("defocus"),
            layout: &self.dof_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.dof_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(&hdr_view) },
            ],
        });
        let blur_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("blur"),
            layout: &self.blur_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.blur_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(&out_radiance[0]) },
            ],
        });
        let post_bg = post_group(&dis_view, &hdr_view, &out[2]);
        let post_dof_bg = post_group(&dis_view, &dof_view, &out[2]);
        let post_inst_bg = post_group(&inst_view, &hdr_view, &out[4]);
        let shade_bg = self.shade_group(&dis_view, &uvs_view);
        let half = half_rate.then(|| {
            let shade_view = v(tex("shading samples", SHADING_SAMPLES_FORMAT, rw, rh, rt));
            let class_view = v(tex("material codes", CLASS_FORMAT, rw, rh, U::RENDER_ATTACHMENT));
            let resolve_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("resolve"),
                layout: &self.resolve_bgl,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: res_view(&dis_view) },
                    wgpu::BindGroupEntry { binding: 1, resource: res_view(&shade_view) },
                    wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::Sampler(&self.gather_sampler) },
                ],
            });
            HalfRate { shade_view, class_view, resolve_bg }
        });
        self.targets = Some(Targets {
            camera: *camera,
            key,
            view,
            hdr_view,
            half,
            zbuf_view,
            dis_view,
            uvs_view,
            inst_view,
            out,
            post_buf,
            shade_bg,
            post_target,
            post_bg,
            post_dof_bg,
            dof_view,
            dof_bg,
            post_inst_bg,
            out_radiance,
            blur_bg,
        });
        Ok(())
    }

    fn set_background(&mut self, img: &Arc<image::RgbaImage>) {
        if self.background.as_ref().is_some_and(|(i, _)| Arc::ptr_eq(i, img)) {
            return;
        }
        let view = self.upload_layers(
            "background",
            wgpu::TextureFormat::Rgba8UnormSrgb,
            &[img.as_raw()],
            img.width(),
            img.height(),
            4,
            false,
        );
        let bg = self.ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("background"),
            layout: &self.bg_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&view) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&self.linear_sampler) },
            ],
        });
        self.background = Some((img.clone(), bg));
    }

    /// The projection from the camera frame into light 0's shadow map, and the depth bias.
    fn shadow_projection(&self, scene: &Scene) -> Option<(DMat4, f32)> {
        let mut centre = DVec3::ZERO;
        let mut spheres = Vec::new();
        for o in &scene.objects {
            let c = (scene.cam_from_world * o.world_from_model).transform_point(o.mesh.sphere.0);
            spheres.push((c, o.mesh.sphere.1));
            centre += c;
        }
        if spheres.is_empty() {
            return None;
        }
        centre /= spheres.len() as f64;
        let radius = spheres.iter().map(|(c, r)| (*c - centre).length() + r).fold(0.0, f64::max).max(1e-3);
        let eye = match scene.lights.first()? {
            Light::Point { position, .. } | Light::Spot { position, .. } => {
                scene.cam_from_world.transform_point(*position)
            }
            Light::Directional { direction, .. } => {
                centre - scene.cam_from_world.transform_vector(*direction).normalize() * radius * 20.0
            }
        };
        let to = centre - eye;
        let dist = to.length();
        if dist <= radius * 1.01 {
            return None; // the light sits inside the scene: no single frustum covers it
        }
        let z = to / dist;
        let hint = if z.y.abs() < 0.9 { DVec3::Y } else { DVec3::X };
        let x = hint.cross(z).normalize();
        let y = z.cross(x);
        let cam_from_light = Isometry3::new(DQuat::from_mat3(&DMat3::from_cols(x, y, z)), eye);
        let half = (radius / dist).asin() * 1.05;
        let size = self.shadow.size as f64;
        let f = 0.5 * size / half.tan();
        let light_cam =
            Camera::pinhole(self.shadow.size, self.shadow.size, f, f, size / 2.0 - 0.5, size / 2.0 - 0.5).ok()?;
        let (near, far) = ((dist - radius * 1.1).max(0.1), dist + radius * 1.1);
        let m = clip_from_cam(&light_cam, near, far) * cam_from_light.inverse().to_mat4();
        // Bias of about one shadow-map texel in depth at the scene centre, in NDC units.
        let texel_mm = dist / f;
        let a = far / (far - near);
        let bias = (a * near / (dist * dist) * texel_mm * 1.5) as f32;
        Some((m, bias))
    }

    /// Profiling: submit and wait for each stage of the following frames on its own and
    /// record its wall time ([`Renderer::last_pass_ms`]). Frames stay identical but lose
    /// all overlap, so leave it off outside profiling.
    pub fn set_pass_timing(&mut self, on: bool) {
        self.pass_timing = on;
    }

    /// With pass timing on, the stages of the last submitted frame and their wall times, ms:
    /// prepare (uniforms and recording), shadow, background, g-buffer, shade, defocus,
    /// blur, post, copies (with the instance masks).
    pub fn last_pass_ms(&self) -> &[(&'static str, f64)] {
        &self.last_pass_ms
    }

    /// Draw a frame and read every output back.
    pub fn render(&mut self, scene: &Scene, opts: &RenderOptions) -> Result<Frame, GpuError> {
        let ticket = self.submit(scene, opts)?;
        self.collect(ticket)
    }

    /// Record and submit every pass of a frame, and start its readback. The GPU works on it
    /// while the caller prepares (or submits) the next frame; [`Renderer::collect`] waits
    /// for it and returns the outputs. Frames are executed in submission order.
    pub fn submit(&mut self, scene: &Scene, opts: &RenderOptions) -> Result<FrameTicket, GpuError> {
        opts.validate().map_err(GpuError::Invalid)?;
        scene.validate().map_err(GpuError::Invalid)?;
        self.ensure_targets(&scene.camera, opts)?;
        if opts.shadows && self.shadow.size != opts.shadow_map_size {
            self.shadow = Self::make_shadow(&self.ctx.device, opts.shadow_map_size);
            self.frame_bg = Self::frame_bind_group(
                &self.ctx.device,
                &self.frame_bgl,
                &self.frame_buf,
                &self.shadow.view,
                &self.shadow_sampler,
            );
        }
        if let Background::Image(img) = &scene.background {
            self.set_background(img);
        }
        let shadow = if opts.shadows { self.shadow_projection(scene) } else { None };

        // The draw table: one slot per (object, group), and the frame's distinct materials.
        let mut materials: Vec<&GpuMaterial> = Vec::new();
        let mut draws: Vec<DrawU> = Vec::new();
        for o in &scene.objects {
            let cam_from_model = (scene.cam_from_world * o.world_from_model).to_mat4().as_mat4();
            for (_, mat) in &o.mesh.groups {
                let m = o.material.unwrap_or(&o.mesh.materials[*mat]);
                let index = match materials.iter().position(|x| std::ptr::eq(*x, m)) {
                    Some(i) => i,
                    None => {
                        materials.push(m);
                        materials.len() - 1
                    }
                };
                let c = cam_from_model.to_cols_array_2d();
                draws.push(DrawU {
                    rotation: [c[0], c[1], c[2]],
                    translation: c[3],
                    material: [index as u32, o.id, 0, 0],
                });
            }
        }
        let t = self.targets.as_ref().expect("targets");
        let half_rate = t.half.is_some();
        let supersampled = t.view.supersample >= 1.5;
        let table = !scene.camera.distortion.is_identity();
        let post_key = PostKey {
            table,
            resolved: half_rate,
            tent: supersampled && !half_rate,
            noise: opts.sensor.noise,
            grey: opts.sensor.grey,
            srgb: opts.sensor.srgb,
            wide: opts.sensor.bit_depth > 8,
            normals: opts.normals,
            blurred: opts.sensor.blur_sigma > 0.0,
        };
        let post_main = self.post_pipeline("fs_post", post_key);
        let resample = self.post_pipeline(
            "fs_resample",
            PostKey { table, resolved: half_rate, tent: post_key.tent, ..PostKey::default() },
        );
        let post_ids = self.post_pipeline("fs_ids", PostKey { table, ..PostKey::default() });
        let uvs = materials.iter().any(|m| m.kind & 1 == 1);
        let shade: Vec<usize> =
            materials.iter().map(|m| self.shade_pipeline(m.kind, opts.shadows, supersampled, half_rate)).collect();
        let d = &self.ctx.device;
        if draws.len() > MAX_DRAWS {
            return Err(GpuError::Operation(format!(
                "{} draws (objects times their material groups) in one frame; at most {MAX_DRAWS}",
                draws.len()
            )));
        }
        if draws.len() > self.draws_capacity {
            self.draws_capacity = draws.len().next_power_of_two();
            self.draws_buf = Self::draws_buffer(d, self.draws_capacity);
            let t = self.targets.as_ref().expect("targets");
            let bg = self.shade_group(&t.dis_view, &t.uvs_view);
            self.targets.as_mut().expect("targets").shade_bg = bg;
            self.post_draws_bg = Self::draws_group(d, &self.post_draws_bgl, &self.draws_buf);
        }
        if materials.len() > MAX_MATERIALS {
            return Err(GpuError::Operation(format!(
                "{} materials in one frame; at most {MAX_MATERIALS}",
                materials.len()
            )));
        }
        let n = scene.objects.len();
        if n > self.object_capacity {
            self.object_capacity = n.next_power_of_two();
            (self.object_buf, self.object_bg) =
                Self::object_buffer(d, &self.object_bgl, self.object_stride, self.object_capacity);
        }

        // Uniforms.
        let t = self.targets.as_ref().expect("targets");
        let view_cam = t.view.camera;
        let q = &self.ctx.queue;
        let mut fu = FrameU {
            clip_from_cam: clip_from_cam(&view_cam, NEAR_MM, FAR_MM).as_mat4().to_cols_array_2d(),
            light_clip_from_cam: shadow.map_or(DMat4::IDENTITY, |s| s.0).as_mat4().to_cols_array_2d(),
            ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
            counts: [scene.lights.len() as u32, shadow.is_some() as u32, 0, 0],
            shadow: [shadow.map_or(0.0, |s| s.1), 1.0 / self.shadow.size as f32, 0.0, 0.0],
            lights: [LightU::zeroed(); MAX_LIGHTS],
        };
        // Light 0 first (it casts the shadow), then the others by kind: points, spots,
        // directional lights (the shader has one loop per kind).
        let kind = |l: &Light| match l {
            Light::Point { .. } => 0,
            Light::Spot { .. } => 1,
            Light::Directional { .. } => 2,
        };
        let mut order: Vec<&Light> = scene.lights.iter().skip(1).collect();
        order.sort_by_key(|l| kind(l));
        let first = scene.lights.first();
        for (dst, l) in fu.lights.iter_mut().zip(first.into_iter().chain(order.iter().copied())) {
            *dst = Self::light_uniform(&scene.cam_from_world, l);
        }
        let points = order.iter().filter(|l| kind(l) == 0).count() as u32;
        let spots = order.iter().filter(|l| kind(l) == 1).count() as u32;
        fu.counts[2] = 1 + points;
        fu.counts[3] = 1 + points + spots;
        q.write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&fu));
        let s = &opts.sensor;
        // A pinhole's view is aligned (output u is view k u + k, or u itself): no table.
        let pinhole_offset = if t.view.supersample > 1.0 { t.view.supersample as f32 } else { 0.0 };
        // The optical blur's sampled Gaussian (blur.wgsl along x, the post pass along y).
        let blur_kernel = if s.blur_sigma > 0.0 {
            let k = discrete_gaussian_parameter(s.blur_sigma);
            [k, blur_radius(k as f64) as f32, 0.0, 0.0]
        } else {
            [0.0; 4]
        };
        let pu = PostU {
            sizes: [scene.camera.width, scene.camera.height, view_cam.width, view_cam.height],
            intr: [view_cam.fx as f32, view_cam.fy as f32, view_cam.cx as f32, view_cam.cy as f32],
            sensor: [s.exposure, s.gain, s.full_well, s.read_noise],
            sensor2: [s.vignetting, s.noise as u32 as f32, t.view.supersample as f32, pinhole_offset],
            flags: [s.seed, s.grey as u32, s.max_dn(), s.srgb as u32],
            flags2: [opts.normals as u32, !scene.camera.distortion.is_identity() as u32, 0, 0],
            blur: blur_kernel,
        };
        q.write_buffer(&t.post_buf, 0, bytemuck::bytes_of(&pu));
        let blur = s.blur_sigma > 0.0;
        let defocus = s.f_number > 0.0;
        if defocus {
            // Circle of confusion (diameter, sensor plane) of depth z: A f / (S - f) |z - S| / z
            // with aperture A = f / N; in view pixels, halved for the radius.
            let f_mm = (scene.camera.fx * s.pixel_pitch_um as f64 * 1e-3) as f32;
            if s.focus_mm <= f_mm * 1.01 {
                return Err(GpuError::Operation(format!(
                    "sensor.focus_mm {} must be beyond the focal length ({f_mm:.2} mm = fx times the pixel pitch)",
                    s.focus_mm
                )));
            }
            // The defocus runs on the radiance: the view, or its 2 x 2 blocks at half rate.
            let px_per_output = (t.view.supersample / if half_rate { 2.0 } else { 1.0 }) as f32;
            let k = 0.5 * f_mm * f_mm / (s.f_number * (s.focus_mm - f_mm)) / (s.pixel_pitch_um * 1e-3) * px_per_output;
            let max_r = 16.0 * px_per_output;
            q.write_buffer(&self.dof_buf, 0, bytemuck::bytes_of(&[k, s.focus_mm, max_r, 0.0]));
        }
        if blur {
            // Applied to the radiance resampled into output pixels (cheaper than in the
            // supersampled view; the resampling tent is narrow next to any blur worth asking).
            q.write_buffer(&self.blur_buf, 0, bytemuck::bytes_of(&blur_kernel));
        }
        let mut staging = vec![0u8; self.object_stride as usize * n];
        for (i, o) in scene.objects.iter().enumerate() {
            let cam_from_model = scene.cam_from_world * o.world_from_model;
            let u =
                ObjectU { cam_from_model: cam_from_model.to_mat4().as_mat4().to_cols_array_2d(), id: [o.id, 0, 0, 0] };
            let at = i * self.object_stride as usize;
            staging[at..at + std::mem::size_of::<ObjectU>()].copy_from_slice(bytemuck::bytes_of(&u));
        }
        if n > 0 {
            q.write_buffer(&self.object_buf, 0, &staging);
            q.write_buffer(&self.draws_buf, 0, bytemuck::cast_slice(&draws));
        }
        let intr = [view_cam.fx as f32, view_cam.fy as f32, view_cam.cx as f32, view_cam.cy as f32];
        q.write_buffer(
            &self.pass_buf,
            0,
            bytemuck::bytes_of(&PassU { intr, sizes: [view_cam.width, view_cam.height, 1 + half_rate as u32, 0] }),
        );

        // Draw the objects with `pipelines` ([double-sided, culled]); `only`: one object.
        // Each group is instance `slot` (1 + its index in the draw table), with the stencil
        // reference 1 + its material.
        let draw_objects = |pass: &mut wgpu::RenderPass, only: Option<usize>, pipelines: &[wgpu::RenderPipeline; 2]| {
            let mut slot = 1u32;
            for (i, o) in scene.objects.iter().enumerate() {
                let groups = o.mesh.groups.len() as u32;
                if only.is_some_and(|k| k != i) {
                    slot += groups;
                    continue;
                }
                pass.set_pipeline(&pipelines[o.mesh.closed as usize]);
                pass.set_bind_group(1, &self.object_bg, &[(i as u64 * self.object_stride) as u32]);
                pass.set_vertex_buffer(0, o.mesh.vertices.slice(..));
                pass.set_index_buffer(o.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                for (range, _) in &o.mesh.groups {
                    pass.set_stencil_reference(draws[slot as usize - 1].material[0] + 1);
                    pass.draw_indexed(range.clone(), 0, slot..slot + 1);
                    slot += 1;
                }
            }
        };
        let mut enc = d.create_command_encoder(&Default::default());
        let mut timer = PassTimer::new(self.pass_timing);
        timer.mark("prepare", &mut enc, &self.ctx)?;
        if shadow.is_some() {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("shadow"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.shadow.view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_bind_group(0, &self.frame_bg_shadow, &[]);
            for (i, o) in scene.objects.iter().enumerate() {
                pass.set_pipeline(&self.shadow_pipeline[o.mesh.closed as usize]);
                pass.set_bind_group(1, &self.object_bg, &[(i as u64 * self.object_stride) as u32]);
                match &o.mesh.shadow_proxy {
                    Some((v, idx, n)) => {
                        pass.set_vertex_buffer(0, v.slice(..));
                        pass.set_index_buffer(idx.slice(..), wgpu::IndexFormat::Uint32);
                        pass.draw_indexed(0..*n, 0, 0..1);
                    }
                    None => {
                        pass.set_vertex_buffer(0, o.mesh.vertices.slice(..));
                        pass.set_index_buffer(o.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                        pass.draw_indexed(0..o.mesh.triangles as u32 * 3, 0, 0..1);
                    }
                }
            }
        }
        timer.mark("shadow", &mut enc, &self.ctx)?;
        // At half rate the classify pass writes the background.
        if t.half.is_none() {
            let bg_color = match &scene.background {
                // Alpha 0: no surface (the radiance's alpha is camera depth, for the defocus).
                Background::Color(c) => wgpu::Color { r: c[0] as f64, g: c[1] as f64, b: c[2] as f64, a: 0.0 },
                Background::Image(_) => wgpu::Color::TRANSPARENT,
            };
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("background"),
                color_attachments: &[color_att(&t.hdr_view, bg_color)],
                ..Default::default()
            });
            if let (Background::Image(_), Some((_, bg))) = (&scene.background, &self.background) {
                pass.set_pipeline(&self.bg_pipeline);
                pass.set_bind_group(0, bg, &[]);
                pass.draw(0..3, 0..1);
            }
        }
        timer.mark("background", &mut enc, &self.ctx)?;
        {
            // Depth, ids and slots are cleared (0: nothing); the normals and UVs are only
            // read where an object is, so they keep whatever they held (no clearing cost).
            let zero = wgpu::Color::TRANSPARENT;
            let keep = |view| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    resolve_target: None,
                    depth_slice: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Store },
                })
            };
            let atts = [color_att(&t.dis_view, zero), keep(&t.uvs_view)];
            let atts = if uvs { &atts[..] } else { &atts[..1] };
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("g-buffer"),
                color_attachments: atts,
                depth_stencil_attachment: depth_att(&t.zbuf_view, true),
                ..Default::default()
            });
            pass.set_bind_group(0, &self.frame_bg, &[]);
            draw_objects(&mut pass, None, &self.gbuffer_pipeline[uvs as usize]);
        }
        timer.mark("g-buffer", &mut enc, &self.ctx)?;
        let load = wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Store };
        let keep =
            |view| Some(wgpu::RenderPassColorAttachment { view, resolve_target: None, depth_slice: None, ops: load });
        // Half rate: the classify pass writes the background and the material codes of the
        // shading samples, which the material passes then test with Equal. With a colour
        // background the block passes (classify, shade, resolve) run only over the blocks
        // the objects can reach (`blocks`, `None`: none); the rest of the view keeps the
        // background the targets are cleared to. An image background is written by the
        // classify pass, over the whole view.
        let bg_half = match &scene.background {
            Background::Color(c) => Some(c.map(half::f16::from_f32)),
            Background::Image(_) => None,
        };
        let blocks = match (&t.half, bg_half) {
            (Some(_), Some(_)) => {
                let objects = scene
                    .objects
                    .iter()
                    .map(|o| (scene.cam_from_world * o.world_from_model, o.mesh.bbox, o.mesh.sphere));
                Some(object_blocks(&view_cam, objects)).filter(|b| b[2] > 0 && b[3] > 0)
            }
            (Some(_), None) => Some([0, 0, view_cam.width.div_ceil(2), view_cam.height.div_ceil(2)]),
            (None, _) => None,
        };
        if let Some(h) = &t.half {
            // A colour background, packed as shade.wgsl's `pack_shading` (depth 0, slot 0).
            // Blue is rounded to f16 too, so that the resolve's output of a background block
            // equals the resolve target's clear value outside `blocks` (below).
            let clear = match bg_half {
                Some(c) => {
                    let rg = c[0].to_bits() as u32 | (c[1].to_bits() as u32) << 16;
                    wgpu::Color { r: rg as f64, g: c[2].to_f32().to_bits() as f64, b: 0.0, a: 0.0 }
                }
                None => wgpu::Color::TRANSPARENT,
            };
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("classify"),
                color_attachments: &[color_att(&h.shade_view, clear)],
                depth_stencil_attachment: code_att(h, wgpu::LoadOp::Clear(1.0)),
                ..Default::default()
            });
            let image = match (&scene.background, &self.background) {
                (Background::Image(_), Some((_, bg))) => Some(bg),
                _ => None,
            };
            pass.set_pipeline(&self.classify_pipeline[image.is_some() as usize]);
            pass.set_bind_group(0, &self.frame_bg, &[]);
            pass.set_bind_group(1, &t.shade_bg, &[]);
            pass.set_bind_group(2, image.unwrap_or(&self.no_background), &[]);
            if let Some([x, y, w, h]) = blocks {
                pass.set_scissor_rect(x, y, w, h);
                pass.draw(0..3, 0..1);
            }
            drop(pass);
            timer.mark("classify", &mut enc, &self.ctx)?;
        }
        if !materials.is_empty() {
            // One pass per material: at half rate over the blocks with its code, at full rate
            // over every sample kept to it by the stencil (1 + the material).
            let (target, depth) = match &t.half {
                Some(h) => (&h.shade_view, code_att(h, wgpu::LoadOp::Load)),
                None => (
                    &t.hdr_view,
                    Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &t.zbuf_view,
                        depth_ops: None,
                        stencil_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Discard }),
                    }),
                ),
            };
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("shade"),
                color_attachments: &[keep(target)],
                depth_stencil_attachment: depth,
                ..Default::default()
            });
            pass.set_bind_group(0, &self.frame_bg, &[]);
            pass.set_bind_group(1, &t.shade_bg, &[]);
            if let Some([x, y, w, h]) = blocks {
                pass.set_scissor_rect(x, y, w, h);
            }
            let materials = if t.half.is_some() && blocks.is_none() { &[][..] } else { &materials[..] };
            for (k, m) in materials.iter().enumerate() {
                pass.set_pipeline(&self.shade_pipelines[shade[k]].1);
                pass.set_bind_group(2, &m.bind_group, &[]);
                // The stencil reference (full rate), or the instance that vs_material turns
                // into the material's depth code (half rate).
                let k = k as u32;
                pass.set_stencil_reference(k + 1);
                pass.draw(0..3, k..k + 1);
            }
        }
        timer.mark("shade", &mut enc, &self.ctx)?;
        if let Some(h) = &t.half {
            // Background blocks resolve to the background (alpha 0: no surface), which is
            // what the target holds outside `blocks`.
            let clear = bg_half.map_or(wgpu::Color::TRANSPARENT, |c| wgpu::Color {
                r: c[0].to_f64(),
                g: c[1].to_f64(),
                b: c[2].to_f64(),
                a: 0.0,
            });
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("resolve"),
                color_attachments: &[color_att(&t.hdr_view, clear)],
                ..Default::default()
            });
            if let Some([x, y, bw, bh]) = blocks {
                pass.set_pipeline(&self.resolve_pipeline);
                pass.set_bind_group(0, &h.resolve_bg, &[]);
                pass.set_scissor_rect(x, y, bw, bh);
                pass.draw(0..3, 0..1);
            }
        }
        timer.mark("resolve", &mut enc, &self.ctx)?;
        if defocus {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("defocus"),
                color_attachments: &[color_att(&t.dof_view, wgpu::Color::TRANSPARENT)],
                ..Default::default()
            });
            pass.set_pipeline(&self.dof_pipeline);
            pass.set_bind_group(0, &t.dof_bg, &[]);
            pass.draw(0..3, 0..1);
        }
        let (w, h) = (scene.camera.width, scene.camera.height);
        timer.mark("defocus", &mut enc, &self.ctx)?;
        let radiance = if defocus { &t.post_dof_bg } else { &t.post_bg };
        if blur {
            {
                let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("resample"),
                    color_attachments: &[color_att(&t.out_radiance[0], wgpu::Color::TRANSPARENT)],
                    ..Default::default()
                });
                pass.set_pipeline(&self.post_pipelines[resample].1);
                pass.set_bind_group(0, radiance, &[]);
                pass.set_bind_group(1, &self.post_draws_bg, &[]);
                pass.draw(0..3, 0..1);
            }
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("blur"),
                color_attachments: &[color_att(&t.out_radiance[1], wgpu::Color::TRANSPARENT)],
                ..Default::default()
            });
            pass.set_pipeline(&self.blur_pipeline);
            pass.set_bind_group(0, &t.blur_bg, &[]);
            pass.draw(0..3, 0..1);
        }
        let post_pass = |enc: &mut wgpu::CommandEncoder, pipeline: &wgpu::RenderPipeline, bg: &wgpu::BindGroup| {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("post"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &t.post_target,
                    resolve_target: None,
                    depth_slice: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Discard },
                })],
                ..Default::default()
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, bg, &[]);
            pass.set_bind_group(1, &self.post_draws_bg, &[]);
            pass.draw(0..3, 0..1);
        };
        timer.mark("blur", &mut enc, &self.ctx)?;
        post_pass(&mut enc, &self.post_pipelines[post_main].1, radiance);
        timer.mark("post", &mut enc, &self.ctx)?;
        let instance_ids: Vec<u32> =
            if opts.instance_masks { scene.objects.iter().map(|o| o.id).collect() } else { Vec::new() };
        let layout = StagingLayout::new(w, h, s.bit_depth, opts.normals, instance_ids.len());
        let staging = match self.staging_pool.iter().position(|b| b.size() == layout.size) {
            Some(i) => self.staging_pool.swap_remove(i),
            None => d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("frame staging"),
                size: layout.size,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            }),
        };
        for (buf, (at, len)) in t.out.iter().zip([layout.color, layout.depth, layout.ids, layout.normals]) {
            if len > 0 {
                enc.copy_buffer_to_buffer(buf, 0, &staging, at, len);
            }
        }
        // Full silhouettes, one object at a time.
        let plane = w as u64 * h as u64 * 4;
        for k in 0..instance_ids.len() {
            {
                let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("instance"),
                    color_attachments: &[color_att(&t.inst_view, wgpu::Color::TRANSPARENT)],
                    depth_stencil_attachment: depth_att(&t.zbuf_view, false),
                    ..Default::default()
                });
                pass.set_bind_group(0, &self.frame_bg, &[]);
                draw_objects(&mut pass, Some(k), &self.id_pipeline);
            }
            post_pass(&mut enc, &self.post_pipelines[post_ids].1, &t.post_inst_bg);
            enc.copy_buffer_to_buffer(&t.out[4], 0, &staging, layout.instances + k as u64 * plane, plane);
        }
        let submission = self.ctx.queue.submit([enc.finish()]);
        if timer.on {
            self.ctx.wait()?;
            timer.marks.push(("copies", timer.t0.elapsed().as_secs_f64() * 1e3 - timer.last));
            self.last_pass_ms = timer.marks;
        }
        let (tx, rx) = std::sync::mpsc::channel();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        Ok(FrameTicket {
            owner: self.id,
            staging,
            submission,
            mapped: rx,
            width: w,
            height: h,
            grey: s.grey,
            bit_depth: s.bit_depth,
            instance_ids,
            layout,
        })
    }

    /// Wait for a frame this renderer submitted and return its outputs.
    pub fn collect(&mut self, ticket: FrameTicket) -> Result<Frame, GpuError> {
        let op = |e: String| GpuError::Operation(e);
        if ticket.owner != self.id {
            return Err(op("collect: the frame was submitted by another renderer".into()));
        }
        self.ctx
            .device
            .poll(wgpu::PollType::Wait { submission_index: Some(ticket.submission.clone()), timeout: None })
            .map_err(|e| op(e.to_string()))?;
        ticket.mapped.recv().map_err(|e| op(e.to_string()))?.map_err(|e| op(e.to_string()))?;
        let (w, h) = (ticket.width, ticket.height);
        let n = w as usize * h as usize;
        let layout = &ticket.layout;
        let frame = {
            let data = ticket.staging.slice(..).get_mapped_range().map_err(|e| op(e.to_string()))?;
            let section = |(at, len): (u64, u64)| &data[at as usize..(at + len) as usize];
            let words = section(layout.color);
            let color = match (ticket.grey, ticket.bit_depth) {
                (false, 8) => image::DynamicImage::ImageRgb8(
                    image::RgbImage::from_raw(w, h, words.chunks_exact(4).flat_map(|c| [c[0], c[1], c[2]]).collect())
                        .expect("size"),
                ),
                (true, 8) => image::DynamicImage::ImageLuma8(
                    image::GrayImage::from_raw(w, h, words.chunks_exact(4).map(|c| c[0]).collect()).expect("size"),
                ),
                (grey, _) => {
                    let dn: Vec<u16> = words.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
                    if grey {
                        image::DynamicImage::ImageLuma16(
                            image::ImageBuffer::from_raw(w, h, dn.chunks_exact(4).map(|c| c[0]).collect())
                                .expect("size"),
                        )
                    } else {
                        image::DynamicImage::ImageRgb16(
                            image::ImageBuffer::from_raw(
                                w,
                                h,
                                dn.chunks_exact(4).flat_map(|c| [c[0], c[1], c[2]]).collect(),
                            )
                            .expect("size"),
                        )
                    }
                }
            };
            let depth_mm: Vec<f32> = bytemuck::pod_collect_to_vec(section(layout.depth));
            let ids: Vec<u32> = bytemuck::pod_collect_to_vec(section(layout.ids));
            let normals = (layout.normals.1 > 0).then(|| {
                let f: Vec<f32> = bytemuck::pod_collect_to_vec(section(layout.normals));
                f.chunks_exact(4).map(|c| [c[0], c[1], c[2]]).collect()
            });
            let instance_masks = ticket
                .instance_ids
                .iter()
                .enumerate()
                .map(|(k, &id)| {
                    let at = layout.instances + (k * n * 4) as u64;
                    let v: Vec<u32> = bytemuck::pod_collect_to_vec(section((at, n as u64 * 4)));
                    (id, v.iter().map(|&x| x == id).collect())
                })
                .collect();
            Frame { width: w, height: h, color, depth_mm, ids, instance_masks, normals }
        };
        ticket.staging.unmap();
        // Keep a few staging buffers for the next frames.
        if self.staging_pool.len() < 4 {
            self.staging_pool.push(ticket.staging);
        }
        Ok(frame)
    }

    fn light_uniform(cam_from_world: &Isometry3, l: &Light) -> LightU {
        let cw = cam_from_world;
        let f4 = |v: DVec3, w: f32| {
            let v = v.as_vec3();
            [v.x, v.y, v.z, w]
        };
        match *l {
            Light::Point { position, intensity } => LightU {
                position: f4(cw.transform_point(position), 1.0),
                color: [intensity[0], intensity[1], intensity[2], 0.0],
                spot: [0.0, 0.0, 0.0, -2.0],
                spot2: [0.0; 4],
            },
            Light::Spot { position, direction, inner_deg, outer_deg, intensity } => LightU {
                position: f4(cw.transform_point(position), 1.0),
                color: [intensity[0], intensity[1], intensity[2], 0.0],
                spot: f4(cw.transform_vector(direction).normalize(), outer_deg.to_radians().cos() as f32),
                spot2: [inner_deg.to_radians().cos() as f32, 0.0, 0.0, 0.0],
            },
            Light::Directional { direction, irradiance } => LightU {
                position: f4(-cw.transform_vector(direction).normalize(), 0.0),
                color: [irradiance[0], irradiance[1], irradiance[2], 0.0],
                spot: [0.0, 0.0, 0.0, -2.0],
                spot2: [0.0; 4],
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::EulerAngles;
    use glam::DVec4;

    #[test]
    fn the_sampled_blur_kernel_has_the_asked_variance() {
        for sigma in [0.2f32, 0.4, 0.7, 1.0, 4.0, 16.0] {
            let s = discrete_gaussian_parameter(sigma) as f64;
            let r = blur_radius(s);
            let w: Vec<f64> = (-r..=r).map(|k| (-0.5 * (k * k) as f64 / (s * s)).exp()).collect();
            let var = (-r..=r).zip(&w).map(|(k, g)| g * (k * k) as f64).sum::<f64>() / w.iter().sum::<f64>();
            let want = (sigma * sigma) as f64;
            assert!((var - want).abs() < 1e-4 * want, "sigma {sigma}: s {s}, variance {var}");
            assert!(s >= sigma as f64 - 1e-6, "sigma {sigma}: s {s}");
        }
    }

    /// Every vertex of a box falls inside the object rectangle (with its one-block margin),
    /// at poses that put the box partly outside the view, close to the camera and turned; a
    /// fronto-parallel box gets the tight rectangle; a box behind the near plane the whole view.
    #[test]
    fn the_object_rectangle_holds_every_vertex() {
        let view = Camera::pinhole(1000, 800, 900.0, 950.0, 520.3, 390.8).unwrap();
        let (a, b) = (DVec3::new(-30.0, -20.0, -10.0), DVec3::new(30.0, 20.0, 10.0));
        let sphere = (DVec3::ZERO, b.length());
        let corners: Vec<DVec3> =
            (0..8).map(|k| DVec3::new([a.x, b.x][k & 1], [a.y, b.y][(k >> 1) & 1], [a.z, b.z][k >> 2])).collect();
        let blocks_of = |p: DVec3| {
            let q = view.project(p).unwrap();
            ((q.x + 0.5) / 2.0, (q.y + 0.5) / 2.0)
        };
        let poses = [
            Isometry3::from_translation(DVec3::new(0.0, 0.0, 300.0)),
            Isometry3::new(EulerAngles::from_degrees(30.0, -50.0, 70.0).to_quat(), DVec3::new(150.0, -60.0, 250.0)),
            Isometry3::new(EulerAngles::from_degrees(-80.0, 10.0, 5.0).to_quat(), DVec3::new(-60.0, 40.0, 120.0)),
            Isometry3::new(EulerAngles::from_degrees(5.0, 170.0, -20.0).to_quat(), DVec3::new(0.0, 30.0, 60.0)),
        ];
        for (i, pose) in poses.iter().enumerate() {
            let [x, y, w, h] = object_blocks(&view, [(*pose, (a, b), sphere)]);
            assert!(w > 0 && h > 0 && x + w <= 500 && y + h <= 400, "pose {i}: {:?}", [x, y, w, h]);
            for c in &corners {
                let (u, v) = blocks_of(pose.transform_point(*c));
                let inside = |t: f64, lo: u32, n: u32, end: u32| {
                    (t >= lo as f64 + 1.0 || lo == 0) && (t <= (lo + n) as f64 - 1.0 || lo + n == end)
                };
                assert!(
                    inside(u, x, w, 500) && inside(v, y, h, 400),
                    "pose {i}: corner at block ({u}, {v}) outside {:?}",
                    [x, y, w, h]
                );
            }
        }
        // Fronto-parallel: the box's near face bounds it; one block of margin each side.
        let [x, y, w, h] = object_blocks(&view, [(poses[0], (a, b), sphere)]);
        let (u0, v0) = blocks_of(DVec3::new(a.x, a.y, 290.0));
        let (u1, v1) = blocks_of(DVec3::new(b.x, b.y, 290.0));
        assert!((x as f64 - (u0.floor() - 1.0)).abs() < 0.5 && ((x + w) as f64 - (u1.ceil() + 1.0)).abs() < 0.5);
        assert!((y as f64 - (v0.floor() - 1.0)).abs() < 0.5 && ((y + h) as f64 - (v1.ceil() + 1.0)).abs() < 0.5);
        // Reaching behind the near plane: the whole view; beside the view: nothing.
        let behind = Isometry3::from_translation(DVec3::new(0.0, 0.0, 5.0));
        assert_eq!(object_blocks(&view, [(behind, (a, b), sphere)]), [0, 0, 500, 400]);
        let beside = Isometry3::from_translation(DVec3::new(2000.0, 0.0, 300.0));
        assert_eq!(object_blocks(&view, [(beside, (a, b), sphere)])[2], 0);
    }

    #[test]
    fn projection_matches_camera_project() {
        let cam = Camera::pinhole(640, 480, 700.0, 720.0, 301.3, 255.8).unwrap();
        let m = clip_from_cam(&cam, 1.0, 1e5);
        for p in [DVec3::new(10.0, -20.0, 300.0), DVec3::new(-55.0, 31.0, 800.0)] {
            let c = m * DVec4::new(p.x, p.y, p.z, 1.0);
            let ndc = c.truncate() / c.w;
            // Framebuffer position of a pixel centre u is u + 0.5.
            let fb_x = (ndc.x + 1.0) * 0.5 * cam.width as f64 - 0.5;
            let fb_y = (1.0 - ndc.y) * 0.5 * cam.height as f64 - 0.5;
            let px = cam.project(p).unwrap();
            assert!((fb_x - px.x).abs() < 1e-9 && (fb_y - px.y).abs() < 1e-9);
            assert!(ndc.z > 0.0 && ndc.z < 1.0);
        }
    }
}
