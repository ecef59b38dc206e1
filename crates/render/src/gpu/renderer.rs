//! The renderer: owns the device, the pipelines and the targets frames reuse.
//!
//! A frame is drawn in the undistorted pinhole view of the camera ([`UndistortedView`]),
//! with 2x2 samples per output pixel for anti-aliased colour. Passes, all in one
//! submission: optional shadow passes (light 0's, and each point light's with
//! `point_shadows`); one geometry pass that writes the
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

use super::frame::{DrawTable, FrameBindings, FramePlan};
use super::passes::{self, FrameRefs};
use super::pipelines::{Layouts, Pipelines, PostEntry};
use super::profiling::PassTimer;
use super::readback::{Frame, FrameTicket, StagingLayout, copy_outputs};
use super::resources::{Fallbacks, GpuMaterial, GpuMesh, MaterialDesc, MaterialVariant, Samplers, Uploads};
use super::scene::{Background, RenderOptions, Scene};
use super::targets::{Shadow, Targets};
use super::uniforms;
use super::{GpuContext, GpuError};
use crate::mesh::Mesh;

/// Owns the device, pipelines and reusable GPU resources.
pub struct Renderer {
    ctx: GpuContext,
    layouts: Layouts,
    pipelines: Pipelines,
    /// The samplers and fallback textures uploads bind.
    uploads: Uploads,
    /// Per-frame uniform buffers and the bind groups over them.
    bindings: FrameBindings,
    shadow: Shadow,
    /// The targets of the last (camera, anti-aliasing) configuration.
    targets: Option<Targets>,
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

impl Renderer {
    /// Create the device and every pipeline.
    pub fn new() -> Result<Self, GpuError> {
        let ctx = GpuContext::new()?;
        let d = &ctx.device;
        let layouts = Layouts::new(d);
        let mut pipelines = Pipelines::new(d, &layouts);
        let samplers = Samplers::new(d);
        let fallbacks = Fallbacks::new(&ctx);
        let shadow = Shadow::new(d, 1, 1);
        let bindings = FrameBindings::new(&ctx, &layouts, &samplers, &fallbacks, &shadow);
        // The common cases, so that a first frame does not pay for their compilation.
        for triplanar in [false, true] {
            let kind = super::pipelines::MaterialKind { uv_texture: false, triplanar };
            let key = super::pipelines::ShadeKey { kind, shadows: true, stochastic: true, half_rate: true };
            pipelines.ensure_shade(d, key);
        }
        let uploads = Uploads { samplers, fallbacks };
        Ok(Self {
            ctx,
            layouts,
            pipelines,
            uploads,
            bindings,
            shadow,
            targets: None,
            staging_pool: Vec::new(),
            id: NEXT_RENDERER.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            pass_timing: false,
            last_pass_ms: Vec::new(),
        })
    }

    /// The device context (adapter report, device, queue).
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Upload a material (textures with mip chains); reuse it across frames and meshes.
    pub fn upload_material(&self, desc: &MaterialDesc) -> Result<GpuMaterial, GpuError> {
        self.uploads.upload_material(&self.ctx, &self.layouts.material, desc)
    }

    /// A material that shares `base`'s textures with its roughness and map texel size scaled
    /// (cheap: no texture upload); refuses factors that are not positive.
    pub fn material_variant(&self, base: &GpuMaterial, v: MaterialVariant) -> Result<GpuMaterial, GpuError> {
        self.uploads.material_variant(&self.ctx, &self.layouts.material, base, v)
    }

    /// Upload a mesh with its own materials. Meshes without normals get crease-angle
    /// (30 degree) normals, so CAD edges stay sharp.
    pub fn upload(&self, mesh: &Mesh) -> Result<GpuMesh, GpuError> {
        self.uploads.upload_mesh(&self.ctx, &self.layouts.material, mesh)
    }

    /// Profiling: submit and wait for each stage of the following frames on its own and
    /// record its wall time ([`Renderer::last_pass_ms`]). Frames stay identical but lose
    /// all overlap, so leave it off outside profiling.
    pub fn set_pass_timing(&mut self, on: bool) {
        self.pass_timing = on;
    }

    /// With pass timing on, the stages of the last submitted frame and their wall times, ms:
    /// prepare (uniforms and recording), then the passes in order (shadow, background,
    /// g-buffer, classify, shade, resolve, defocus, blur, post; a pass the frame leaves out
    /// takes about 0), then copies (with the instance masks).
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
    ///
    /// Everything asked is checked first ([`GpuError::Invalid`], nothing changed or
    /// submitted); then the resources the frame needs are made, the frame is planned, its
    /// uniforms written and its passes recorded in order.
    pub fn submit(&mut self, scene: &Scene, opts: &RenderOptions) -> Result<FrameTicket, GpuError> {
        // Validate.
        opts.validate()?;
        scene.validate()?;
        uniforms::check_focus(&scene.camera, &opts.sensor)?;
        let table = DrawTable::new(scene)?;
        let view = match &self.targets {
            Some(t) if t.fit(&scene.camera, opts) => None,
            _ => Some(Targets::plan_view(&self.ctx, &scene.camera, opts)?),
        };

        // Resources: targets, shadow map, background image, buffer room, pipelines.
        let d = &self.ctx.device;
        if let Some(view) = view {
            let t = Targets::new(
                &self.ctx,
                &self.layouts,
                &self.uploads.samplers,
                &self.bindings,
                &scene.camera,
                opts,
                view,
            );
            self.targets = Some(t);
        }
        let order = uniforms::shading_order(scene);
        let shadows = uniforms::shadow_frusta(scene, &order, opts)?;
        if shadows.iter().any(Option::is_some) && !self.shadow.fits(opts.shadow_map_size, shadows.len()) {
            self.shadow = Shadow::new(d, opts.shadow_map_size, shadows.len() as u32);
            self.bindings.set_shadow_map(d, &self.layouts, &self.uploads.samplers, &self.shadow);
        }
        if let Background::Image(img) = &scene.background {
            self.bindings.set_background(&self.ctx, &self.layouts, &self.uploads.samplers, img);
        }
        let targets = self.targets.as_mut().expect("targets made above");
        if self.bindings.reserve(d, &self.layouts, scene.objects.len(), table.draws.len()) {
            targets.shade_bg = self.bindings.shade_group(d, &self.layouts, &targets.dis_view, &targets.uvs_view);
        }
        let plan = FramePlan::new(scene, opts, table, targets, shadows);
        for key in &plan.shade {
            self.pipelines.ensure_shade(d, *key);
        }
        self.pipelines.ensure_post(d, PostEntry::Post, plan.post);
        self.pipelines.ensure_post(d, PostEntry::Resample, plan.resample);
        self.pipelines.ensure_post(d, PostEntry::Ids, plan.ids);
        let t = self.targets.as_ref().expect("targets made above");

        // Uniforms.
        let q = &self.ctx.queue;
        let view_cam = &t.view.camera;
        let fu = uniforms::frame_uniform(scene, &order, view_cam, &plan.shadows, self.shadow.size);
        q.write_buffer(&self.bindings.frame_buf, 0, bytemuck::bytes_of(&fu));
        q.write_buffer(&t.post_buf, 0, bytemuck::bytes_of(&uniforms::post_uniform(scene, opts, &t.view)));
        let half_rate = t.half.is_some();
        if plan.defocus {
            // The defocus runs on the radiance: the view, or its 2 x 2 blocks at half rate.
            let px_per_output = (t.view.supersample / if half_rate { 2.0 } else { 1.0 }) as f32;
            let u = uniforms::defocus_uniform(&scene.camera, &opts.sensor, px_per_output);
            q.write_buffer(&self.bindings.defocus_buf, 0, bytemuck::bytes_of(&u));
        }
        if plan.blur {
            // Applied to the radiance resampled into output pixels (cheaper than in the
            // supersampled view; the resampling tent is narrow next to any blur worth asking).
            let k = uniforms::blur_kernel(opts.sensor.blur_sigma);
            q.write_buffer(&self.bindings.blur_buf, 0, bytemuck::bytes_of(&k));
        }
        self.bindings.write_objects(q, scene, &plan.table);
        q.write_buffer(&self.bindings.pass_buf, 0, bytemuck::bytes_of(&uniforms::pass_uniform(view_cam, half_rate)));

        // Passes.
        let f = FrameRefs {
            scene,
            plan: &plan,
            pipelines: &self.pipelines,
            bindings: &self.bindings,
            targets: t,
            shadow: &self.shadow,
        };
        let mut enc = d.create_command_encoder(&Default::default());
        let mut timer = PassTimer::new(self.pass_timing);
        timer.mark("prepare", &mut enc, &self.ctx)?;
        for (name, encode) in passes::ORDER {
            encode(&mut enc, &f);
            timer.mark(name, &mut enc, &self.ctx)?;
        }
        let (w, h) = (scene.camera.width, scene.camera.height);
        let s = &opts.sensor;
        let layout = StagingLayout::new(w, h, s.bit_depth, opts.normals, plan.instance_ids.len());
        let staging = match self.staging_pool.iter().position(|b| b.size() == layout.size) {
            Some(i) => self.staging_pool.swap_remove(i),
            None => d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("frame staging"),
                size: layout.size,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            }),
        };
        copy_outputs(&mut enc, &t.out, &staging, &layout);
        passes::instance::encode(&mut enc, &f, &staging, &layout);
        let submission = self.ctx.queue.submit([enc.finish()]);
        if let Some(marks) = timer.finish("copies", &self.ctx)? {
            self.last_pass_ms = marks;
        }

        // Readback.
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
            instance_ids: plan.instance_ids,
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
        let frame = ticket.decode()?;
        ticket.staging.unmap();
        // Keep a few staging buffers for the next frames.
        if self.staging_pool.len() < 4 {
            self.staging_pool.push(ticket.staging);
        }
        Ok(frame)
    }
}
