//! The render targets of one (camera, anti-aliasing) configuration, the texture formats
//! they use, and the shadow map.

use photopose_io::Invalid;
use wgpu::util::DeviceExt;

use super::binding::res_view;
use super::buffer_types::PostU;
use super::frame::FrameBindings;
use super::pipelines::Layouts;
use super::resources::Samplers;
use super::scene::RenderOptions;
use super::{GpuContext, GpuError};
use crate::camera::Camera;
use crate::lens::UndistortedView;

/// Radiance (alpha: camera depth, for the defocus).
pub(super) const HDR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
/// The G-buffer, 8 bytes per view sample: camera-z depth (f32 bits, mm); the draw slot (10
/// bits) and the smooth normal octahedral-encoded in two 11-bit unorms (about 1e-3 rad) in
/// one word (common.wgsl). Also the instance passes' id images (object id in y).
pub(super) const DIS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
/// UVs as f32: half floats cannot address single texels of large textures.
pub(super) const UV_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Float;
/// The shadow map.
pub(super) const SHADOW_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The view's depth buffer, with the stencil that holds each pixel's material (1 + index).
pub(super) const ZBUF_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth24PlusStencil8;
/// Half-rate shading samples: radiance, depth and draw slot, packed (shade.wgsl's
/// `pack_shading`).
pub(super) const SHADING_SAMPLES_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Uint;
/// Half-rate shading: each shading pixel's material, as a depth code (see shade.wgsl).
pub(super) const CLASS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Placeholder target of the post passes (their outputs are storage buffers).
pub(super) const POST_TARGET_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Uint;

/// The options that decide a configuration's targets.
#[derive(Clone, Copy, PartialEq, Debug)]
pub(super) struct TargetKey {
    msaa: u32,
    sample_shading: bool,
    /// The supersampling of a distorting camera (0 for a pinhole).
    supersample: f64,
}

impl TargetKey {
    fn new(camera: &Camera, opts: &RenderOptions) -> Self {
        let supersample = if camera.distortion.is_identity() { 0.0 } else { opts.supersample };
        Self { msaa: opts.msaa, sample_shading: opts.sample_shading, supersample }
    }
}

/// The post pass's output buffers, tightly packed per output pixel.
pub(super) struct PostOutputs {
    /// Colour: one word per pixel, two for more than 8 bits.
    pub(super) color: wgpu::Buffer,
    /// Camera-z depth, f32 mm.
    pub(super) depth: wgpu::Buffer,
    /// Visible object ids.
    pub(super) ids: wgpu::Buffer,
    /// Camera-frame normals (vec4 per pixel).
    pub(super) normals: wgpu::Buffer,
    /// One object's full-silhouette ids (the instance passes).
    pub(super) instance: wgpu::Buffer,
}

/// Textures and output buffers for one (camera, anti-aliasing) configuration.
pub(super) struct Targets {
    pub(super) camera: Camera,
    /// The options these targets were made for.
    pub(super) key: TargetKey,
    pub(super) view: UndistortedView,
    /// The radiance the post pass reads: the shading target, or with half-rate shading the
    /// resolved 2 x 2 blocks of the view.
    pub(super) hdr_view: wgpu::TextureView,
    /// Half-rate shading (MSAA without sample shading), one pixel per 2 x 2 block of the view.
    pub(super) half: Option<HalfRate>,
    pub(super) zbuf_view: wgpu::TextureView,
    pub(super) dis_view: wgpu::TextureView,
    pub(super) uvs_view: wgpu::TextureView,
    pub(super) inst_view: wgpu::TextureView,
    /// The post pass's output buffers.
    pub(super) out: PostOutputs,
    pub(super) post_buf: wgpu::Buffer,
    /// The shading passes' G-buffer inputs (rebuilt when the draw table grows).
    pub(super) shade_bg: wgpu::BindGroup,
    pub(super) post_target: wgpu::TextureView,
    pub(super) post_bg: wgpu::BindGroup,
    pub(super) post_dof_bg: wgpu::BindGroup,
    /// Defocused radiance, and the defocus pass's inputs.
    pub(super) dof_view: wgpu::TextureView,
    pub(super) dof_bg: wgpu::BindGroup,
    pub(super) post_inst_bg: wgpu::BindGroup,
    /// Optical blur at output resolution: the resampled radiance and that blurred along x
    /// (the post pass's binding 3; it blurs along y itself), and the blur pass's inputs.
    pub(super) out_radiance: [wgpu::TextureView; 2],
    pub(super) blur_bg: wgpu::BindGroup,
}

/// The targets of half-rate shading: shading samples, their material codes, and the
/// resolve pass's inputs.
pub(super) struct HalfRate {
    pub(super) shade_view: wgpu::TextureView,
    pub(super) class_view: wgpu::TextureView,
    pub(super) resolve_bg: wgpu::BindGroup,
}

/// The shadow maps: one layer per shadow-casting light (layer k: light k of the frame's
/// order, see `uniforms::shadow_frusta`).
pub(super) struct Shadow {
    pub(super) size: u32,
    /// The array the shading passes sample.
    pub(super) view: wgpu::TextureView,
    /// One view per layer, for the depth pass that writes it.
    pub(super) layers: Vec<wgpu::TextureView>,
}

impl Targets {
    /// Whether these targets were made for `camera` and the anti-aliasing of `opts`.
    pub(super) fn fit(&self, camera: &Camera, opts: &RenderOptions) -> bool {
        self.camera == *camera && self.key == TargetKey::new(camera, opts)
    }

    /// The view a camera is drawn in: supersampled 2x2 (or `supersample` for a distorting
    /// camera) when anti-aliasing is asked for. Refuses what the device cannot hold.
    pub(super) fn plan_view(
        ctx: &GpuContext,
        camera: &Camera,
        opts: &RenderOptions,
    ) -> Result<UndistortedView, GpuError> {
        let s = match (camera.distortion.is_identity(), opts.msaa == 4) {
            (true, true) => 2.0,
            (true, false) => 1.0,
            (false, true) => opts.supersample.max(2.0),
            (false, false) => opts.supersample,
        };
        let max_dim = ctx.device.limits().max_texture_dimension_2d;
        if camera.width.max(camera.height) > max_dim {
            let message = format!(
                "the camera's {}x{} image exceeds this device's 2D texture limit of {max_dim} px",
                camera.width, camera.height
            );
            return Err(Invalid::new("camera", message).into());
        }
        UndistortedView::plan(camera, s, max_dim)
            .map_err(|e| Invalid::new("camera", format!("the camera's undistorted view: {e}")).into())
    }

    /// Make the targets of `view` (from [`Targets::plan_view`]) for `camera`.
    pub(super) fn new(
        ctx: &GpuContext,
        layouts: &Layouts,
        samplers: &Samplers,
        frame: &FrameBindings,
        camera: &Camera,
        opts: &RenderOptions,
        view: UndistortedView,
    ) -> Self {
        let d = &ctx.device;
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
        let output = |label, bytes_per_pixel| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: n * bytes_per_pixel,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        };
        let out = PostOutputs {
            color: output("post output: colour", 8),
            depth: output("post output: depth", 4),
            ids: output("post output: ids", 4),
            normals: output("post output: normals", 16),
            instance: output("post output: instance ids", 4),
        };
        // Optical blur in output pixels: resampled radiance -> (along x) -> (along y, in post).
        let out_radiance = [0, 1].map(|_| v(tex("output radiance", HDR_FORMAT, ow, oh, rt)));
        let post_group = |ids: &wgpu::TextureView, hdr: &wgpu::TextureView, ids_out: &wgpu::Buffer| {
            let e = |binding, resource| wgpu::BindGroupEntry { binding, resource };
            d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("post"),
                layout: &layouts.post,
                entries: &[
                    e(0, post_buf.as_entire_binding()),
                    e(1, lut_buf.as_entire_binding()),
                    e(2, res_view(hdr)),
                    e(3, res_view(&out_radiance[1])),
                    e(4, res_view(ids)),
                    e(5, wgpu::BindingResource::Sampler(&samplers.linear)),
                    e(8, out.color.as_entire_binding()),
                    e(9, out.depth.as_entire_binding()),
                    e(10, ids_out.as_entire_binding()),
                    e(11, out.normals.as_entire_binding()),
                ],
            })
        };
        let dof_view = v(tex("defocused", HDR_FORMAT, rw, rh, rt));
        let dof_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("defocus"),
            layout: &layouts.defocus,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: frame.defocus_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(&hdr_view) },
            ],
        });
        let blur_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("blur"),
            layout: &layouts.blur,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: frame.blur_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(&out_radiance[0]) },
            ],
        });
        let post_bg = post_group(&dis_view, &hdr_view, &out.ids);
        let post_dof_bg = post_group(&dis_view, &dof_view, &out.ids);
        let post_inst_bg = post_group(&inst_view, &hdr_view, &out.instance);
        let shade_bg = frame.shade_group(d, layouts, &dis_view, &uvs_view);
        let half = half_rate.then(|| {
            let shade_view = v(tex("shading samples", SHADING_SAMPLES_FORMAT, rw, rh, rt));
            let class_view = v(tex("material codes", CLASS_FORMAT, rw, rh, U::RENDER_ATTACHMENT));
            let resolve_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("resolve"),
                layout: &layouts.resolve,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: res_view(&dis_view) },
                    wgpu::BindGroupEntry { binding: 1, resource: res_view(&shade_view) },
                    wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::Sampler(&samplers.gather) },
                ],
            });
            HalfRate { shade_view, class_view, resolve_bg }
        });
        Self {
            camera: *camera,
            key: TargetKey::new(camera, opts),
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
        }
    }
}

impl Shadow {
    /// `layers` shadow maps of `size` x `size`.
    pub(super) fn new(d: &wgpu::Device, size: u32, layers: u32) -> Self {
        let tex = d.create_texture(&wgpu::TextureDescriptor {
            label: Some("shadow maps"),
            size: wgpu::Extent3d { width: size, height: size, depth_or_array_layers: layers },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: SHADOW_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        });
        let view = tex.create_view(&wgpu::TextureViewDescriptor {
            dimension: Some(wgpu::TextureViewDimension::D2Array),
            ..Default::default()
        });
        let layers = (0..layers)
            .map(|layer| {
                tex.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer,
                    array_layer_count: Some(1),
                    ..Default::default()
                })
            })
            .collect();
        Self { size, view, layers }
    }

    /// Whether these maps are `size` px and hold `layers` layers or more.
    pub(super) fn fits(&self, size: u32, layers: usize) -> bool {
        self.size == size && self.layers.len() >= layers
    }
}
