//! Copying a texture back to the CPU, removing wgpu's 256-byte row padding.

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
