//! Adapter selection and the device context shared by every kernel.
//!
//! The adapter is chosen from [`AdapterOptions`]: by default the Vulkan backend, overridden by
//! the `WGPU_BACKEND` environment variable (wgpu's comma list: `vulkan`, `gl`, ...), and, when
//! `WGPU_ADAPTER_NAME` is set, the first adapter whose name contains it (case-insensitive).
//! Without a name, a discrete GPU is preferred over an integrated, virtual, then CPU one.
use crate::error::{Error, Result};
use crate::gpu::kernels::Kernels;
use crate::gpu::limits::check_limits;
use std::sync::{Arc, Mutex};

/// Which adapter to open.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterOptions {
    /// Backends to search.
    pub backends: wgpu::Backends,
    /// Case-insensitive substring of the adapter name, or any adapter when `None`.
    pub adapter_name: Option<String>,
}

impl Default for AdapterOptions {
    /// Vulkan, any adapter (environment ignored).
    fn default() -> Self {
        AdapterOptions {
            backends: wgpu::Backends::VULKAN,
            adapter_name: None,
        }
    }
}

impl AdapterOptions {
    /// The defaults overridden by `WGPU_BACKEND` and `WGPU_ADAPTER_NAME`.
    pub fn from_env() -> Self {
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::VULKAN);
        let adapter_name = std::env::var("WGPU_ADAPTER_NAME")
            .ok()
            .filter(|s| !s.is_empty());
        AdapterOptions {
            backends,
            adapter_name,
        }
    }
}

/// What went wrong on the device outside an error scope (device loss, uncaptured errors).
#[derive(Default)]
pub(crate) struct Faults {
    pub lost: Option<String>,
    pub uncaptured: Option<String>,
}

/// A wgpu device and queue with the hdma kernels compiled for it. Shared (through `Arc`) by
/// every [`crate::gpu::GpuBackend`] built on it.
///
/// A context on a device of the caller's ([`GpuContext::from_device`]) borrows it: hdma
/// installs no handler or callback on it and catches its own errors in error scopes of its
/// own (per thread, around each of its calls), so the caller's uncaptured-error handler and
/// device-lost callback keep seeing the caller's errors, and only those.
pub struct GpuContext {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) info: Option<wgpu::AdapterInfo>,
    pub(crate) faults: Arc<Mutex<Faults>>,
    pub(crate) kernels: Kernels,
    /// This context's identity (buffers remember it: a field of another device is refused).
    pub(crate) id: u64,
}

fn next_id() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.describe())
            .finish()
    }
}

fn backends_name(b: wgpu::Backends) -> String {
    let names = [
        (wgpu::Backends::VULKAN, "Vulkan"),
        (wgpu::Backends::GL, "GL"),
        (wgpu::Backends::METAL, "Metal"),
        (wgpu::Backends::DX12, "DX12"),
        (wgpu::Backends::BROWSER_WEBGPU, "WebGPU"),
        (wgpu::Backends::NOOP, "noop"),
    ];
    let v: Vec<&str> = names
        .iter()
        .filter(|(f, _)| b.contains(*f))
        .map(|(_, n)| *n)
        .collect();
    if v.is_empty() {
        "(no backend selected)".to_string()
    } else {
        v.join("/")
    }
}

impl GpuContext {
    #[doc(hidden)]
    /// Compiles every one-chunk kernel again on this device (what [`GpuContext::new`] does
    /// after opening it) and drops the result: `hdma bench` times device creation and
    /// pipeline compilation apart with it.
    pub fn compile_kernels_again(&self) -> Result<()> {
        drop(crate::gpu::kernels::Kernels::new(self.device())?);
        Ok(())
    }

    /// Opens the adapter chosen by [`AdapterOptions::from_env`].
    pub fn new() -> Result<Self> {
        Self::with_options(&AdapterOptions::from_env())
    }

    /// Opens the adapter chosen by `opts`, requesting the adapter's own limits (so that large
    /// storage bindings are allowed) and no optional feature.
    pub fn with_options(opts: &AdapterOptions) -> Result<Self> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = opts.backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(opts.backends));
        let seen: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        let rank = |t: wgpu::DeviceType| match t {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu => 2,
            wgpu::DeviceType::Cpu => 3,
            wgpu::DeviceType::Other => 4,
        };
        let mut candidates: Vec<wgpu::Adapter> = adapters
            .into_iter()
            .filter(|a| match &opts.adapter_name {
                Some(n) => a.get_info().name.to_lowercase().contains(&n.to_lowercase()),
                None => true,
            })
            .collect();
        candidates.sort_by_key(|a| rank(a.get_info().device_type));
        let Some(adapter) = candidates.into_iter().next() else {
            let which = backends_name(opts.backends);
            let msg =
                match &opts.adapter_name {
                    Some(n) => format!(
                    "no {which} adapter whose name contains '{n}' (adapters found: {}); unset or \
                     change WGPU_ADAPTER_NAME, or set WGPU_BACKEND",
                    if seen.is_empty() { "none".to_string() } else { seen.join(", ") }
                ),
                    None => format!(
                    "no {which} adapter found; on Debian/Ubuntu install the software driver with \
                     `apt-get install mesa-vulkan-drivers` (lavapipe), or set \
                     WGPU_BACKEND/WGPU_ADAPTER_NAME"
                ),
                };
            return Err(Error::NoAdapter(msg));
        };
        let info = adapter.get_info();
        let desc = wgpu::DeviceDescriptor {
            label: Some("hdma"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            experimental_features: wgpu::ExperimentalFeatures::default(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&desc)).map_err(|source| {
                Error::RequestDevice {
                    what: format!("requesting a device from {}", info.name),
                    source,
                }
            })?;
        Self::owned(device, queue, info)
    }

    /// Builds on a device the caller created (pass clones: `wgpu::Device` and `wgpu::Queue`
    /// are handles). The device's limits decide the largest buffers (see
    /// [`crate::gpu::GpuBackend`]); they must reach [`crate::gpu::required_limits`], or the
    /// error is [`Error::LimitsTooLow`] naming the limit. Nothing is installed on the device:
    /// hdma's errors are caught in its own error scopes and returned from its calls.
    ///
    /// ```
    /// # fn main() -> hdma::Result<()> {
    /// use hdma::gpu::{required_limits, GpuBackend, GpuContext};
    /// let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    /// let Ok(adapter) = pollster::block_on(instance.request_adapter(&Default::default())) else {
    ///     return Ok(()); // no GPU here
    /// };
    /// let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
    ///     required_limits: required_limits(),
    ///     ..Default::default()
    /// })).expect("device");
    /// let ctx = GpuContext::from_device(device.clone(), queue.clone())?;
    /// let mut gpu = GpuBackend::with_context(std::sync::Arc::new(ctx))?;
    /// let grid = hdma::shapes::parse_shape("ball:16")?;
    /// let (tree, _) = hdma::tree::build(&mut gpu, &grid, &Default::default(), &mut |_| {})?;
    /// assert!(tree.levels.len() > 1);
    /// # Ok(()) }
    /// ```
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue) -> Result<Self> {
        check_limits(&device.limits())?;
        if crate::gpu::runtime::is_lost(&device) {
            return Err(Error::DeviceLost {
                reason: "the device handed to hdma is already lost".into(),
            });
        }
        Self::assemble(device, queue, None, Arc::default())
    }

    /// A context on a device this crate opened itself: it owns the device, so it records
    /// device loss and uncaptured errors with a callback and a handler of its own.
    fn owned(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Result<Self> {
        check_limits(&device.limits())?;
        let faults = Arc::new(Mutex::new(Faults::default()));
        let f = faults.clone();
        device.set_device_lost_callback(move |reason, msg| {
            if let Ok(mut g) = f.lock() {
                let msg = msg.trim();
                g.lost = Some(if msg.is_empty() {
                    format!("{reason:?}")
                } else {
                    format!("{reason:?}: {msg}").replace('\n', " ")
                });
            }
        });
        let f = faults.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut g) = f.lock() {
                g.uncaptured
                    .get_or_insert_with(|| crate::error::one_line(&e));
            }
        }));
        Self::assemble(device, queue, Some(info), faults)
    }

    /// The kernels compiled on `device`, and the context around them.
    fn assemble(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: Option<wgpu::AdapterInfo>,
        faults: Arc<Mutex<Faults>>,
    ) -> Result<Self> {
        let kernels = Kernels::new(&device)?;
        Ok(GpuContext {
            device,
            queue,
            info,
            faults,
            kernels,
            id: next_id(),
        })
    }

    /// Adapter name, backend, driver and driver info (or "user-supplied device" when built
    /// with [`GpuContext::from_device`]).
    pub fn describe(&self) -> String {
        match &self.info {
            Some(i) => format!(
                "{} ({:?}, {:?}, driver {} {})",
                i.name, i.backend, i.device_type, i.driver, i.driver_info
            ),
            None => "user-supplied wgpu device".to_string(),
        }
    }

    /// The adapter's information, when this context opened the adapter itself.
    pub fn adapter_info(&self) -> Option<&wgpu::AdapterInfo> {
        self.info.as_ref()
    }

    /// Whether the adapter keeps its buffers in host memory: a CPU implementation (lavapipe)
    /// or an integrated GPU.
    pub fn shares_host_memory(&self) -> bool {
        self.info.as_ref().is_some_and(|i| {
            matches!(
                i.device_type,
                wgpu::DeviceType::Cpu | wgpu::DeviceType::IntegratedGpu
            )
        })
    }

    /// Size of the largest device-local memory heap, on Vulkan.
    pub fn device_memory(&self) -> Option<u64> {
        // SAFETY: the hal device is only used to read properties of its physical device.
        let dev = unsafe { self.device.as_hal::<wgpu_hal::api::Vulkan>() }?;
        let instance = dev.shared_instance().raw_instance();
        // SAFETY: the physical device belongs to this instance, which outlives the call.
        let props =
            unsafe { instance.get_physical_device_memory_properties(dev.raw_physical_device()) };
        props.memory_heaps[..props.memory_heap_count as usize]
            .iter()
            .filter(|h| h.flags.contains(ash::vk::MemoryHeapFlags::DEVICE_LOCAL))
            .map(|h| h.size)
            .max()
    }

    /// The device limits in force.
    pub fn limits(&self) -> wgpu::Limits {
        self.device.limits()
    }

    /// The underlying device.
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The underlying queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Fails with the device-loss or uncaptured error recorded since the last check.
    pub(crate) fn check_faults(&self) -> Result<()> {
        let mut g = self
            .faults
            .lock()
            .map_err(|_| Error::internal("device", "fault lock poisoned"))?;
        if let Some(l) = &g.lost {
            return Err(Error::DeviceLost { reason: l.clone() });
        }
        if let Some(u) = g.uncaptured.take() {
            return Err(Error::Gpu(u));
        }
        Ok(())
    }
}
