//! Creating the wgpu device headlessly and describing the adapter.

use serde::Serialize;

/// Errors of device creation and GPU work.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter: the Vulkan loader or driver is missing.
    #[error(
        "no Vulkan adapter found ({0}). Install the loader and Mesa's software driver: \
         `sudo apt-get install mesa-vulkan-drivers libvulkan1` (or run scripts/bootstrap.sh)"
    )]
    NoAdapter(String),
    /// The adapter refused to create a device.
    #[error("cannot create a device on {adapter}: {message}")]
    Device { adapter: String, message: String },
    /// A buffer map or submission failed.
    #[error("GPU operation failed: {0}")]
    Operation(String),
    /// What was asked of the renderer is invalid (a scene or option value, named); nothing
    /// was submitted.
    #[error(transparent)]
    Invalid(#[from] photopose_io::Invalid),
}

/// What the chosen adapter is, for `photopose doctor` and logs.
#[derive(Debug, Clone, Serialize)]
pub struct AdapterReport {
    /// Adapter name, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)".
    pub name: String,
    /// Backend, e.g. "Vulkan".
    pub backend: String,
    /// Device type, e.g. "Cpu".
    pub device_type: String,
    /// Driver name, e.g. "llvmpipe".
    pub driver: String,
    /// Driver version string.
    pub driver_info: String,
    /// Whether the adapter is a software rasteriser (lavapipe/llvmpipe, SwiftShader, WARP).
    pub software: bool,
}

/// A wgpu device and queue, created without any window or display.
pub struct GpuContext {
    /// The adapter the device lives on.
    pub adapter: wgpu::Adapter,
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
}

impl GpuContext {
    /// Create a device on the best Vulkan adapter (`WGPU_BACKEND` overrides the backend).
    pub fn new() -> Result<Self, GpuError> {
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::VULKAN);
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends,
            flags: wgpu::InstanceFlags::empty().with_env(),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("photopose"),
            // Colour-target bytes per sample: the adapter's limit (the G-buffer with UVs writes 16).
            required_limits: wgpu::Limits {
                max_color_attachment_bytes_per_sample: adapter.limits().max_color_attachment_bytes_per_sample,
                ..wgpu::Limits::default().using_resolution(adapter.limits())
            },
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device { adapter: name, message: e.to_string() })?;
        Ok(Self { adapter, device, queue })
    }

    /// Describe the adapter.
    pub fn report(&self) -> AdapterReport {
        let i = self.adapter.get_info();
        let lname = format!("{} {}", i.name, i.driver).to_ascii_lowercase();
        let software = i.device_type == wgpu::DeviceType::Cpu
            || ["llvmpipe", "lavapipe", "swiftshader", "warp"].iter().any(|s| lname.contains(s));
        AdapterReport {
            name: i.name,
            backend: format!("{:?}", i.backend),
            device_type: format!("{:?}", i.device_type),
            driver: i.driver,
            driver_info: i.driver_info,
            software,
        }
    }

    /// Block until all submitted work is done.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Operation(e.to_string()))
    }
}
