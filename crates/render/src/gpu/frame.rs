//! Frame building: the per-frame uniform buffers and bind groups (grown on demand), the
//! draw table, and the plan of a frame (which passes run, with which pipeline keys, over
//! which rectangle).

use std::sync::Arc;

use glam::{DVec2, DVec3};
use photopose_io::Invalid;

use super::binding::res_view;
use super::buffer_types::{DrawU, FrameU, ObjectU, PassU};
use super::pipelines::{Layouts, PostKey, ShadeKey};
use super::resources::{Fallbacks, GpuMaterial, Samplers, upload_mipmapped};
use super::scene::{Background, RenderOptions, Scene};
use super::targets::{Shadow, Targets};
use super::uniforms::{NEAR_MM, ShadowFrustum};
use super::{GpuContext, GpuError};
use crate::camera::Camera;
use crate::pose::Isometry3;

/// At most this many materials in one frame (the stencil is 8 bits).
pub(super) const MAX_MATERIALS: usize = 255;
/// At most this many draws (object groups) in one frame (the G-buffer's slot has 10 bits).
pub(super) const MAX_DRAWS: usize = 1023;

/// The uniform and storage buffers every frame rewrites, and the bind groups over them.
pub(super) struct FrameBindings {
    /// Frame uniforms ([`FrameU`]).
    pub(super) frame_buf: wgpu::Buffer,
    /// Group 0 of the scene and shading passes, with the shadow maps.
    pub(super) frame_bg: wgpu::BindGroup,
    /// The shadow pass cannot bind the map it writes: this frame group has a dummy map.
    pub(super) frame_bg_shadow: wgpu::BindGroup,
    /// Per-object uniforms ([`ObjectU`]) at `object_stride`, bound with dynamic offsets.
    pub(super) object_buf: wgpu::Buffer,
    pub(super) object_bg: wgpu::BindGroup,
    pub(super) object_stride: u64,
    object_capacity: usize,
    /// The frame's draw table (storage, [`DrawU`]).
    pub(super) draws_buf: wgpu::Buffer,
    draws_capacity: usize,
    /// The draw table as the post passes bind it (group 1).
    pub(super) post_draws_bg: wgpu::BindGroup,
    /// The shading passes' uniforms ([`PassU`]).
    pub(super) pass_buf: wgpu::Buffer,
    /// Defocus uniforms.
    pub(super) defocus_buf: wgpu::Buffer,
    /// Blur uniforms of the x pass.
    pub(super) blur_buf: wgpu::Buffer,
    /// The classify pass's background group for colour backgrounds (a dummy image).
    pub(super) no_background: wgpu::BindGroup,
    /// The last background image, uploaded, and its bind group.
    pub(super) background: Option<(Arc<image::RgbaImage>, wgpu::BindGroup)>,
}

impl FrameBindings {
    pub(super) fn new(
        ctx: &GpuContext,
        layouts: &Layouts,
        samplers: &Samplers,
        fallbacks: &Fallbacks,
        shadow: &Shadow,
    ) -> Self {
        let d = &ctx.device;
        let uniform = |label, size: usize| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let frame_buf = uniform("frame", std::mem::size_of::<FrameU>());
        let align = d.limits().min_uniform_buffer_offset_alignment as u64;
        let object_stride = (std::mem::size_of::<ObjectU>() as u64).div_ceil(align) * align;
        let (object_buf, object_bg) = object_buffer(d, &layouts.object, object_stride, 16);
        let draws_buf = draws_buffer(d, 16);
        let no_background = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("no background image"),
            layout: &layouts.background,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: res_view(&fallbacks.white) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&samplers.linear) },
            ],
        });
        Self {
            frame_bg: frame_group(d, &layouts.frame, &frame_buf, &shadow.view, &samplers.shadow),
            frame_bg_shadow: frame_group(d, &layouts.frame, &frame_buf, &Shadow::new(d, 1, 1).view, &samplers.shadow),
            frame_buf,
            object_buf,
            object_bg,
            object_stride,
            object_capacity: 16,
            post_draws_bg: draws_group(d, &layouts.post_draws, &draws_buf),
            draws_buf,
            draws_capacity: 16,
            pass_buf: uniform("shading pass", std::mem::size_of::<PassU>()),
            defocus_buf: uniform("defocus", 16),
            blur_buf: uniform("blur", 16),
            no_background,
            background: None,
        }
    }

    /// Bind a new shadow map.
    pub(super) fn set_shadow_map(&mut self, d: &wgpu::Device, layouts: &Layouts, samplers: &Samplers, shadow: &Shadow) {
        self.frame_bg = frame_group(d, &layouts.frame, &self.frame_buf, &shadow.view, &samplers.shadow);
    }

    /// Room for `objects` objects and `draws` draws. True when the draw table's buffer was
    /// replaced: the shading groups that bind it ([`FrameBindings::shade_group`]) must be
    /// made again.
    pub(super) fn reserve(&mut self, d: &wgpu::Device, layouts: &Layouts, objects: usize, draws: usize) -> bool {
        if objects > self.object_capacity {
            self.object_capacity = objects.next_power_of_two();
            (self.object_buf, self.object_bg) =
                object_buffer(d, &layouts.object, self.object_stride, self.object_capacity);
        }
        if draws <= self.draws_capacity {
            return false;
        }
        self.draws_capacity = draws.next_power_of_two();
        self.draws_buf = draws_buffer(d, self.draws_capacity);
        self.post_draws_bg = draws_group(d, &layouts.post_draws, &self.draws_buf);
        true
    }

    /// The shading passes' inputs: pass uniforms, G-buffer targets, the draw table.
    pub(super) fn shade_group(
        &self,
        d: &wgpu::Device,
        layouts: &Layouts,
        dis: &wgpu::TextureView,
        uvs: &wgpu::TextureView,
    ) -> wgpu::BindGroup {
        d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("shade"),
            layout: &layouts.shade,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.pass_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 4, resource: res_view(dis) },
                wgpu::BindGroupEntry { binding: 5, resource: res_view(uvs) },
                wgpu::BindGroupEntry { binding: 6, resource: self.draws_buf.as_entire_binding() },
            ],
        })
    }

    /// Upload a background image unless it is the last one.
    pub(super) fn set_background(
        &mut self,
        ctx: &GpuContext,
        layouts: &Layouts,
        samplers: &Samplers,
        img: &Arc<image::RgbaImage>,
    ) {
        if self.background.as_ref().is_some_and(|(i, _)| Arc::ptr_eq(i, img)) {
            return;
        }
        let view = upload_mipmapped(
            ctx,
            "background",
            wgpu::TextureFormat::Rgba8UnormSrgb,
            &[img.as_raw()],
            img.width(),
            img.height(),
            4,
            false,
        );
        let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("background"),
            layout: &layouts.background,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&view) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&samplers.linear) },
            ],
        });
        self.background = Some((img.clone(), bg));
    }

    /// Write the objects' uniforms and the draw table.
    pub(super) fn write_objects(&self, q: &wgpu::Queue, scene: &Scene, table: &DrawTable) {
        if scene.objects.is_empty() {
            return;
        }
        let mut staging = vec![0u8; self.object_stride as usize * scene.objects.len()];
        for (i, o) in scene.objects.iter().enumerate() {
            let cam_from_model = scene.cam_from_world * o.world_from_model;
            let u =
                ObjectU { cam_from_model: cam_from_model.to_mat4().as_mat4().to_cols_array_2d(), id: [o.id, 0, 0, 0] };
            let at = i * self.object_stride as usize;
            staging[at..at + std::mem::size_of::<ObjectU>()].copy_from_slice(bytemuck::bytes_of(&u));
        }
        q.write_buffer(&self.object_buf, 0, &staging);
        q.write_buffer(&self.draws_buf, 0, bytemuck::cast_slice(&table.draws));
    }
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

fn draws_buffer(d: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
    d.create_buffer(&wgpu::BufferDescriptor {
        label: Some("draws"),
        size: (std::mem::size_of::<DrawU>() * capacity) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// The post passes' view of the draw table (object ids by slot).
fn draws_group(d: &wgpu::Device, layout: &wgpu::BindGroupLayout, draws: &wgpu::Buffer) -> wgpu::BindGroup {
    d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("post draws"),
        layout,
        entries: &[wgpu::BindGroupEntry { binding: 0, resource: draws.as_entire_binding() }],
    })
}

fn frame_group(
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

/// The draw table: one slot per (object, material group), and the frame's distinct
/// materials.
pub(super) struct DrawTable<'a> {
    pub(super) materials: Vec<&'a GpuMaterial>,
    pub(super) draws: Vec<DrawU>,
}

impl<'a> DrawTable<'a> {
    /// The table of `scene`; refuses more draws or materials than one frame holds.
    pub(super) fn new(scene: &Scene<'a>) -> Result<Self, GpuError> {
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
                    material: index as u32,
                    object_id: o.id,
                    _pad: [0; 2],
                });
            }
        }
        if draws.len() > MAX_DRAWS {
            let message = format!(
                "{} draws (objects times their material groups) in one frame; at most {MAX_DRAWS}",
                draws.len()
            );
            return Err(Invalid::new("objects", message).into());
        }
        if materials.len() > MAX_MATERIALS {
            let message = format!("{} materials in one frame; at most {MAX_MATERIALS}", materials.len());
            return Err(Invalid::new("materials", message).into());
        }
        Ok(Self { materials, draws })
    }
}

/// What a frame's passes do: decided from the scene, the options and the targets before
/// anything is recorded.
pub(super) struct FramePlan<'a> {
    pub(super) table: DrawTable<'a>,
    /// The shadow frusta, one per shadow-map layer (`uniforms::shadow_frusta`; `None`: the
    /// layer is not drawn).
    pub(super) shadows: Vec<Option<ShadowFrustum>>,
    /// The shading pipeline of each of the table's materials.
    pub(super) shade: Vec<ShadeKey>,
    /// The post pass, the resampling before the optical blur, and the instance masks.
    pub(super) post: PostKey,
    pub(super) resample: PostKey,
    pub(super) ids: PostKey,
    /// Some material samples a UV texture: the G-buffer writes UVs.
    pub(super) uvs: bool,
    pub(super) defocus: bool,
    pub(super) blur: bool,
    /// A colour background as half floats (half-rate shading's clear values).
    pub(super) background_half: Option<[half::f16; 3]>,
    /// Half rate: the rectangle of 2 x 2 blocks the block passes (classify, shade,
    /// resolve) run over, `None` for none; see [`object_blocks`].
    pub(super) blocks: Option<[u32; 4]>,
    /// The objects whose full-silhouette masks are drawn.
    pub(super) instance_ids: Vec<u32>,
}

impl<'a> FramePlan<'a> {
    pub(super) fn new(
        scene: &Scene,
        opts: &RenderOptions,
        table: DrawTable<'a>,
        targets: &Targets,
        shadows: Vec<Option<ShadowFrustum>>,
    ) -> Self {
        let half_rate = targets.half.is_some();
        let supersampled = targets.view.supersample >= 1.5;
        let table_lookup = !scene.camera.distortion.is_identity();
        let s = &opts.sensor;
        let post = PostKey {
            table: table_lookup,
            resolved: half_rate,
            tent: supersampled && !half_rate,
            noise: s.noise,
            grey: s.grey,
            srgb: s.srgb,
            wide: s.bit_depth > 8,
            normals: opts.normals,
            blurred: s.blur_sigma > 0.0,
        };
        let resample = PostKey { table: table_lookup, resolved: half_rate, tent: post.tent, ..PostKey::default() };
        let ids = PostKey { table: table_lookup, ..PostKey::default() };
        let shade = table
            .materials
            .iter()
            .map(|m| ShadeKey {
                kind: m.kind,
                shadows: shadows.iter().any(Option::is_some),
                stochastic: supersampled,
                half_rate,
            })
            .collect();
        let uvs = table.materials.iter().any(|m| m.kind.uv_texture);
        // Half rate: the classify pass writes the background and the material codes of the
        // shading samples, which the material passes then test with Equal. With a colour
        // background the block passes run only over the blocks the objects can reach; the
        // rest of the view keeps the background the targets are cleared to. An image
        // background is written by the classify pass, over the whole view.
        let background_half = match &scene.background {
            Background::Color(c) => Some(c.map(half::f16::from_f32)),
            Background::Image(_) => None,
        };
        let view_cam = &targets.view.camera;
        let blocks = match (half_rate, background_half) {
            (true, Some(_)) => {
                let objects = scene
                    .objects
                    .iter()
                    .map(|o| (scene.cam_from_world * o.world_from_model, o.mesh.bbox, o.mesh.sphere));
                Some(object_blocks(view_cam, objects)).filter(|b| b[2] > 0 && b[3] > 0)
            }
            (true, None) => Some([0, 0, view_cam.width.div_ceil(2), view_cam.height.div_ceil(2)]),
            (false, _) => None,
        };
        let instance_ids = if opts.instance_masks {
            scene
                .objects
                .iter()
                .map(|o| o.id)
                .filter(|id| opts.instance_mask_only.is_none_or(|only| only == *id))
                .collect()
        } else {
            Vec::new()
        };
        Self {
            table,
            shadows,
            shade,
            post,
            resample,
            ids,
            uvs,
            defocus: s.f_number > 0.0,
            blur: s.blur_sigma > 0.0,
            background_half,
            blocks,
            instance_ids,
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::EulerAngles;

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
}
