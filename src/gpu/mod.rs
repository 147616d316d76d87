//! GPU backend: the per-voxel stages as WGSL compute kernels on wgpu (Vulkan by default),
//! bit for bit equal to the CPU twins in [`crate::cpu`].
//!
//! - [`device`]: adapter selection ([`AdapterOptions`], `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`)
//!   and the shared [`GpuContext`] (also from a caller's own `wgpu::Device`).
//! - [`kernels`]: the WGSL sources of `shaders/`, assembled at load time, and their pipelines.
//! - [`backend`]: [`GpuBackend`], the [`crate::backend::Backend`] implementation.
pub mod backend;
pub mod device;
pub mod interop;
pub mod kernels;

pub use backend::{DevBuf, GpuBackend, GpuField, GpuLabels, StageTime};
pub use device::{AdapterOptions, GpuContext};
