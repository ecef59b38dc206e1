//! Bind-group layouts, shader modules and pipelines. The fixed pipelines are built with the
//! renderer; the shading and post variants (WGSL override constants) are built on first
//! use and kept under typed keys.

use std::collections::HashMap;

use super::binding::{depth_state, sampler_entry, storage_entry, texture_entry, uniform_entry};
use super::buffer_types::Vertex;
use super::targets::{
    CLASS_FORMAT, DIS_FORMAT, HDR_FORMAT, POST_TARGET_FORMAT, SHADING_SAMPLES_FORMAT, SHADOW_FORMAT, UV_FORMAT,
    ZBUF_FORMAT,
};

/// The bind-group layouts, by the group they describe.
pub(super) struct Layouts {
    /// Group 0 of the scene and shading passes: frame uniforms, shadow maps, their sampler.
    pub(super) frame: wgpu::BindGroupLayout,
    /// One object's uniforms (dynamic offset into the object buffer).
    pub(super) object: wgpu::BindGroupLayout,
    /// A material: uniforms, base-colour texture, triplanar surface and normal arrays.
    pub(super) material: wgpu::BindGroupLayout,
    /// The shading passes' inputs: pass uniforms, G-buffer, draw table.
    pub(super) shade: wgpu::BindGroupLayout,
    /// The post passes' inputs and output buffers.
    pub(super) post: wgpu::BindGroupLayout,
    /// The draw table as the post passes bind it (group 1).
    pub(super) post_draws: wgpu::BindGroupLayout,
    /// A background image and its sampler.
    pub(super) background: wgpu::BindGroupLayout,
    /// The optical blur's uniforms and input.
    pub(super) blur: wgpu::BindGroupLayout,
    /// The defocus pass's uniforms and input.
    pub(super) defocus: wgpu::BindGroupLayout,
    /// The half-rate resolve's G-buffer and shading samples.
    pub(super) resolve: wgpu::BindGroupLayout,
}

impl Layouts {
    pub(super) fn new(d: &wgpu::Device) -> Self {
        let float = |filterable| wgpu::TextureSampleType::Float { filterable };
        let d2 = wgpu::TextureViewDimension::D2;
        let arr = wgpu::TextureViewDimension::D2Array;
        let uint = wgpu::TextureSampleType::Uint;
        let bgl = |label, entries: &[wgpu::BindGroupLayoutEntry]| {
            d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(label), entries })
        };
        Self {
            frame: bgl(
                "frame",
                &[
                    uniform_entry(0, false),
                    texture_entry(1, wgpu::TextureSampleType::Depth, arr),
                    sampler_entry(2, wgpu::SamplerBindingType::Comparison),
                ],
            ),
            object: bgl("object", &[uniform_entry(0, true)]),
            material: bgl(
                "material",
                &[
                    uniform_entry(0, false),
                    texture_entry(1, float(true), d2),
                    texture_entry(2, float(true), arr),
                    texture_entry(3, float(true), arr),
                    sampler_entry(4, wgpu::SamplerBindingType::Filtering),
                ],
            ),
            shade: bgl(
                "shade",
                &[
                    uniform_entry(0, false),
                    texture_entry(4, uint, d2),
                    texture_entry(5, float(false), d2),
                    storage_entry(6, true),
                ],
            ),
            post: bgl(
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
            ),
            post_draws: bgl("post draws", &[storage_entry(0, true)]),
            background: bgl(
                "background",
                &[texture_entry(0, float(true), d2), sampler_entry(1, wgpu::SamplerBindingType::Filtering)],
            ),
            blur: bgl("blur", &[uniform_entry(0, false), texture_entry(1, float(false), d2)]),
            defocus: bgl("defocus", &[uniform_entry(0, false), texture_entry(1, float(false), d2)]),
            resolve: bgl(
                "resolve",
                &[
                    texture_entry(0, uint, d2),
                    texture_entry(1, uint, d2),
                    sampler_entry(2, wgpu::SamplerBindingType::NonFiltering),
                ],
            ),
        }
    }
}

/// Which shading variant draws a material.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, Default)]
pub(super) struct MaterialKind {
    /// A base-colour texture sampled with the mesh's UVs.
    pub(super) uv_texture: bool,
    /// Triplanar surface maps.
    pub(super) triplanar: bool,
}

/// The switches of one shading pipeline (shade.wgsl's overrides and entry points).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub(super) struct ShadeKey {
    pub(super) kind: MaterialKind,
    /// The shadow maps are looked up (some light casts a shadow).
    pub(super) shadows: bool,
    /// One triplanar plane and layer per shading sample, chosen at random by the blend
    /// weights (supersampled views: the resolve filter averages them).
    pub(super) stochastic: bool,
    /// One shading per 2 x 2 block of the view, selected by the classify pass's material
    /// codes.
    pub(super) half_rate: bool,
}

/// The post shader's entry points.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub(super) enum PostEntry {
    /// Colour (sensor model), depth, ids and normals into the output buffers.
    Post,
    /// One object's full-silhouette ids.
    Ids,
    /// The radiance in output pixels, for the optical blur.
    Resample,
}

impl PostEntry {
    fn name(self) -> &'static str {
        match self {
            PostEntry::Post => "fs_post",
            PostEntry::Ids => "fs_ids",
            PostEntry::Resample => "fs_resample",
        }
    }
}

/// The post pass's compile-time switches (post.wgsl's overrides).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, Default)]
pub(super) struct PostKey {
    /// Resample through the lens table (a distorting camera).
    pub(super) table: bool,
    /// The radiance is the resolve pass's 2 x 2 blocks (half-rate shading).
    pub(super) resolved: bool,
    /// Tent filter over a supersampled view shaded per sample.
    pub(super) tent: bool,
    pub(super) noise: bool,
    pub(super) grey: bool,
    pub(super) srgb: bool,
    /// More than 8 bits per channel (two words per pixel).
    pub(super) wide: bool,
    pub(super) normals: bool,
    /// The radiance comes blurred at output resolution (binding 3), not from the view.
    pub(super) blurred: bool,
}

/// Pipelines over the scene's meshes: [double-sided, back faces culled].
pub(super) type SidedPipelines = [wgpu::RenderPipeline; 2];

/// Every pipeline of the renderer.
pub(super) struct Pipelines {
    /// G-buffer: [without UVs, with UVs].
    pub(super) gbuffer: [SidedPipelines; 2],
    /// Object ids only (full-silhouette masks).
    pub(super) id: SidedPipelines,
    /// Depth only, from light 0.
    pub(super) shadow: SidedPipelines,
    /// Half rate: the material codes of the shading samples, [colour background (codes
    /// only; the pass's clear value is the background), image background].
    pub(super) classify: [wgpu::RenderPipeline; 2],
    /// Half rate: 2 x 2 blocks of shading samples to view samples.
    pub(super) resolve: wgpu::RenderPipeline,
    /// An image background.
    pub(super) background: wgpu::RenderPipeline,
    pub(super) defocus: wgpu::RenderPipeline,
    /// The optical blur along x.
    pub(super) blur: wgpu::RenderPipeline,
    shade_module: wgpu::ShaderModule,
    shade_layout: wgpu::PipelineLayout,
    post_module: wgpu::ShaderModule,
    post_layout: wgpu::PipelineLayout,
    shade: HashMap<ShadeKey, wgpu::RenderPipeline>,
    post: HashMap<(PostEntry, PostKey), wgpu::RenderPipeline>,
}

impl Pipelines {
    /// Compile every module and build the fixed pipelines.
    pub(super) fn new(d: &wgpu::Device, layouts: &Layouts) -> Self {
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
        macro_rules! with_common {
            ($file:literal) => {
                concat!(include_str!("shaders/common.wgsl"), include_str!($file))
            };
        }
        let scene_module =
            module("scene", concat!(include_str!("shaders/shadow_map.wgsl"), include_str!("shaders/scene.wgsl")));
        let shade_module = module(
            "shade",
            concat!(
                include_str!("shaders/common.wgsl"),
                include_str!("shaders/shadow_map.wgsl"),
                include_str!("shaders/shade.wgsl")
            ),
        );
        let post_module = module("post", with_common!("shaders/post.wgsl"));
        let bg_module = module("background", with_common!("shaders/background.wgsl"));
        let blur_module = module("blur", with_common!("shaders/blur.wgsl"));
        let dof_module = module("defocus", with_common!("shaders/defocus.wgsl"));
        let resolve_module = module("resolve", with_common!("shaders/resolve.wgsl"));
        let layout = |label, groups: &[&wgpu::BindGroupLayout]| {
            let groups: Vec<Option<&wgpu::BindGroupLayout>> = groups.iter().map(|g| Some(*g)).collect();
            d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &groups,
                immediate_size: 0,
            })
        };
        // A full-screen pass writing radiance: `vs_full`/`vs_background` and one fragment entry.
        let radiance_pass = |label, groups: &[&wgpu::BindGroupLayout], module: &wgpu::ShaderModule, vs, fs| {
            screen_pipeline(d, label, &layout(label, groups), module, vs, fs, HDR_FORMAT, None, &[])
        };
        let blur = radiance_pass("blur", &[&layouts.blur], &blur_module, "vs_full", "fs_blur");
        let background =
            radiance_pass("background", &[&layouts.background], &bg_module, "vs_background", "fs_background");
        let defocus = radiance_pass("defocus", &[&layouts.defocus], &dof_module, "vs_full", "fs_defocus");
        let resolve = radiance_pass("resolve", &[&layouts.resolve], &resolve_module, "vs_full", "fs_resolve");
        let classify_layout = layout("classify", &[&layouts.frame, &layouts.shade, &layouts.background]);
        let classify = [false, true].map(|image| classify_pipeline(d, &classify_layout, &shade_module, image));
        let scene_layout = layout("scene", &[&layouts.frame, &layouts.object]);
        let sided = |fs, targets: &[Option<wgpu::ColorTargetState>], depth: wgpu::DepthStencilState| {
            [false, true].map(|cull| scene_pipeline(d, &scene_layout, &scene_module, fs, targets, depth.clone(), cull))
        };
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        // In `fs_gbuffer_uv`'s location order: depth, slot and normals; UV (`fs_gbuffer`
        // writes the first).
        let gbuffer_targets = [target(DIS_FORMAT), target(UV_FORMAT)];
        let gbuffer = [
            sided(Some("fs_gbuffer"), &gbuffer_targets[..1], depth_state(ZBUF_FORMAT, true)),
            sided(Some("fs_gbuffer_uv"), &gbuffer_targets, depth_state(ZBUF_FORMAT, true)),
        ];
        let id = sided(Some("fs_id_only"), &[target(DIS_FORMAT)], depth_state(ZBUF_FORMAT, false));
        let shadow = sided(None, &[], depth_state(SHADOW_FORMAT, false));
        Self {
            gbuffer,
            id,
            shadow,
            classify,
            resolve,
            background,
            defocus,
            blur,
            shade_layout: layout("shade", &[&layouts.frame, &layouts.shade, &layouts.material]),
            shade_module,
            post_layout: layout("post", &[&layouts.post, &layouts.post_draws]),
            post_module,
            shade: HashMap::new(),
            post: HashMap::new(),
        }
    }

    /// Build the shading pipeline of `key` unless it exists.
    pub(super) fn ensure_shade(&mut self, d: &wgpu::Device, key: ShadeKey) {
        if self.shade.contains_key(&key) {
            return;
        }
        let constants = [
            ("UV_TEXTURE", key.kind.uv_texture as u32 as f64),
            ("TRIPLANAR", key.kind.triplanar as u32 as f64),
            ("SHADOWS", key.shadows as u32 as f64),
            ("STOCHASTIC", key.stochastic as u32 as f64),
        ];
        let depth = if key.half_rate {
            // Only the pixels whose material code is the pass's (vs_material).
            wgpu::DepthStencilState {
                format: CLASS_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::Equal),
                stencil: Default::default(),
                bias: Default::default(),
            }
        } else {
            // Only the pixels whose stencil holds the pass's reference (1 + the material).
            let face = wgpu::StencilFaceState {
                compare: wgpu::CompareFunction::Equal,
                fail_op: wgpu::StencilOperation::Keep,
                depth_fail_op: wgpu::StencilOperation::Keep,
                pass_op: wgpu::StencilOperation::Keep,
            };
            wgpu::DepthStencilState {
                format: ZBUF_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::Always),
                stencil: wgpu::StencilState { front: face, back: face, read_mask: 0xff, write_mask: 0 },
                bias: Default::default(),
            }
        };
        let p = screen_pipeline(
            d,
            "shade",
            &self.shade_layout,
            &self.shade_module,
            if key.half_rate { "vs_material" } else { "vs_full" },
            if key.half_rate { "fs_shade_half" } else { "fs_shade" },
            if key.half_rate { SHADING_SAMPLES_FORMAT } else { HDR_FORMAT },
            Some(depth),
            &constants,
        );
        self.shade.insert(key, p);
    }

    /// The shading pipeline of `key`, built by [`Pipelines::ensure_shade`].
    pub(super) fn shade(&self, key: ShadeKey) -> &wgpu::RenderPipeline {
        &self.shade[&key]
    }

    /// Build the post pipeline of (`entry`, `key`) unless it exists.
    pub(super) fn ensure_post(&mut self, d: &wgpu::Device, entry: PostEntry, key: PostKey) {
        if self.post.contains_key(&(entry, key)) {
            return;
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
        let p = screen_pipeline(
            d,
            entry.name(),
            &self.post_layout,
            &self.post_module,
            "vs_full",
            entry.name(),
            // fs_resample writes radiance; the others write storage buffers.
            if entry == PostEntry::Resample { HDR_FORMAT } else { POST_TARGET_FORMAT },
            None,
            &constants,
        );
        self.post.insert((entry, key), p);
    }

    /// The post pipeline of (`entry`, `key`), built by [`Pipelines::ensure_post`].
    pub(super) fn post(&self, entry: PostEntry, key: PostKey) -> &wgpu::RenderPipeline {
        &self.post[&(entry, key)]
    }
}

/// The classify pass of half-rate shading: a material code per shading pixel (depth), and
/// with an image background the background's shading samples.
fn classify_pipeline(
    d: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    image: bool,
) -> wgpu::RenderPipeline {
    let write_mask = if image { wgpu::ColorWrites::ALL } else { wgpu::ColorWrites::empty() };
    d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("classify"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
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
            module,
            entry_point: Some(if image { "fs_classify" } else { "fs_classify_code" }),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState { format: SHADING_SAMPLES_FORMAT, blend: None, write_mask })],
        }),
        multiview_mask: None,
        cache: None,
    })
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
    let attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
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
