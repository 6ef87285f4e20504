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
    /// The adapter is a software rasterizer (device type `Cpu`).
    software: bool,
    /// The device has subgroup operations.
    subgroups: bool,
    /// Why the device was lost, once it has been (its lost callback writes it).
    lost: Arc<std::sync::Mutex<Option<String>>>,
}

/// Which adapters [`GpuContext::open`] may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdapterChoice {
    /// The best adapter there is, a software one (lavapipe, llvmpipe) included: `--backend gpu`
    /// and the parity tests.
    Any,
    /// A hardware adapter only (device type not `Cpu`): `--backend auto`, for which a software
    /// rasterizer ~100x slower than the CPU backend is no GPU.
    Hardware,
}

/// What [`GpuContext::open`] found.
pub enum Opened {
    /// A device on the adapter taken.
    Device(Arc<GpuContext>),
    /// No adapter of the kind asked for, and why (the adapters seen, if any).
    Missing(String),
}

/// The wgpu backends searched: Vulkan, Metal and DX12 (`Backends::PRIMARY`); GL only when the
/// user names it in `WGPU_BACKEND` (it is not tested here: llvmpipe through GL stalled the
/// parity suite where the same tests pass through Vulkan).
pub fn searched_backends() -> wgpu::Backends {
    wgpu::Backends::PRIMARY.with_env()
}

/// One adapter as [`survey`] reports it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AdapterSummary {
    /// Its name, e.g. `NVIDIA H100 80GB HBM3` or `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// wgpu's device type: `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Cpu` or `Other`.
    pub device_type: String,
    /// wgpu's backend: `Vulkan`, `Metal`, `Dx12` (or `Gl` when named in `WGPU_BACKEND`).
    pub backend: String,
    /// The driver and its version, as the driver says them.
    pub driver: String,
    /// Whether `--backend gpu` would take it (the best adapter of any kind).
    pub taken_by_gpu: bool,
    /// Whether `--backend auto` would take it (the best hardware adapter).
    pub taken_by_auto: bool,
    /// The limits the kernels depend on.
    pub limits: KernelLimits,
}

/// The adapter limits the GPU backend depends on.
#[derive(Debug, Clone, serde::Serialize)]
pub struct KernelLimits {
    /// Bytes of one storage binding (with `max_buffer_size`, what bounds the batch).
    pub max_storage_buffer_binding_size: u64,
    /// Bytes of one buffer.
    pub max_buffer_size: u64,
    /// Storage buffers one kernel may bind (the kernels bind 8).
    pub max_storage_buffers_per_shader_stage: u32,
    /// Bytes of workgroup memory.
    pub max_compute_workgroup_storage_size: u32,
    /// Invocations per workgroup (the kernels use 64).
    pub max_compute_invocations_per_workgroup: u32,
    /// Workgroups per dispatch dimension.
    pub max_compute_workgroups_per_dimension: u32,
    /// Whether subgroup operations are offered.
    pub subgroups: bool,
    /// Their smallest width.
    pub min_subgroup_size: u32,
    /// Their largest width.
    pub max_subgroup_size: u32,
    /// wgpu's full limits (what [`crate::gpu::largest_batch`] reads).
    #[serde(skip)]
    pub all: wgpu::Limits,
}

impl KernelLimits {
    fn of(adapter: &wgpu::Adapter) -> Self {
        let l = adapter.limits();
        let subgroups = adapter.features().contains(wgpu::Features::SUBGROUP);
        let info = adapter.get_info();
        Self {
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
            max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
            max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
            max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
            subgroups,
            min_subgroup_size: info.subgroup_min_size,
            max_subgroup_size: info.subgroup_max_size,
            all: l,
        }
    }
}

/// Every adapter of [`searched_backends`], best first, with what `--backend gpu` and `auto`
/// would take (no device is requested).
pub fn survey() -> Vec<AdapterSummary> {
    let adapters = adapters_best_first();
    let auto = adapters.iter().position(|a| a.get_info().device_type != wgpu::DeviceType::Cpu);
    adapters
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let info = a.get_info();
            AdapterSummary {
                name: info.name.clone(),
                device_type: format!("{:?}", info.device_type),
                backend: format!("{:?}", info.backend),
                driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
                taken_by_gpu: i == 0,
                taken_by_auto: auto == Some(i),
                limits: KernelLimits::of(a),
            }
        })
        .collect()
}

/// Every adapter of [`searched_backends`], sorted by [`rank`] (the order is stable, so equals
/// keep wgpu's).
fn adapters_best_first() -> Vec<wgpu::Adapter> {
    let backends = searched_backends();
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends,
        ..wgpu::InstanceDescriptor::new_without_display_handle_from_env()
    });
    let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
    adapters.sort_by_key(|a| rank(a.get_info().device_type));
    adapters
}

/// Preference among adapters: a discrete GPU first, a software one last.
fn rank(kind: wgpu::DeviceType) -> u8 {
    match kind {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// An adapter's name, device type and backend, as the messages say it.
fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend)
}

impl GpuContext {
    /// A device on the best adapter of any kind with all its limits, or `Ok(None)` when the
    /// machine has none ([`Self::open`] with [`AdapterChoice::Any`]).
    pub fn new() -> Result<Option<Arc<Self>>> {
        Ok(match Self::open(AdapterChoice::Any)? {
            Opened::Device(ctx) => Some(ctx),
            Opened::Missing(_) => None,
        })
    }

    /// A device on the best adapter that `choice` allows among those of
    /// [`searched_backends`] (discrete before integrated before virtual before software),
    /// requested with all the adapter's limits; [`Opened::Missing`] says why there is none.
    /// A device request that fails is an [`Error::Gpu`].
    pub fn open(choice: AdapterChoice) -> Result<Opened> {
        let backends = searched_backends();
        let adapters = adapters_best_first();
        let seen: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
        let usable = adapters
            .into_iter()
            .find(|a| choice == AdapterChoice::Any || a.get_info().device_type != wgpu::DeviceType::Cpu);
        let Some(adapter) = usable else {
            return Ok(Opened::Missing(if seen.is_empty() {
                format!("no adapter on the backends {backends:?} (a Vulkan driver is needed, e.g. mesa-vulkan-drivers)")
            } else {
                format!("only software adapters: {}", seen.join("; "))
            }));
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        // Subgroups where offered (GMRES may reduce with them; see `GpuSolve`).
        let features = adapter.features() & wgpu::Features::SUBGROUP;
        let desc = wgpu::DeviceDescriptor {
            label: Some("chemoswim"),
            required_limits: limits.clone(),
            required_features: features,
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Gpu(format!("device request failed on {}: {e}", describe(&info))))?;
        let lost = Arc::new(std::sync::Mutex::new(None));
        let record = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut slot) = record.lock() {
                *slot = Some(format!("{reason:?}: {message}"));
            }
        });
        let software = info.device_type == wgpu::DeviceType::Cpu;
        let adapter = format!("{} ({:?})", info.name, info.backend);
        let subgroups = features.contains(wgpu::Features::SUBGROUP);
        Ok(Opened::Device(Arc::new(Self { device, queue, adapter, limits, software, subgroups, lost })))
    }

    /// Whether the device was created with subgroup operations.
    pub fn has_subgroups(&self) -> bool {
        self.subgroups
    }

    /// Whether the adapter is a software rasterizer (device type `Cpu`).
    pub fn is_software(&self) -> bool {
        self.software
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
