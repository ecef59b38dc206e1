//! The forward renderer: meshes uploaded once, drawn with metallic-roughness PBR under point
//! lights (a ring light is N of them around the lens), into colour, camera-z depth (mm) and
//! object-id targets, read back exactly.
//!
//! Projection is built from the intrinsics so that a camera-frame point lands on the pixel
//! `Camera::project` gives (OpenCV convention, principal point anywhere, fx != fy).

use bytemuck::{Pod, Zeroable};
use glam::{DMat4, DVec3, Mat4};
use wgpu::util::DeviceExt;

use super::{GpuContext, GpuError, Readback};
use crate::camera::Camera;
use crate::mesh::Mesh;
use crate::pose::Isometry3;

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_MM_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const ZBUF_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
const MAX_LIGHTS: usize = 32;

/// The clip-space matrix of a pinhole camera for wgpu (NDC y up, depth 0..1), from OpenCV
/// intrinsics: pixel centre (u, v) maps to framebuffer position (u + 0.5, v + 0.5).
pub fn clip_from_cam(cam: &Camera, near: f64, far: f64) -> DMat4 {
    let (w, h) = (cam.width as f64, cam.height as f64);
    let a = far / (far - near);
    // Rows of the matrix, written as columns for glam.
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

/// A point light in the camera frame.
#[derive(Debug, Clone, Copy)]
pub struct PointLight {
    /// Position, camera frame, mm.
    pub position: DVec3,
    /// Linear RGB radiant intensity; irradiance at distance d mm is `intensity / d^2`.
    pub intensity: [f32; 3],
}

impl PointLight {
    /// A ring light: `n` lights on a circle of `radius` mm around the optical axis, `offset`
    /// mm in front of the lens, sharing `total` intensity.
    pub fn ring(n: usize, radius: f64, offset: f64, total: [f32; 3]) -> Vec<PointLight> {
        let k = 1.0 / n.max(1) as f32;
        (0..n)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / n as f64;
                PointLight {
                    position: DVec3::new(radius * t.cos(), radius * t.sin(), offset),
                    intensity: [total[0] * k, total[1] * k, total[2] * k],
                }
            })
            .collect()
    }
}

/// Surface parameters of one drawn object (glTF metallic-roughness).
#[derive(Debug, Clone, Copy)]
pub struct PbrMaterial {
    /// Linear base colour (for metals: F0).
    pub base_color: [f32; 3],
    /// Metalness 0..1.
    pub metallic: f32,
    /// Perceptual roughness 0..1.
    pub roughness: f32,
}

impl PbrMaterial {
    /// As-built Ti-64: F0 about (0.54, 0.50, 0.45), fully metallic, rough.
    pub const TI64: PbrMaterial = PbrMaterial { base_color: [0.54, 0.50, 0.45], metallic: 1.0, roughness: 0.45 };
}

/// A mesh on the GPU: uploaded once, drawn in many frames.
pub struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// One object of a frame.
#[derive(Clone, Copy)]
pub struct DrawObject<'a> {
    /// The uploaded mesh.
    pub mesh: &'a GpuMesh,
    /// Where the model sits in the camera frame.
    pub cam_from_model: Isometry3,
    /// Its surface.
    pub material: PbrMaterial,
    /// Its id in the id image (0 is the background; use 1, 2, ...).
    pub id: u32,
}

/// A frame's lighting and background.
#[derive(Debug, Clone)]
pub struct Lighting {
    /// Point lights, camera frame (at most 32).
    pub lights: Vec<PointLight>,
    /// Ambient radiance (linear RGB).
    pub ambient: [f32; 3],
    /// Background colour (linear RGB).
    pub background: [f32; 3],
}

/// A rendered frame, read back.
pub struct Frame {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// sRGB-encoded RGBA8, row-major from the top-left pixel.
    pub color: Vec<u8>,
    /// Camera-frame z of the visible surface, mm; 0 where nothing was drawn.
    pub depth_mm: Vec<f32>,
    /// Id of the visible object per pixel; 0 for the background.
    pub ids: Vec<u32>,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LightU {
    position: [f32; 4],
    color: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FrameU {
    clip_from_cam: [[f32; 4]; 4],
    ambient: [f32; 4],
    light_count: [u32; 4],
    lights: [LightU; MAX_LIGHTS],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ObjectU {
    cam_from_model: [[f32; 4]; 4],
    base_color: [f32; 4],
    params: [f32; 4],
    id: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
}

struct Targets {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    depth_mm: wgpu::Texture,
    ids: wgpu::Texture,
    zbuf_view: wgpu::TextureView,
    color_rb: Readback,
    depth_rb: Readback,
    id_rb: Readback,
}

/// Owns the device, the pipeline and the per-size targets that frames reuse.
pub struct Renderer {
    ctx: GpuContext,
    pipeline: wgpu::RenderPipeline,
    frame_buf: wgpu::Buffer,
    frame_bg: wgpu::BindGroup,
    object_bgl: wgpu::BindGroupLayout,
    object_buf: wgpu::Buffer,
    object_bg: wgpu::BindGroup,
    object_stride: u64,
    object_capacity: usize,
    targets: Option<Targets>,
}

impl Renderer {
    /// Create the device and pipeline.
    pub fn new() -> Result<Self, GpuError> {
        let ctx = GpuContext::new()?;
        let device = &ctx.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("pbr"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let uniform_entry = |dynamic: bool| wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: dynamic,
                min_binding_size: None,
            },
            count: None,
        };
        let frame_bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[uniform_entry(false)],
        });
        let object_bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("object"),
            entries: &[uniform_entry(true)],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("pbr"),
            bind_group_layouts: &[Some(&frame_bgl), Some(&object_bgl)],
            immediate_size: 0,
        });
        let attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("pbr"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attrs,
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None, // open CAD meshes show their inside; the depth test resolves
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
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[target(COLOR_FORMAT), target(DEPTH_MM_FORMAT), target(ID_FORMAT)],
            }),
            multiview_mask: None,
            cache: None,
        });
        let frame_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame"),
            size: std::mem::size_of::<FrameU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let frame_bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &frame_bgl,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: frame_buf.as_entire_binding() }],
        });
        let align = device.limits().min_uniform_buffer_offset_alignment as u64;
        let object_stride = (std::mem::size_of::<ObjectU>() as u64).div_ceil(align) * align;
        let (object_buf, object_bg) = Self::object_buffer(device, &object_bgl, object_stride, 8);
        Ok(Self {
            ctx,
            pipeline,
            frame_buf,
            frame_bg,
            object_bgl,
            object_buf,
            object_bg,
            object_stride,
            object_capacity: 8,
            targets: None,
        })
    }

    fn object_buffer(
        device: &wgpu::Device,
        bgl: &wgpu::BindGroupLayout,
        stride: u64,
        capacity: usize,
    ) -> (wgpu::Buffer, wgpu::BindGroup) {
        let buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("objects"),
            size: stride * capacity as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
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

    /// The device context (adapter report, device, queue).
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Upload a mesh. Meshes without normals get crease-angle (30 degree) normals.
    pub fn upload(&self, mesh: &Mesh) -> GpuMesh {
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
        let verts: Vec<Vertex> = mesh
            .positions
            .iter()
            .zip(normals)
            .map(|(p, n)| Vertex { position: p.to_array(), normal: n.to_array() })
            .collect();
        let idx: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
        let device = &self.ctx.device;
        GpuMesh {
            vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vertices"),
                contents: bytemuck::cast_slice(&verts),
                usage: wgpu::BufferUsages::VERTEX,
            }),
            indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("indices"),
                contents: bytemuck::cast_slice(&idx),
                usage: wgpu::BufferUsages::INDEX,
            }),
            index_count: idx.len() as u32,
        }
    }

    fn ensure_targets(&mut self, width: u32, height: u32) {
        if self.targets.as_ref().is_some_and(|t| t.width == width && t.height == height) {
            return;
        }
        let device = &self.ctx.device;
        let tex = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let u = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let zbuf = tex("zbuf", ZBUF_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        self.targets = Some(Targets {
            width,
            height,
            color: tex("color", COLOR_FORMAT, u),
            depth_mm: tex("depth_mm", DEPTH_MM_FORMAT, u),
            ids: tex("ids", ID_FORMAT, u),
            zbuf_view: zbuf.create_view(&Default::default()),
            color_rb: Readback::new(&self.ctx, width, height, 4),
            depth_rb: Readback::new(&self.ctx, width, height, 4),
            id_rb: Readback::new(&self.ctx, width, height, 4),
        });
    }

    /// Draw one frame and read it back. The camera must be distortion-free (lens distortion
    /// resampling is not implemented yet, and refusing beats rendering wrong labels).
    pub fn render(&mut self, cam: &Camera, objects: &[DrawObject], lighting: &Lighting) -> Result<Frame, GpuError> {
        if !cam.distortion.is_identity() {
            return Err(GpuError::Operation(
                "this renderer draws distortion-free cameras only so far; undistort the calibration first".into(),
            ));
        }
        if lighting.lights.len() > MAX_LIGHTS {
            return Err(GpuError::Operation(format!("{} lights; at most {MAX_LIGHTS}", lighting.lights.len())));
        }
        self.ensure_targets(cam.width, cam.height);
        // Near and far planes from the objects' extents would be tighter; these keep f32
        // depth-buffer precision well below 0.01 mm at photogrammetry distances.
        let clip = clip_from_cam(cam, 1.0, 1.0e5).as_mat4();
        let mut fu = FrameU {
            clip_from_cam: clip.to_cols_array_2d(),
            ambient: [lighting.ambient[0], lighting.ambient[1], lighting.ambient[2], 0.0],
            light_count: [lighting.lights.len() as u32, 0, 0, 0],
            lights: [LightU::zeroed(); MAX_LIGHTS],
        };
        for (dst, l) in fu.lights.iter_mut().zip(&lighting.lights) {
            let p = l.position.as_vec3();
            *dst = LightU { position: [p.x, p.y, p.z, 1.0], color: [l.intensity[0], l.intensity[1], l.intensity[2], 0.0] };
        }
        self.ctx.queue.write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&fu));
        if objects.len() > self.object_capacity {
            self.object_capacity = objects.len().next_power_of_two();
            (self.object_buf, self.object_bg) =
                Self::object_buffer(&self.ctx.device, &self.object_bgl, self.object_stride, self.object_capacity);
        }
        let mut staging = vec![0u8; self.object_stride as usize * objects.len()];
        for (i, o) in objects.iter().enumerate() {
            let m = o.material;
            let u = ObjectU {
                cam_from_model: Mat4::from(o.cam_from_model.to_mat4().as_mat4()).to_cols_array_2d(),
                base_color: [m.base_color[0], m.base_color[1], m.base_color[2], 1.0],
                params: [m.metallic, m.roughness, 0.0, 0.0],
                id: [o.id, 0, 0, 0],
            };
            let at = i * self.object_stride as usize;
            staging[at..at + std::mem::size_of::<ObjectU>()].copy_from_slice(bytemuck::bytes_of(&u));
        }
        if !staging.is_empty() {
            self.ctx.queue.write_buffer(&self.object_buf, 0, &staging);
        }
        let t = self.targets.as_ref().expect("targets");
        let views = [
            t.color.create_view(&Default::default()),
            t.depth_mm.create_view(&Default::default()),
            t.ids.create_view(&Default::default()),
        ];
        let bg = lighting.background;
        let clears = [
            wgpu::Color { r: bg[0] as f64, g: bg[1] as f64, b: bg[2] as f64, a: 1.0 },
            wgpu::Color::TRANSPARENT,
            wgpu::Color::TRANSPARENT,
        ];
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let attachments: Vec<Option<wgpu::RenderPassColorAttachment>> = views
                .iter()
                .zip(clears)
                .map(|(view, c)| {
                    Some(wgpu::RenderPassColorAttachment {
                        view,
                        resolve_target: None,
                        depth_slice: None,
                        ops: wgpu::Operations { load: wgpu::LoadOp::Clear(c), store: wgpu::StoreOp::Store },
                    })
                })
                .collect();
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("pbr"),
                color_attachments: &attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &t.zbuf_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.frame_bg, &[]);
            for (i, o) in objects.iter().enumerate() {
                pass.set_bind_group(1, &self.object_bg, &[(i as u64 * self.object_stride) as u32]);
                pass.set_vertex_buffer(0, o.mesh.vertices.slice(..));
                pass.set_index_buffer(o.mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..o.mesh.index_count, 0, 0..1);
            }
        }
        t.color_rb.record(&mut enc, &t.color, wgpu::TextureAspect::All);
        t.depth_rb.record(&mut enc, &t.depth_mm, wgpu::TextureAspect::All);
        t.id_rb.record(&mut enc, &t.ids, wgpu::TextureAspect::All);
        self.ctx.queue.submit([enc.finish()]);
        let color = t.color_rb.read(&self.ctx)?;
        let depth_mm = bytemuck::cast_slice(&t.depth_rb.read(&self.ctx)?).to_vec();
        let ids = bytemuck::cast_slice(&t.id_rb.read(&self.ctx)?).to_vec();
        Ok(Frame { width: t.width, height: t.height, color, depth_mm, ids })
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
