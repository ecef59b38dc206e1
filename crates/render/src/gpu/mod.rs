//! The GPU side (feature `gpu`): the wgpu device on lavapipe (or any Vulkan adapter) and
//! texture readback. Everything here is behind the `gpu` feature so that the geometry
//! modules build without a Vulkan driver.

mod binding;
mod buffer_types;
mod context;
mod readback;
mod renderer;
mod scene;

pub use context::{AdapterReport, GpuContext, GpuError};
pub use readback::{Readback, padded_bytes_per_row};
pub use renderer::{
    Frame, FrameTicket, GpuMaterial, GpuMesh, MaterialDesc, Renderer, SurfaceLayer, SurfaceMaps, clip_from_cam,
};
pub use scene::{Background, DrawObject, Light, RenderOptions, Scene};
