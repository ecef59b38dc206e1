//! The GPU side (feature `gpu`): the wgpu device on lavapipe (or any Vulkan adapter), the
//! renderer and readback. Everything here is behind the `gpu` feature so that the
//! geometry modules build without a Vulkan driver.
//!
//! - [`Renderer`] (`renderer`): validation, then resources, plan, uniforms and the passes
//!   of a frame in order; frames in flight.
//! - `scene`: what a frame draws; `resources`: meshes and materials uploaded once;
//!   `pipelines`: bind-group layouts and pipelines under typed keys; `targets`: the
//!   textures of one camera configuration; `frame`: per-frame buffers, the draw table and
//!   the frame's plan; `uniforms`: per-frame uniform values; `passes`: one module per
//!   pass; `readback`: staging, tickets, decoding; `profiling`: pass timing.
//! - `buffer_types` and `binding`: the GPU layouts and binding helpers the modules share.

mod binding;
mod buffer_types;
mod context;
mod frame;
mod passes;
mod pipelines;
mod profiling;
mod readback;
mod renderer;
mod resources;
mod scene;
mod targets;
mod uniforms;

pub use context::{AdapterReport, GpuContext, GpuError};
pub use readback::{Frame, FrameTicket, Readback, padded_bytes_per_row};
pub use renderer::Renderer;
pub use resources::{GpuMaterial, GpuMesh, MaterialDesc, MaterialVariant, SurfaceLayer, SurfaceMaps};
pub use scene::{Background, DrawObject, Light, RenderOptions, Scene};
pub use uniforms::clip_from_cam;
