//! What a device needs for hdma: the limits and features to request when a renderer creates
//! its own device, the check that names the limit a device falls short of, and the memory a
//! build will take.
use crate::error::{Error, Result};
use crate::gpu::kernels::heaviest;
use crate::gpu::wgsl::WORKGROUP;

/// The smallest limits every hdma kernel runs with: wgpu's downlevel defaults with room for
/// the storage buffers of the heaviest kernel. Pass them (or anything above, e.g. the
/// adapter's own `adapter.limits()`) in `wgpu::DeviceDescriptor::required_limits`.
///
/// The storage-binding size decides the largest grid: a per-voxel buffer is split into at
/// most as many chunks as the storage-buffer count allows (one with these limits, so grids up
/// to 2²⁵ voxels; the adapter's own limits usually allow 512³ and more).
///
/// ```
/// let lim = hdma::gpu::required_limits();
/// assert!(lim.max_storage_buffers_per_shader_stage >= 6);
/// assert!(hdma::gpu::check_limits(&lim).is_ok());
/// assert!(hdma::gpu::check_limits(&wgpu::Limits::downlevel_defaults()).is_err());
/// ```
pub fn required_limits() -> wgpu::Limits {
    let base = wgpu::Limits::downlevel_defaults();
    wgpu::Limits {
        max_storage_buffers_per_shader_stage: base
            .max_storage_buffers_per_shader_stage
            .max(heaviest(1).1),
        max_compute_workgroup_size_x: base.max_compute_workgroup_size_x.max(WORKGROUP),
        max_compute_invocations_per_workgroup: base
            .max_compute_invocations_per_workgroup
            .max(WORKGROUP),
        ..base
    }
}

/// The optional features hdma needs: none (every kernel is plain WGSL on 32-bit integers).
pub fn required_features() -> wgpu::Features {
    wgpu::Features::empty()
}

/// Fails with [`Error::LimitsTooLow`] naming the first limit of `have` below
/// [`required_limits`].
pub fn check_limits(have: &wgpu::Limits) -> Result<()> {
    let need = required_limits();
    let uniform = std::mem::size_of::<crate::gpu::wgsl::Params>()
        .max(std::mem::size_of::<crate::render::RenderParams>()) as u64;
    let pairs: [(&'static str, u64, u64); 9] = [
        (
            "max_storage_buffers_per_shader_stage",
            need.max_storage_buffers_per_shader_stage.into(),
            have.max_storage_buffers_per_shader_stage.into(),
        ),
        (
            "max_compute_workgroup_size_x",
            need.max_compute_workgroup_size_x.into(),
            have.max_compute_workgroup_size_x.into(),
        ),
        (
            "max_compute_invocations_per_workgroup",
            need.max_compute_invocations_per_workgroup.into(),
            have.max_compute_invocations_per_workgroup.into(),
        ),
        ("max_bind_groups", 1, have.max_bind_groups.into()),
        (
            "max_uniform_buffers_per_shader_stage",
            1,
            have.max_uniform_buffers_per_shader_stage.into(),
        ),
        (
            "max_compute_workgroups_per_dimension",
            need.max_compute_workgroups_per_dimension.into(),
            have.max_compute_workgroups_per_dimension.into(),
        ),
        (
            // The uniform at binding 0, then every storage buffer of the heaviest kernel.
            "max_bindings_per_bind_group",
            u64::from(heaviest(1).1) + 1,
            have.max_bindings_per_bind_group.into(),
        ),
        (
            "max_uniform_buffer_binding_size",
            uniform,
            have.max_uniform_buffer_binding_size,
        ),
        (
            // WebGPU's own minimum; the grids a device takes grow with it.
            "max_storage_buffer_binding_size",
            need.max_storage_buffer_binding_size,
            have.max_storage_buffer_binding_size,
        ),
    ];
    for (limit, needed, have) in pairs {
        if have < needed {
            return Err(Error::LimitsTooLow {
                limit,
                needed,
                have,
            });
        }
    }
    Ok(())
}

/// Memory a build of a grid will take at its peak, as measured (BENCHMARKS.md), to check
/// before a build (which checks it too, against the host's available memory and the device's
/// heap, and refuses with [`Error::Memory`] up front).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct MemoryEstimate {
    /// Host bytes of a build on the GPU backend (upload staging, read-backs, the tree).
    pub gpu_host_bytes: u64,
    /// Device bytes of a build on the GPU backend (on a CPU adapter or an integrated GPU they
    /// are host memory too).
    pub gpu_device_bytes: u64,
    /// Host bytes of a build on the CPU backend.
    pub cpu_host_bytes: u64,
}

/// The memory a build of a grid of extents `dims` takes (the tight tree's extra host bytes
/// included).
///
/// ```
/// let m = hdma::gpu::estimate_memory(&[256, 256, 256]);
/// assert!(m.gpu_device_bytes > 256 * 256 * 256 * 16);
/// ```
pub fn estimate_memory(dims: &[usize]) -> MemoryEstimate {
    use crate::gpu::backend::{DEVICE_BYTES_PER_VOXEL, HOST_BYTES_PER_VOXEL};
    let voxels: u64 = dims.iter().map(|&d| d as u64).product();
    let tight = crate::tree::TIGHT_HOST_BYTES_PER_VOXEL;
    MemoryEstimate {
        gpu_host_bytes: voxels.saturating_mul(HOST_BYTES_PER_VOXEL + tight),
        gpu_device_bytes: voxels.saturating_mul(DEVICE_BYTES_PER_VOXEL),
        cpu_host_bytes: voxels.saturating_mul(crate::backend::CPU_BYTES_PER_VOXEL + tight),
    }
}
