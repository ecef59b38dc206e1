//! Reading GPU work back: a frame's outputs (its staging layout, the ticket of a frame in
//! flight, decoding into a [`Frame`]), and copying a texture back to the CPU without
//! wgpu's 256-byte row padding.

use super::targets::PostOutputs;
use super::{GpuContext, GpuError};

/// Bytes per row of a texture copy, rounded up to `COPY_BYTES_PER_ROW_ALIGNMENT` (256).
pub fn padded_bytes_per_row(width: u32, bytes_per_pixel: u32) -> u32 {
    let unpadded = width * bytes_per_pixel;
    unpadded.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// A reusable staging buffer for reading one texture of a fixed size and format.
pub struct Readback {
    buffer: wgpu::Buffer,
    width: u32,
    height: u32,
    bytes_per_pixel: u32,
    padded_bpr: u32,
}

impl Readback {
    /// A staging buffer for `width` x `height` texels of `bytes_per_pixel` bytes.
    pub fn new(ctx: &GpuContext, width: u32, height: u32, bytes_per_pixel: u32) -> Self {
        let padded_bpr = padded_bytes_per_row(width, bytes_per_pixel);
        let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_bpr as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Self { buffer, width, height, bytes_per_pixel, padded_bpr }
    }

    /// Record the copy of `texture` (mip 0, `aspect`) into the staging buffer.
    pub fn record(&self, encoder: &mut wgpu::CommandEncoder, texture: &wgpu::Texture, aspect: wgpu::TextureAspect) {
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_bpr),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d { width: self.width, height: self.height, depth_or_array_layers: 1 },
        );
    }

    /// Map the buffer (after the copy was submitted) and return tightly packed rows.
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<u8>, GpuError> {
        let pending = self.map();
        ctx.wait()?;
        self.take(pending)
    }

    /// Start mapping the buffer; several readbacks can be mapped, then waited for once
    /// with [`GpuContext::wait`], then collected with [`Readback::take`].
    pub fn map(&self) -> Pending {
        let (tx, rx) = std::sync::mpsc::channel();
        self.buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        Pending(rx)
    }

    /// Collect a mapped buffer (after the wait) as tightly packed rows, and unmap it.
    pub fn take(&self, pending: Pending) -> Result<Vec<u8>, GpuError> {
        pending
            .0
            .recv()
            .map_err(|e| GpuError::Operation(e.to_string()))?
            .map_err(|e| GpuError::Operation(e.to_string()))?;
        let row = (self.width * self.bytes_per_pixel) as usize;
        let mut out = Vec::with_capacity(row * self.height as usize);
        {
            let data = self.buffer.slice(..).get_mapped_range().map_err(|e| GpuError::Operation(e.to_string()))?;
            for y in 0..self.height as usize {
                let start = y * self.padded_bpr as usize;
                out.extend_from_slice(&data[start..start + row]);
            }
        }
        self.buffer.unmap();
        Ok(out)
    }
}

/// A buffer map in flight (see [`Readback::map`]).
pub struct Pending(std::sync::mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>);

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

/// A frame submitted by [`Renderer::submit`], read back by [`Renderer::collect`]. It owns
/// its staging buffer, so several frames can be in flight; dropping it discards the frame.
pub struct FrameTicket {
    /// The renderer that submitted it ([`Renderer::collect`] refuses others' tickets).
    pub(super) owner: usize,
    pub(super) staging: wgpu::Buffer,
    pub(super) submission: wgpu::SubmissionIndex,
    pub(super) mapped: std::sync::mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) grey: bool,
    pub(super) bit_depth: u8,
    pub(super) instance_ids: Vec<u32>,
    pub(super) layout: StagingLayout,
}

/// Where each output lies in a frame's staging buffer (bytes).
pub(in crate::gpu) struct StagingLayout {
    pub(in crate::gpu) color: (u64, u64),
    pub(in crate::gpu) depth: (u64, u64),
    pub(in crate::gpu) ids: (u64, u64),
    pub(in crate::gpu) normals: (u64, u64),
    pub(in crate::gpu) instances: u64,
    pub(in crate::gpu) size: u64,
}

impl StagingLayout {
    pub(super) fn new(w: u32, h: u32, bit_depth: u8, normals: bool, objects: usize) -> Self {
        let n = w as u64 * h as u64;
        let color = (0, n * if bit_depth > 8 { 8 } else { 4 });
        let depth = (color.1, n * 4);
        let ids = (depth.0 + depth.1, n * 4);
        let normals = (ids.0 + ids.1, if normals { n * 16 } else { 0 });
        let instances = normals.0 + normals.1;
        Self { color, depth, ids, normals, instances, size: instances + objects as u64 * n * 4 }
    }
}

/// Record the copies of the post pass's outputs into a frame's staging buffer.
pub(super) fn copy_outputs(
    enc: &mut wgpu::CommandEncoder,
    out: &PostOutputs,
    staging: &wgpu::Buffer,
    layout: &StagingLayout,
) {
    for (buf, (at, len)) in
        [(&out.color, layout.color), (&out.depth, layout.depth), (&out.ids, layout.ids), (&out.normals, layout.normals)]
    {
        if len > 0 {
            enc.copy_buffer_to_buffer(buf, 0, staging, at, len);
        }
    }
}

impl FrameTicket {
    /// Decode the mapped staging buffer (the frame is done) into a [`Frame`].
    pub(super) fn decode(&self) -> Result<Frame, GpuError> {
        let op = |e: String| GpuError::Operation(e);
        let ticket = self;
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
        Ok(frame)
    }
}
