//! The wgpu adapter and device the GPU backend runs on, kept apart from the computation so
//! that tests and tools can hand one device to several backends.

use crate::error::{Error, Result};
use std::sync::Arc;

/// A wgpu device and queue with the adapter's name.
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub adapter: String,
    /// The device's limits (the adapter's, requested in full).
    pub limits: wgpu::Limits,
    /// Why the device was lost, once it has been (its lost callback writes it).
    lost: Arc<std::sync::Mutex<Option<String>>>,
}

impl GpuContext {
    /// The default adapter with all its limits, or `Ok(None)` when the machine has none; an
    /// adapter or device request that fails otherwise is an [`Error::Gpu`].
    pub fn new() -> Result<Option<Arc<Self>>> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let options = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        };
        let adapter = match pollster::block_on(instance.request_adapter(&options)) {
            Ok(a) => a,
            Err(wgpu::RequestAdapterError::NotFound { .. }) => return Ok(None),
            Err(e) => return Err(Error::Gpu(format!("adapter request failed: {e}"))),
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let desc =
            wgpu::DeviceDescriptor { label: Some("chemoswim"), required_limits: limits.clone(), ..Default::default() };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Gpu(format!("device request failed on {}: {e}", info.name)))?;
        let lost = Arc::new(std::sync::Mutex::new(None));
        let record = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut slot) = record.lock() {
                *slot = Some(format!("{reason:?}: {message}"));
            }
        });
        let adapter = format!("{} ({:?})", info.name, info.backend);
        Ok(Some(Arc::new(Self { device, queue, adapter, limits, lost })))
    }

    /// Why the device was lost, or None while it is there.
    pub fn lost(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|l| l.clone())
    }

    /// An [`Error::Gpu`] for `what` failing: a lost device is said so (its state is gone; a
    /// run's checkpoints resume on the CPU backend), else `why`.
    pub(super) fn failure(&self, what: &str, why: impl std::fmt::Display) -> Error {
        match self.lost() {
            Some(reason) => Error::Gpu(format!(
                "the device {} was lost during {what} ({reason}); what it held is gone, a training run's last \
                 checkpoint resumes on the CPU with --backend cpu",
                self.adapter
            )),
            None => Error::Gpu(format!("{what}: {why}")),
        }
    }

    /// Runs `create` (buffers, bind groups, shader modules, pipelines) and returns what the
    /// device refused on the way as an [`Error::Gpu`] naming `what`, where wgpu would
    /// otherwise panic in its default error handler.
    pub(super) fn checked<T>(&self, what: &str, create: impl FnOnce() -> T) -> Result<T> {
        let out_of_memory = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let value = create();
        // Scopes pop in the reverse order of their pushes.
        let invalid = pollster::block_on(validation.pop());
        let exhausted = pollster::block_on(out_of_memory.pop());
        match invalid.or(exhausted) {
            None => Ok(value),
            Some(e) => Err(Error::Gpu(format!("{what}: {e}"))),
        }
    }
}
