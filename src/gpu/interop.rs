//! Vulkan interop: run hdma on a Vulkan instance and device that the application created itself
//! (with `ash`), and share hdma's buffers with the application's own Vulkan code.
//!
//! The hand-over, step by step (see `tests/stages/ash.rs` for a complete program):
//!
//! 1. Create the `VkInstance` with at least the extensions of [`instance_extensions`] (only
//!    the available ones are listed; wgpu-hal assumes every listed one is enabled) and an API
//!    version of at least 1.1.
//! 2. Choose a physical device and ask [`device_requirements`] which device extensions and
//!    features wgpu needs on it; create the `VkDevice` with
//!    [`DeviceRequirements::extensions`] (plus any of your own) and chain the features with
//!    [`DeviceRequirements::add_to_device_create`], with a queue of a family that supports
//!    compute and transfer.
//! 3. Call [`context_from_raw_vulkan`] with the handles: it returns a [`GpuContext`] (wrap it in
//!    an `Arc` and give it to [`crate::gpu::GpuBackend::with_context`]).
//! 4. [`raw_buffer`] gives the `VkBuffer` behind a wgpu buffer, e.g. the node buffer of
//!    [`crate::layout::upload`], to bind or copy in the application's own command buffers.
//!
//! Ownership: hdma never destroys the application's instance or device. wgpu-hal keeps using
//! them until its last internal reference is gone (after the [`GpuContext`] and every buffer,
//! backend and pipeline made from it are dropped); it then calls
//! [`RawVulkan::on_device_released`] and [`RawVulkan::on_instance_released`], after which the
//! application may destroy the device, then the instance.
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use ash::vk;
use std::ffi::CStr;
use wgpu::hal;
use wgpu::hal::api::Vulkan;

/// Called once wgpu-hal no longer uses a handle.
pub type ReleaseCallback = Box<dyn FnOnce() + Send + Sync + 'static>;

/// The application's own Vulkan objects, handed over to hdma.
pub struct RawVulkan {
    /// The loader the instance was created from.
    pub entry: ash::Entry,
    /// The instance (created with [`RawVulkan::instance_extensions`] and
    /// [`RawVulkan::api_version`]).
    pub instance: ash::Instance,
    /// The `apiVersion` the instance was created with (`vk::API_VERSION_1_1` or later).
    pub api_version: u32,
    /// The instance extensions enabled; a superset of [`instance_extensions`].
    pub instance_extensions: Vec<&'static CStr>,
    /// The physical device the device was created on.
    pub physical_device: vk::PhysicalDevice,
    /// The device (created with [`DeviceRequirements`]).
    pub device: ash::Device,
    /// The device extensions enabled; a superset of [`DeviceRequirements::extensions`].
    pub device_extensions: Vec<&'static CStr>,
    /// Family of the queue hdma submits to (must support compute and transfer).
    pub queue_family_index: u32,
    /// Index of that queue in its family.
    pub queue_index: u32,
    /// Called when wgpu-hal has dropped its last use of the device.
    pub on_device_released: Option<ReleaseCallback>,
    /// Called when wgpu-hal has dropped its last use of the instance.
    pub on_instance_released: Option<ReleaseCallback>,
}

impl std::fmt::Debug for RawVulkan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawVulkan")
            .field("instance", &self.instance.handle())
            .field("physical_device", &self.physical_device)
            .field("device", &self.device.handle())
            .field("queue_family_index", &self.queue_family_index)
            .field("queue_index", &self.queue_index)
            .finish()
    }
}

/// The features hdma asks of wgpu: none beyond WebGPU's baseline.
fn wgpu_features() -> wgpu::Features {
    wgpu::Features::empty()
}

fn noop() -> hal::DropCallback {
    Box::new(|| {})
}

/// The instance extensions wgpu-hal wants, restricted to those the loader offers. Enable all
/// of them on the instance that is handed to [`context_from_raw_vulkan`].
pub fn instance_extensions(entry: &ash::Entry, api_version: u32) -> Result<Vec<&'static CStr>> {
    hal::vulkan::Instance::desired_extensions(entry, api_version, wgpu::InstanceFlags::empty())
        .map_err(|e| Error::Gpu(format!("Vulkan instance extensions: {e}")))
}

/// What a `VkDevice` must be created with for wgpu to run on it.
pub struct DeviceRequirements {
    /// Device extensions to enable.
    pub extensions: Vec<&'static CStr>,
    features: hal::vulkan::PhysicalDeviceFeatures,
}

impl std::fmt::Debug for DeviceRequirements {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceRequirements")
            .field("extensions", &self.extensions)
            .finish_non_exhaustive()
    }
}

impl DeviceRequirements {
    /// Sets `enabled_features` of `info` and chains the extension feature structs into its
    /// `p_next`. Add the queue infos and extension names yourself (before or after).
    pub fn add_to_device_create<'a>(
        &'a mut self,
        info: vk::DeviceCreateInfo<'a>,
    ) -> vk::DeviceCreateInfo<'a> {
        self.features.add_to_device_create(info)
    }

    /// The core (Vulkan 1.0) features requested.
    pub fn core_features(&self) -> vk::PhysicalDeviceFeatures {
        self.features.get_core()
    }
}

/// Wraps the application's instance without taking ownership of it.
///
/// # Safety
/// As [`context_from_raw_vulkan`] for the instance fields.
unsafe fn hal_instance(
    entry: &ash::Entry,
    instance: &ash::Instance,
    api_version: u32,
    extensions: Vec<&'static CStr>,
    on_release: hal::DropCallback,
) -> Result<hal::vulkan::Instance> {
    unsafe {
        hal::vulkan::Instance::from_raw(
            entry.clone(),
            instance.clone(),
            api_version,
            0,
            None,
            extensions,
            wgpu::InstanceFlags::empty(),
            wgpu::MemoryBudgetThresholds::default(),
            false,
            Some(on_release),
        )
    }
    .map_err(|e| Error::Gpu(format!("wrapping the Vulkan instance: {e}")))
}

fn expose(
    instance: &hal::vulkan::Instance,
    phd: vk::PhysicalDevice,
) -> Result<hal::ExposedAdapter<Vulkan>> {
    instance.expose_adapter(phd).ok_or_else(|| {
        Error::NoAdapter(
            "the physical device cannot run wgpu (Vulkan 1.1 or a required feature missing; \
             RUST_LOG=wgpu_hal=debug says which)"
                .into(),
        )
    })
}

/// The device extensions and features wgpu needs on `physical_device`.
///
/// # Safety
/// `instance` must be a live instance created from `entry` with `api_version` and
/// `instance_extensions` (a superset of [`instance_extensions`]), and `physical_device` one of
/// its physical devices.
pub unsafe fn device_requirements(
    entry: &ash::Entry,
    instance: &ash::Instance,
    api_version: u32,
    instance_extensions: &[&'static CStr],
    physical_device: vk::PhysicalDevice,
) -> Result<DeviceRequirements> {
    let inst = unsafe {
        hal_instance(
            entry,
            instance,
            api_version,
            instance_extensions.to_vec(),
            noop(),
        )
    }?;
    let exposed = expose(&inst, physical_device)?;
    let extensions = exposed.adapter.required_device_extensions(wgpu_features());
    let features = exposed
        .adapter
        .physical_device_features(&extensions, wgpu_features());
    Ok(DeviceRequirements {
        extensions,
        features,
    })
}

/// Wraps the application's Vulkan instance and device into wgpu and returns a [`GpuContext`]
/// on them (through [`GpuContext::from_device`]); the device's own limits are requested.
///
/// # Safety
/// - `raw.instance` was created from `raw.entry` with `raw.api_version` (at least 1.1) and
///   `raw.instance_extensions`, which contains every extension of [`instance_extensions`].
/// - `raw.device` was created on `raw.physical_device` with `raw.device_extensions` (containing
///   [`DeviceRequirements::extensions`]) and the features of
///   [`DeviceRequirements::add_to_device_create`], from [`device_requirements`] on the same
///   instance and physical device, and with queue `raw.queue_index` of family
///   `raw.queue_family_index`, which supports compute and transfer.
/// - The instance and device stay alive until the release callbacks have run; hdma does not
///   destroy them.
/// - The queue is externally synchronized (Vulkan's rule): the application must not submit
///   to it, or wait on it idle, while another thread is inside an hdma or wgpu call on this
///   context. Between such calls the application may use it freely.
/// - Resources created by wgpu must be used by the application's commands only after the
///   wgpu work that writes them has completed (call [`finish`]), with the usual pipeline
///   barriers in the application's commands.
pub unsafe fn context_from_raw_vulkan(raw: RawVulkan) -> Result<GpuContext> {
    let RawVulkan {
        entry,
        instance,
        api_version,
        instance_extensions,
        physical_device,
        device,
        device_extensions,
        queue_family_index,
        queue_index,
        on_device_released,
        on_instance_released,
    } = raw;
    let hal_inst = unsafe {
        hal_instance(
            &entry,
            &instance,
            api_version,
            instance_extensions,
            on_instance_released.unwrap_or_else(noop),
        )
    }?;
    let exposed = expose(&hal_inst, physical_device)?;
    let limits = exposed.capabilities.limits.clone();
    let name = exposed.info.name.clone();
    let hal_device = unsafe {
        exposed.adapter.device_from_raw(
            device,
            Some(on_device_released.unwrap_or_else(noop)),
            &device_extensions,
            wgpu_features(),
            &limits,
            &wgpu::MemoryHints::Performance,
            queue_family_index,
            queue_index,
        )
    }
    .map_err(|e| Error::Gpu(format!("wrapping the Vulkan device of {name}: {e}")))?;
    let wgpu_instance = unsafe { wgpu::Instance::from_hal::<Vulkan>(hal_inst) };
    let adapter = unsafe { wgpu_instance.create_adapter_from_hal(exposed) };
    let desc = wgpu::DeviceDescriptor {
        label: Some("hdma (application's Vulkan device)"),
        required_features: wgpu_features(),
        required_limits: limits,
        experimental_features: wgpu::ExperimentalFeatures::default(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    };
    let (device, queue) = unsafe { adapter.create_device_from_hal(hal_device, &desc) }
        .map_err(|e| Error::Gpu(format!("wgpu device on the Vulkan device of {name}: {e}")))?;
    GpuContext::from_device(device, queue)
}

/// Submits wgpu's pending work on the context (including `queue.write_buffer` data, which wgpu
/// only sends with the next submission, e.g. the uploads of [`crate::layout::upload`]) and
/// waits until the device has finished it. Call it before the application's own commands read
/// buffers that hdma wrote.
pub fn finish(ctx: &GpuContext) -> Result<()> {
    ctx.queue().submit(std::iter::empty());
    crate::gpu::runtime::wait(ctx, None, None)
}

/// The `VkBuffer` behind `buffer`, or `None` when the context does not run on Vulkan (or the
/// buffer was destroyed).
///
/// # Safety
/// The handle is valid only while `buffer` is alive and not destroyed; the application must not
/// destroy it, rebind its memory, or access it while wgpu work on it is pending, and must order
/// its own accesses with pipeline barriers.
pub unsafe fn raw_buffer(ctx: &GpuContext, buffer: &wgpu::Buffer) -> Option<vk::Buffer> {
    // Only meaningful on a Vulkan device.
    unsafe { ctx.device().as_hal::<Vulkan>() }?;
    let hal_buf = unsafe { buffer.as_hal::<Vulkan>() }?;
    Some(unsafe { hal_buf.raw_handle() })
}

/// The `VkDevice`, `VkQueue` and queue family hdma submits to, when the context runs on
/// Vulkan (whoever created the device).
///
/// # Safety
/// The handles are valid while `ctx` is alive; the queue is externally synchronized (see
/// [`context_from_raw_vulkan`]).
pub unsafe fn raw_queue(ctx: &GpuContext) -> Option<(vk::Device, vk::Queue, u32)> {
    let dev = unsafe { ctx.device().as_hal::<Vulkan>() }?;
    Some((
        dev.raw_device().handle(),
        dev.raw_queue(),
        dev.queue_family_index(),
    ))
}
