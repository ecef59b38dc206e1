//! The renderer: owns the device, the pipelines and the targets frames reuse.
//!
//! A frame is drawn in the undistorted pinhole view of the camera ([`UndistortedView`]):
//! an optional shadow pass for light 0, the colour pass (PBR, MSAA 1x or 4x, resolved to
//! linear HDR), the label pass (exact 1x camera-z depth, object ids, normals), and per
//! object an id-only pass for full-silhouette masks. The post pass then resamples every
//! image into the distorted output through the exact lens table (bilinear for colour,
//! nearest for labels) and applies the sensor model. Meshes, materials and the lens table
//! are uploaded once; per frame only the uniforms are written.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use glam::{DMat3, DMat4, DQuat, DVec3};
use wgpu::util::DeviceExt;

use super::scene::{Background, Light, RenderOptions, Scene};
use super::{GpuContext, GpuError, Readback};
use crate::camera::Camera;
use crate::lens::UndistortedView;
use crate::mesh::{Material, Mesh};
use crate::pose::Isometry3;

const HDR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
const DEPTH_MM_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
/// Normals in the undistorted view (half floats keep the label pass within 32 bytes/sample).
const VIEW_NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
/// Normals in the output (read back as f32).
const NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
const OUT_COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Uint;
const LUT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Float;
const ZBUF_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Key of a colour pipeline set: (samples, shadows, with label outputs).
type ColorKey = (u32, bool, bool);

/// Targets of the label outputs: camera-z depth (mm), object id, normal, face normal.
fn label_targets() -> [Option<wgpu::ColorTargetState>; 4] {
    [DEPTH_MM_FORMAT, ID_FORMAT, VIEW_NORMAL_FORMAT, VIEW_NORMAL_FORMAT]
        .map(|format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL }))
}
const MAX_LIGHTS: usize = 32;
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
    /// Bounding sphere in the model frame (centre, radius), for shadow frusta.
    sphere: (DVec3, f64),
    triangles: usize,
    /// Closed meshes are drawn with back faces culled.
    closed: bool,
}

impl GpuMesh {
    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.triangles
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

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LightU {
    position: [f32; 4],
    color: [f32; 4],
    spot: [f32; 4],
    spot2: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FrameU {
    clip_from_cam: [[f32; 4]; 4],
    light_clip_from_cam: [[f32; 4]; 4],
    ambient: [f32; 4],
    counts: [u32; 4],
    shadow: [f32; 4],
    lights: [LightU; MAX_LIGHTS],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ObjectU {
    cam_from_model: [[f32; 4]; 4],
    id: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MaterialU {
    base_color: [f32; 4],
    params: [f32; 4],
    flags: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PostU {
    sizes: [u32; 4],
    intr: [f32; 4],
    sensor: [f32; 4],
    sensor2: [f32; 4],
    flags: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
    uv: [f32; 2],
}

/// Textures and readbacks for one (camera, msaa) configuration.
struct Targets {
    camera: Camera,
    /// The MSAA the options asked for, and the one used (1 when the view is supersampled).
    requested_msaa: u32,
    msaa: u32,
    view: UndistortedView,
    hdr_ms_view: Option<wgpu::TextureView>,
    hdr_view: wgpu::TextureView,
    zbuf_ms_view: wgpu::TextureView,
    zbuf_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    ids_view: wgpu::TextureView,
    normals_view: wgpu::TextureView,
    face_normals_view: wgpu::TextureView,
    inst_view: wgpu::TextureView,
    out_color: wgpu::Texture,
    out_depth: wgpu::Texture,
    out_ids: wgpu::Texture,
    out_normals: wgpu::Texture,
    out_inst: wgpu::Texture,
    /// Views of the five output textures, in that order (created once, not per frame).
    out_views: [wgpu::TextureView; 5],
    post_buf: wgpu::Buffer,
    post_bg: wgpu::BindGroup,
    post_blur_bg: wgpu::BindGroup,
    post_inst_bg: wgpu::BindGroup,
    blur_tmp_view: wgpu::TextureView,
    blurred_view: wgpu::TextureView,
    blur_bgs: [wgpu::BindGroup; 2],
    rb_color: Readback,
    rb_depth: Readback,
    rb_ids: Readback,
    rb_normals: Readback,
    rb_inst: Readback,
}

struct Shadow {
    size: u32,
    view: wgpu::TextureView,
}

/// Owns the device, pipelines and reusable GPU resources.
pub struct Renderer {
    ctx: GpuContext,
    frame_bgl: wgpu::BindGroupLayout,
    object_bgl: wgpu::BindGroupLayout,
    material_bgl: wgpu::BindGroupLayout,
    post_bgl: wgpu::BindGroupLayout,
    bg_bgl: wgpu::BindGroupLayout,
    blur_bgl: wgpu::BindGroupLayout,
    blur_pipeline: wgpu::RenderPipeline,
    /// Blur uniforms for the x and the y pass.
    blur_bufs: [wgpu::Buffer; 2],
    scene_module: wgpu::ShaderModule,
    bg_module: wgpu::ShaderModule,
    scene_layout: wgpu::PipelineLayout,
    /// Colour pipelines by (sample count, shadows): [material kind][double-sided, culled].
    /// Colour pipelines by (samples, shadows, with label outputs): per material kind,
    /// [double-sided, culled].
    color_pipelines: Vec<(ColorKey, Vec<[wgpu::RenderPipeline; 2]>)>,
    bg_pipelines: Vec<(u32, wgpu::RenderPipeline)>,
    labels_pipeline: [wgpu::RenderPipeline; 2],
    id_pipeline: [wgpu::RenderPipeline; 2],
    shadow_pipeline: wgpu::RenderPipeline,
    post_color: wgpu::RenderPipeline,
    post_labels: wgpu::RenderPipeline,
    post_ids: wgpu::RenderPipeline,
    frame_buf: wgpu::Buffer,
    object_buf: wgpu::Buffer,
    object_bg: wgpu::BindGroup,
    object_stride: u64,
    object_capacity: usize,
    linear_sampler: wgpu::Sampler,
    repeat_sampler: wgpu::Sampler,
    shadow_sampler: wgpu::Sampler,
    dummy_2d: wgpu::TextureView,
    dummy_albedo: wgpu::TextureView,
    dummy_rough: wgpu::TextureView,
    dummy_normal: wgpu::TextureView,
    shadow: Shadow,
    frame_bg: wgpu::BindGroup,
    /// The shadow pass cannot bind the map it writes: this frame group has a dummy map.
    frame_bg_shadow: wgpu::BindGroup,
    targets: Option<Targets>,
    background: Option<(Arc<image::RgbaImage>, wgpu::BindGroup)>,
}

fn uniform_entry(binding: u32, dynamic: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: dynamic,
            min_binding_size: None,
        },
        count: None,
    }
}

fn texture_entry(
    binding: u32,
    sample_type: wgpu::TextureSampleType,
    dim: wgpu::TextureViewDimension,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture { sample_type, view_dimension: dim, multisampled: false },
        count: None,
    }
}

fn sampler_entry(binding: u32, ty: wgpu::SamplerBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Sampler(ty),
        count: None,
    }
}

fn color_att<'a>(
    view: &'a wgpu::TextureView,
    resolve: Option<&'a wgpu::TextureView>,
    clear: wgpu::Color,
) -> Option<wgpu::RenderPassColorAttachment<'a>> {
    Some(wgpu::RenderPassColorAttachment {
        view,
        resolve_target: resolve,
        depth_slice: None,
        ops: wgpu::Operations {
            load: wgpu::LoadOp::Clear(clear),
            store: if resolve.is_some() { wgpu::StoreOp::Discard } else { wgpu::StoreOp::Store },
        },
    })
}

fn depth_att(view: &wgpu::TextureView) -> Option<wgpu::RenderPassDepthStencilAttachment<'_>> {
    Some(wgpu::RenderPassDepthStencilAttachment {
        view,
        depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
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
        let frame_bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[
                uniform_entry(0, false),
                texture_entry(1, wgpu::TextureSampleType::Depth, d2),
                sampler_entry(2, wgpu::SamplerBindingType::Comparison),
            ],
        });
        let object_bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("object"),
            entries: &[uniform_entry(0, true)],
        });
        let material_bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                uniform_entry(0, false),
                texture_entry(1, float(true), d2),
                texture_entry(2, float(true), arr),
                texture_entry(3, float(true), arr),
                texture_entry(4, float(true), arr),
                sampler_entry(5, wgpu::SamplerBindingType::Filtering),
            ],
        });
        let post_bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("post"),
            entries: &[
                uniform_entry(0, false),
                texture_entry(1, float(false), d2),
                texture_entry(2, float(true), d2),
                texture_entry(3, float(false), d2),
                texture_entry(4, wgpu::TextureSampleType::Uint, d2),
                sampler_entry(5, wgpu::SamplerBindingType::Filtering),
                texture_entry(6, float(false), d2),
                texture_entry(7, float(false), d2),
            ],
        });
        let bg_bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("background"),
            entries: &[texture_entry(0, float(true), d2), sampler_entry(1, wgpu::SamplerBindingType::Filtering)],
        });
        let blur_bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("blur"),
            entries: &[uniform_entry(0, false), texture_entry(1, float(false), d2)],
        });
        let module = |label, src: &str| {
            d.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let scene_module = module("scene", include_str!("shaders/scene.wgsl"));
        let post_module = module("post", include_str!("shaders/post.wgsl"));
        let bg_module = module("background", include_str!("shaders/background.wgsl"));
        let blur_module = module("blur", include_str!("shaders/blur.wgsl"));
        let blur_layout = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("blur"),
            bind_group_layouts: &[Some(&blur_bgl)],
            immediate_size: 0,
        });
        let blur_pipeline = d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("blur"),
            layout: Some(&blur_layout),
            vertex: wgpu::VertexState {
                module: &blur_module,
                entry_point: Some("vs_full"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &blur_module,
                entry_point: Some("fs_blur"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: HDR_FORMAT,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let blur_bufs = [0, 1].map(|_| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("blur"),
                size: 16,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        let scene_layout = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&frame_bgl), Some(&object_bgl), Some(&material_bgl)],
            immediate_size: 0,
        });
        let post_layout = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("post"),
            bind_group_layouts: &[Some(&post_bgl)],
            immediate_size: 0,
        });
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        let label_targets = label_targets();
        let labels_pipeline = [false, true].map(|cull| {
            Self::scene_pipeline(d, &scene_layout, &scene_module, "fs_labels", &label_targets, 1, cull, &[])
        });
        let id_pipeline = [false, true].map(|cull| {
            Self::scene_pipeline(d, &scene_layout, &scene_module, "fs_id_only", &[target(ID_FORMAT)], 1, cull, &[])
        });
        let shadow_pipeline = {
            let attrs = Self::vertex_attrs();
            d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("shadow"),
                layout: Some(&scene_layout),
                vertex: wgpu::VertexState {
                    module: &scene_module,
                    entry_point: Some("vs_shadow"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<Vertex>() as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &attrs,
                    })],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: ZBUF_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState::default(),
                fragment: None,
                multiview_mask: None,
                cache: None,
            })
        };
        let post_pipeline = |entry: &str, targets: &[Option<wgpu::ColorTargetState>]| {
            d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(&post_layout),
                vertex: wgpu::VertexState {
                    module: &post_module,
                    entry_point: Some("vs_full"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &post_module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let post_color = post_pipeline("fs_color", &[target(OUT_COLOR_FORMAT)]);
        let post_labels =
            post_pipeline("fs_labels", &[target(DEPTH_MM_FORMAT), target(ID_FORMAT), target(NORMAL_FORMAT)]);
        let post_ids = post_pipeline("fs_ids", &[target(ID_FORMAT)]);

        let frame_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame"),
            size: std::mem::size_of::<FrameU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let align = d.limits().min_uniform_buffer_offset_alignment as u64;
        let object_stride = (std::mem::size_of::<ObjectU>() as u64).div_ceil(align) * align;
        let (object_buf, object_bg) = Self::object_buffer(d, &object_bgl, object_stride, 16);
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
        let repeat_sampler = sampler(wgpu::AddressMode::Repeat, wgpu::MipmapFilterMode::Linear);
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
        let dummy_rough = arr_view(one("rough arr", wgpu::TextureFormat::R8Unorm, 1, &[255]));
        let dummy_normal = arr_view(one("normal arr", wgpu::TextureFormat::Rgba8Unorm, 1, &[128, 128, 255, 255]));
        let shadow = Self::make_shadow(d, 1);
        let frame_bg = Self::frame_bind_group(d, &frame_bgl, &frame_buf, &shadow.view, &shadow_sampler);
        let frame_bg_shadow =
            Self::frame_bind_group(d, &frame_bgl, &frame_buf, &Self::make_shadow(d, 1).view, &shadow_sampler);
        let mut r = Self {
            color_pipelines: Vec::new(),
            bg_pipelines: Vec::new(),
            ctx,
            frame_bgl,
            object_bgl,
            material_bgl,
            post_bgl,
            bg_bgl,
            blur_bgl,
            blur_pipeline,
            blur_bufs,
            scene_module,
            bg_module,
            scene_layout,
            labels_pipeline,
            id_pipeline,
            shadow_pipeline,
            post_color,
            post_labels,
            post_ids,
            frame_buf,
            object_buf,
            object_bg,
            object_stride,
            object_capacity: 16,
            linear_sampler,
            repeat_sampler,
            shadow_sampler,
            dummy_2d,
            dummy_albedo,
            dummy_rough,
            dummy_normal,
            shadow,
            frame_bg,
            frame_bg_shadow,
            targets: None,
            background: None,
        };
        r.color_pipeline(1, false, true);
        Ok(r)
    }

    fn vertex_attrs() -> [wgpu::VertexAttribute; 3] {
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2]
    }

    fn scene_pipeline(
        d: &wgpu::Device,
        layout: &wgpu::PipelineLayout,
        module: &wgpu::ShaderModule,
        fs: &str,
        targets: &[Option<wgpu::ColorTargetState>],
        samples: u32,
        cull: bool,
        constants: &[(&str, f64)],
    ) -> wgpu::RenderPipeline {
        let attrs = Self::vertex_attrs();
        d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(fs),
            layout: Some(layout),
            vertex: wgpu::VertexState {
                module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attrs,
                })],
            },
            // Closed meshes cull back faces (also dodging an llvmpipe MSAA stall on hidden
            // back faces); open meshes are drawn double-sided so their inside shows.
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: cull.then_some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: ZBUF_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: wgpu::MultisampleState { count: samples, mask: !0, alpha_to_coverage_enabled: false },
            fragment: Some(wgpu::FragmentState {
                module,
                entry_point: Some(fs),
                compilation_options: wgpu::PipelineCompilationOptions { constants, ..Default::default() },
                targets,
            }),
            multiview_mask: None,
            cache: None,
        })
    }

    /// The colour pipelines (every material kind) for a sample count and shadow setting, and
    /// the background pipeline for the sample count, created once.
    /// Build (once) the colour pipelines for `samples` and `shadows`; `labels`: the variant
    /// that also writes the label targets (single-sampled only).
    fn color_pipeline(&mut self, samples: u32, shadows: bool, labels: bool) {
        if self.color_pipelines.iter().any(|(k, _)| *k == (samples, shadows, labels)) {
            return;
        }
        let target =
            Some(wgpu::ColorTargetState { format: HDR_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL });
        let mut targets = vec![target.clone()];
        let (entry, merged) = if labels {
            targets.extend(label_targets());
            ("fs_color_labels", true)
        } else {
            ("fs_color", false)
        };
        let kinds = (0..4)
            .map(|kind: usize| {
                let constants = [
                    ("UV_TEXTURE", (kind & 1) as f64),
                    ("TRIPLANAR", (kind >> 1 & 1) as f64),
                    ("SHADOWS", shadows as u32 as f64),
                ];
                [false, true].map(|cull| {
                    let d = &self.ctx.device;
                    Self::scene_pipeline(
                        d,
                        &self.scene_layout,
                        &self.scene_module,
                        entry,
                        &targets,
                        samples,
                        cull,
                        &constants,
                    )
                })
            })
            .collect();
        self.color_pipelines.push(((samples, shadows, labels), kinds));
        // The merged pass is only used with colour backgrounds (no background pipeline).
        if merged || self.bg_pipelines.iter().any(|(s, _)| *s == samples) {
            return;
        }
        let layout = self.ctx.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("background"),
            bind_group_layouts: &[Some(&self.bg_bgl)],
            immediate_size: 0,
        });
        let bg = self.ctx.device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("background"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &self.bg_module,
                entry_point: Some("vs_background"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: Some(wgpu::DepthStencilState {
                format: ZBUF_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::Always),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: wgpu::MultisampleState { count: samples, mask: !0, alpha_to_coverage_enabled: false },
            fragment: Some(wgpu::FragmentState {
                module: &self.bg_module,
                entry_point: Some("fs_background"),
                compilation_options: Default::default(),
                targets: &[target],
            }),
            multiview_mask: None,
            cache: None,
        });
        self.bg_pipelines.push((samples, bg));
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

    fn make_shadow(d: &wgpu::Device, size: u32) -> Shadow {
        let tex = d.create_texture(&wgpu::TextureDescriptor {
            label: Some("shadow map"),
            size: wgpu::Extent3d { width: size, height: size, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: ZBUF_FORMAT,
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
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(shadow) },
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
                let albedo: Vec<&[u8]> = m.layers.iter().map(|l| l.albedo.as_raw().as_slice()).collect();
                let rough: Vec<&[u8]> = m.layers.iter().map(|l| l.roughness.as_raw().as_slice()).collect();
                let normal: Vec<&[u8]> = m.layers.iter().map(|l| l.normal.as_raw().as_slice()).collect();
                Some((
                    self.upload_layers("albedo maps", wgpu::TextureFormat::Rgba8UnormSrgb, &albedo, w, h, 4, true),
                    self.upload_layers("roughness maps", wgpu::TextureFormat::R8Unorm, &rough, w, h, 1, true),
                    self.upload_layers("normal maps", wgpu::TextureFormat::Rgba8Unorm, &normal, w, h, 4, true),
                    m.normal_strength,
                ))
            }
            None => None,
        };
        let u = MaterialU {
            base_color: [desc.base_color[0], desc.base_color[1], desc.base_color[2], 1.0],
            params: [desc.metallic, desc.roughness, tile_mm, maps.as_ref().map_or(1.0, |m| m.3)],
            flags: [base_view.is_some() as u32, maps.is_some() as u32, layer_count, 0],
        };
        let buf = self.ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("material"),
            contents: bytemuck::bytes_of(&u),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let (a, r, n) = match &maps {
            Some((a, r, n, _)) => (a, r, n),
            None => (&self.dummy_albedo, &self.dummy_rough, &self.dummy_normal),
        };
        let bind_group = self.ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("material"),
            layout: &self.material_bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: buf.as_entire_binding() },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(base_view.as_ref().unwrap_or(&self.dummy_2d)),
                },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(a) },
                wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::TextureView(r) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::TextureView(n) },
                wgpu::BindGroupEntry { binding: 5, resource: wgpu::BindingResource::Sampler(&self.repeat_sampler) },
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
            triangles: mesh.triangles.len(),
            closed: mesh.is_closed(),
        })
    }

    fn ensure_targets(&mut self, camera: &Camera, opts: &RenderOptions) -> Result<(), GpuError> {
        if self.targets.as_ref().is_some_and(|t| {
            t.camera == *camera
                && t.requested_msaa == opts.msaa
                && (t.view.supersample == opts.supersample || camera.distortion.is_identity())
        }) {
            return Ok(());
        }
        let max_dim = self.ctx.device.limits().max_texture_dimension_2d;
        let view =
            UndistortedView::plan(camera, opts.supersample, max_dim).map_err(|e| GpuError::Operation(e.to_string()))?;
        let d = &self.ctx.device;
        let (vw, vh) = (view.camera.width, view.camera.height);
        let (ow, oh) = (camera.width, camera.height);
        let tex = |label, format, w, h, samples, usage| {
            d.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        use wgpu::TextureUsages as U;
        let rt = U::RENDER_ATTACHMENT | U::TEXTURE_BINDING;
        let out = U::RENDER_ATTACHMENT | U::COPY_SRC;
        let v = |t: wgpu::Texture| t.create_view(&Default::default());
        // A view supersampled 2x or more already gives every output pixel at least four
        // colour samples through the bilinear lens resampling: MSAA on top would only cost.
        let msaa = if view.supersample >= 2.0 { 1 } else { opts.msaa };
        let hdr_ms_view = (msaa > 1).then(|| v(tex("hdr ms", HDR_FORMAT, vw, vh, msaa, U::RENDER_ATTACHMENT)));
        let hdr_view = v(tex("hdr", HDR_FORMAT, vw, vh, 1, rt));
        let zbuf_ms_view = v(tex("zbuf ms", ZBUF_FORMAT, vw, vh, msaa, U::RENDER_ATTACHMENT));
        let zbuf_view = v(tex("zbuf", ZBUF_FORMAT, vw, vh, 1, U::RENDER_ATTACHMENT));
        let depth_view = v(tex("depth", DEPTH_MM_FORMAT, vw, vh, 1, rt));
        let ids_view = v(tex("ids", ID_FORMAT, vw, vh, 1, rt));
        let normals_view = v(tex("normals", VIEW_NORMAL_FORMAT, vw, vh, 1, rt));
        let inst_view = v(tex("instance ids", ID_FORMAT, vw, vh, 1, rt));
        let face_normals_view = v(tex("face normals", VIEW_NORMAL_FORMAT, vw, vh, 1, rt));
        // The lens table, computed once per camera through Camera::undistort.
        let table = view.remap_table(camera);
        let lut: Vec<f32> = table
            .iter()
            .flat_map(|p| match p {
                Some(q) => [q.x as f32, q.y as f32],
                None => [-1.0e9, -1.0e9],
            })
            .collect();
        let lut_tex = d.create_texture_with_data(
            &self.ctx.queue,
            &wgpu::TextureDescriptor {
                label: Some("lens table"),
                size: wgpu::Extent3d { width: ow, height: oh, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: LUT_FORMAT,
                usage: U::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            bytemuck::cast_slice(&lut),
        );
        let lut_view = v(lut_tex);
        let post_buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("post"),
            size: std::mem::size_of::<PostU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let post_group = |ids: &wgpu::TextureView, hdr: &wgpu::TextureView| {
            d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("post"),
                layout: &self.post_bgl,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: post_buf.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&lut_view) },
                    wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(hdr) },
                    wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::TextureView(&depth_view) },
                    wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::TextureView(ids) },
                    wgpu::BindGroupEntry { binding: 5, resource: wgpu::BindingResource::Sampler(&self.linear_sampler) },
                    wgpu::BindGroupEntry { binding: 6, resource: wgpu::BindingResource::TextureView(&normals_view) },
                    wgpu::BindGroupEntry {
                        binding: 7,
                        resource: wgpu::BindingResource::TextureView(&face_normals_view),
                    },
                ],
            })
        };
        // Optical blur: hdr -> (along x) tmp -> (along y) blurred, read by the post pass.
        let blur_tmp_view = v(tex("blur tmp", HDR_FORMAT, vw, vh, 1, rt));
        let blurred_view = v(tex("blurred", HDR_FORMAT, vw, vh, 1, rt));
        let blur_group = |buf: &wgpu::Buffer, src: &wgpu::TextureView| {
            d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("blur"),
                layout: &self.blur_bgl,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: buf.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(src) },
                ],
            })
        };
        let blur_bgs = [blur_group(&self.blur_bufs[0], &hdr_view), blur_group(&self.blur_bufs[1], &blur_tmp_view)];
        let post_bg = post_group(&ids_view, &hdr_view);
        let post_blur_bg = post_group(&ids_view, &blurred_view);
        let post_inst_bg = post_group(&inst_view, &hdr_view);
        let out_color = tex("out colour", OUT_COLOR_FORMAT, ow, oh, 1, out);
        let out_depth = tex("out depth", DEPTH_MM_FORMAT, ow, oh, 1, out);
        let out_ids = tex("out ids", ID_FORMAT, ow, oh, 1, out);
        let out_normals = tex("out normals", NORMAL_FORMAT, ow, oh, 1, out);
        let out_inst = tex("out instance", ID_FORMAT, ow, oh, 1, out);
        self.targets = Some(Targets {
            camera: *camera,
            requested_msaa: opts.msaa,
            msaa,
            view,
            hdr_ms_view,
            hdr_view,
            zbuf_ms_view,
            zbuf_view,
            depth_view,
            ids_view,
            normals_view,
            face_normals_view,
            inst_view,
            out_views: [&out_color, &out_depth, &out_ids, &out_normals, &out_inst]
                .map(|t| t.create_view(&Default::default())),
            out_color,
            out_depth,
            out_ids,
            out_normals,
            out_inst,
            post_buf,
            post_bg,
            post_blur_bg,
            post_inst_bg,
            blur_tmp_view,
            blurred_view,
            blur_bgs,
            rb_color: Readback::new(&self.ctx, ow, oh, 8),
            rb_depth: Readback::new(&self.ctx, ow, oh, 4),
            rb_ids: Readback::new(&self.ctx, ow, oh, 4),
            rb_normals: Readback::new(&self.ctx, ow, oh, 16),
            rb_inst: Readback::new(&self.ctx, ow, oh, 4),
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

    /// Draw a frame and read every output back.
    pub fn render(&mut self, scene: &Scene, opts: &RenderOptions) -> Result<Frame, GpuError> {
        opts.sensor.validate().map_err(GpuError::Operation)?;
        if opts.msaa != 1 && opts.msaa != 4 {
            return Err(GpuError::Operation(format!("msaa must be 1 or 4, got {}", opts.msaa)));
        }
        if scene.lights.len() > MAX_LIGHTS {
            return Err(GpuError::Operation(format!("{} lights; at most {MAX_LIGHTS}", scene.lights.len())));
        }
        scene.camera.validate().map_err(|e| GpuError::Operation(e.to_string()))?;
        self.ensure_targets(&scene.camera, opts)?;
        let msaa = self.targets.as_ref().expect("targets").msaa;
        // Single-sampled colour over a plain background: colour and labels in one geometry
        // pass (same depth buffer, same pixel centres), which saves a pass over the meshes.
        let merged = msaa == 1 && matches!(scene.background, Background::Color(_));
        self.color_pipeline(msaa, opts.shadows, merged);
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
        let t = self.targets.as_ref().expect("targets");
        let view_cam = t.view.camera;
        let shadow = if opts.shadows { self.shadow_projection(scene) } else { None };

        // Uniforms.
        let mut fu = FrameU {
            clip_from_cam: clip_from_cam(&view_cam, NEAR_MM, FAR_MM).as_mat4().to_cols_array_2d(),
            light_clip_from_cam: shadow.map_or(DMat4::IDENTITY, |s| s.0).as_mat4().to_cols_array_2d(),
            ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
            counts: [scene.lights.len() as u32, shadow.is_some() as u32, 0, 0],
            shadow: [shadow.map_or(0.0, |s| s.1), 1.0 / self.shadow.size as f32, 0.0, 0.0],
            lights: [LightU::zeroed(); MAX_LIGHTS],
        };
        for (dst, l) in fu.lights.iter_mut().zip(&scene.lights) {
            let cw = &scene.cam_from_world;
            let f4 = |v: DVec3, w: f32| {
                let v = v.as_vec3();
                [v.x, v.y, v.z, w]
            };
            *dst = match *l {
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
            };
        }
        self.ctx.queue.write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&fu));
        let s = &opts.sensor;
        let pu = PostU {
            sizes: [scene.camera.width, scene.camera.height, view_cam.width, view_cam.height],
            intr: [view_cam.fx as f32, view_cam.fy as f32, view_cam.cx as f32, view_cam.cy as f32],
            sensor: [s.exposure, s.gain, s.full_well, s.read_noise],
            sensor2: [s.vignetting, s.noise as u32 as f32, 0.0, 0.0],
            flags: [s.seed, s.grey as u32, s.max_dn(), s.srgb as u32],
        };
        self.ctx.queue.write_buffer(&t.post_buf, 0, bytemuck::bytes_of(&pu));
        let blur = s.blur_sigma > 0.0;
        if blur {
            // Sigma in view pixels: output pixels times the view's supersampling.
            let sigma = s.blur_sigma * t.view.supersample as f32;
            for (k, buf) in self.blur_bufs.iter().enumerate() {
                self.ctx.queue.write_buffer(buf, 0, bytemuck::bytes_of(&[sigma, k as f32, 0.0, 0.0]));
            }
        }
        let n = scene.objects.len();
        if n > self.object_capacity {
            self.object_capacity = n.next_power_of_two();
            (self.object_buf, self.object_bg) =
                Self::object_buffer(&self.ctx.device, &self.object_bgl, self.object_stride, self.object_capacity);
        }
        let t = self.targets.as_ref().expect("targets");
        let mut staging = vec![0u8; self.object_stride as usize * n];
        for (i, o) in scene.objects.iter().enumerate() {
            let cam_from_model = scene.cam_from_world * o.world_from_model;
            let u =
                ObjectU { cam_from_model: cam_from_model.to_mat4().as_mat4().to_cols_array_2d(), id: [o.id, 0, 0, 0] };
            let at = i * self.object_stride as usize;
            staging[at..at + std::mem::size_of::<ObjectU>()].copy_from_slice(bytemuck::bytes_of(&u));
        }
        if n > 0 {
            self.ctx.queue.write_buffer(&self.object_buf, 0, &staging);
        }

        // Draw the objects. `colour`: pipelines by material kind (per group); otherwise
        // `pipelines` ([double-sided, culled]) or, when `None`, the pipeline already set.
        let draw_objects = |pass: &mut wgpu::RenderPass,
                            only: Option<usize>,
                            colour: Option<&[[wgpu::RenderPipeline; 2]]>,
                            pipelines: Option<&[wgpu::RenderPipeline; 2]>| {
            for (i, o) in scene.objects.iter().enumerate() {
                if only.is_some_and(|k| k != i) {
                    continue;
                }
                let cull = o.mesh.closed as usize;
                if let Some(p) = pipelines {
                    pass.set_pipeline(&p[cull]);
                }
                pass.set_bind_group(1, &self.object_bg, &[(i as u64 * self.object_stride) as u32]);
                pass.set_vertex_buffer(0, o.mesh.vertices.slice(..));
                pass.set_index_buffer(o.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                for (range, mat) in &o.mesh.groups {
                    let m = o.material.unwrap_or(&o.mesh.materials[*mat]);
                    if let Some(kinds) = colour {
                        pass.set_pipeline(&kinds[m.kind][cull]);
                    }
                    pass.set_bind_group(2, &m.bind_group, &[]);
                    pass.draw_indexed(range.clone(), 0, 0..1);
                }
            }
        };
        let bg_color = match &scene.background {
            Background::Color(c) => wgpu::Color { r: c[0] as f64, g: c[1] as f64, b: c[2] as f64, a: 1.0 },
            Background::Image(_) => wgpu::Color::BLACK,
        };
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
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
            pass.set_pipeline(&self.shadow_pipeline);
            pass.set_bind_group(0, &self.frame_bg_shadow, &[]);
            draw_objects(&mut pass, None, None, None);
        }
        let zero = wgpu::Color::TRANSPARENT;
        let label_atts = [
            color_att(&t.depth_view, None, zero),
            color_att(&t.ids_view, None, zero),
            color_att(&t.normals_view, None, zero),
            color_att(&t.face_normals_view, None, zero),
        ];
        {
            let (view, resolve) = match &t.hdr_ms_view {
                Some(ms) => (ms, Some(&t.hdr_view)),
                None => (&t.hdr_view, None),
            };
            let mut atts = vec![color_att(view, resolve, bg_color)];
            if merged {
                atts.extend(label_atts.iter().cloned());
            }
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some(if merged { "colour and labels" } else { "colour" }),
                color_attachments: &atts,
                depth_stencil_attachment: depth_att(if msaa > 1 { &t.zbuf_ms_view } else { &t.zbuf_view }),
                ..Default::default()
            });
            if let (Background::Image(_), Some((_, bg))) = (&scene.background, &self.background) {
                let p = &self.bg_pipelines.iter().find(|(s, _)| *s == msaa).expect("pipeline").1;
                pass.set_pipeline(p);
                pass.set_bind_group(0, bg, &[]);
                pass.draw(0..3, 0..1);
            }
            let kinds =
                &self.color_pipelines.iter().find(|(k, _)| *k == (msaa, opts.shadows, merged)).expect("pipeline").1;
            pass.set_bind_group(0, &self.frame_bg, &[]);
            draw_objects(&mut pass, None, Some(kinds), None);
        }
        if blur {
            for (k, dst) in [&t.blur_tmp_view, &t.blurred_view].into_iter().enumerate() {
                let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("blur"),
                    color_attachments: &[color_att(dst, None, wgpu::Color::TRANSPARENT)],
                    ..Default::default()
                });
                pass.set_pipeline(&self.blur_pipeline);
                pass.set_bind_group(0, &t.blur_bgs[k], &[]);
                pass.draw(0..3, 0..1);
            }
        }
        if !merged {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("labels"),
                color_attachments: &label_atts,
                depth_stencil_attachment: depth_att(&t.zbuf_view),
                ..Default::default()
            });
            pass.set_bind_group(0, &self.frame_bg, &[]);
            draw_objects(&mut pass, None, None, Some(&self.labels_pipeline));
        }
        {
            let out_views = &t.out_views;
            let zero = wgpu::Color::TRANSPARENT;
            {
                let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("post colour"),
                    color_attachments: &[color_att(&out_views[0], None, zero)],
                    ..Default::default()
                });
                pass.set_pipeline(&self.post_color);
                pass.set_bind_group(0, if blur { &t.post_blur_bg } else { &t.post_bg }, &[]);
                pass.draw(0..3, 0..1);
            }
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("post labels"),
                color_attachments: &[
                    color_att(&out_views[1], None, zero),
                    color_att(&out_views[2], None, zero),
                    color_att(&out_views[3], None, zero),
                ],
                ..Default::default()
            });
            pass.set_pipeline(&self.post_labels);
            pass.set_bind_group(0, &t.post_bg, &[]);
            pass.draw(0..3, 0..1);
        }
        t.rb_color.record(&mut enc, &t.out_color, wgpu::TextureAspect::All);
        t.rb_depth.record(&mut enc, &t.out_depth, wgpu::TextureAspect::All);
        t.rb_ids.record(&mut enc, &t.out_ids, wgpu::TextureAspect::All);
        if opts.normals {
            t.rb_normals.record(&mut enc, &t.out_normals, wgpu::TextureAspect::All);
        }
        self.ctx.queue.submit([enc.finish()]);

        let (w, h) = (scene.camera.width, scene.camera.height);
        // Map every readback, wait for the GPU once, then collect.
        let pending = [&t.rb_color, &t.rb_depth, &t.rb_ids].map(|rb| rb.map());
        let pending_normals = opts.normals.then(|| t.rb_normals.map());
        self.ctx.wait()?;
        let [p_color, p_depth, p_ids] = pending;
        let raw = t.rb_color.take(p_color)?;
        let dn: &[u16] = bytemuck::cast_slice(&raw);
        let color = match (s.grey, s.bit_depth) {
            (false, 8) => image::DynamicImage::ImageRgb8(
                image::RgbImage::from_raw(
                    w,
                    h,
                    dn.chunks_exact(4).flat_map(|c| [c[0] as u8, c[1] as u8, c[2] as u8]).collect(),
                )
                .expect("size"),
            ),
            (true, 8) => image::DynamicImage::ImageLuma8(
                image::GrayImage::from_raw(w, h, dn.chunks_exact(4).map(|c| c[0] as u8).collect()).expect("size"),
            ),
            (false, _) => image::DynamicImage::ImageRgb16(
                image::ImageBuffer::from_raw(w, h, dn.chunks_exact(4).flat_map(|c| [c[0], c[1], c[2]]).collect())
                    .expect("size"),
            ),
            (true, _) => image::DynamicImage::ImageLuma16(
                image::ImageBuffer::from_raw(w, h, dn.chunks_exact(4).map(|c| c[0]).collect()).expect("size"),
            ),
        };
        let depth_mm = bytemuck::cast_slice(&t.rb_depth.take(p_depth)?).to_vec();
        let ids: Vec<u32> = bytemuck::cast_slice(&t.rb_ids.take(p_ids)?).to_vec();
        let normals = if let Some(p) = pending_normals {
            let raw = t.rb_normals.take(p)?;
            let f: &[f32] = bytemuck::cast_slice(&raw);
            Some(f.chunks_exact(4).map(|c| [c[0], c[1], c[2]]).collect())
        } else {
            None
        };

        // Full silhouettes, one object at a time.
        let mut instance_masks = Vec::new();
        if opts.instance_masks {
            for (k, o) in scene.objects.iter().enumerate() {
                let mut enc = self.ctx.device.create_command_encoder(&Default::default());
                {
                    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                        label: Some("instance"),
                        color_attachments: &[color_att(&t.inst_view, None, wgpu::Color::TRANSPARENT)],
                        depth_stencil_attachment: depth_att(&t.zbuf_view),
                        ..Default::default()
                    });
                    pass.set_bind_group(0, &self.frame_bg, &[]);
                    draw_objects(&mut pass, Some(k), None, Some(&self.id_pipeline));
                }
                {
                    let view = &t.out_views[4];
                    let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                        label: Some("post instance"),
                        color_attachments: &[color_att(view, None, wgpu::Color::TRANSPARENT)],
                        ..Default::default()
                    });
                    pass.set_pipeline(&self.post_ids);
                    pass.set_bind_group(0, &t.post_inst_bg, &[]);
                    pass.draw(0..3, 0..1);
                }
                t.rb_inst.record(&mut enc, &t.out_inst, wgpu::TextureAspect::All);
                self.ctx.queue.submit([enc.finish()]);
                let raw = t.rb_inst.read(&self.ctx)?;
                let v: &[u32] = bytemuck::cast_slice(&raw);
                instance_masks.push((o.id, v.iter().map(|&x| x == o.id).collect()));
            }
        }
        Ok(Frame { width: w, height: h, color, depth_mm, ids, instance_masks, normals })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec4;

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
