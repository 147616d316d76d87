//! GPU backend: the per-voxel stages as WGSL compute kernels on wgpu (Vulkan by default),
//! bit for bit equal to the CPU twins in [`crate::cpu`].
//!
//! - [`device`]: adapter selection ([`AdapterOptions`], `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`)
//!   and the shared [`GpuContext`] (also from a caller's own `wgpu::Device`).
//! - [`kernels`]: the kernel table (one declaration per kernel, typed arguments), the WGSL
//!   sources of `shaders/`, assembled at load time, and their pipelines; [`wgsl`]: the Rust
//!   structs shared with WGSL and the generated prelude.
//! - [`runtime`]: device buffers and their byte count, the read-back, error scopes, dispatch
//!   with cached uniform buffers and bind groups.
//! - [`stages`]: one file per stage; [`backend`]: [`GpuBackend`], the
//!   [`crate::backend::Backend`] implementation over them.
pub mod backend;
pub mod device;
pub mod interop;
#[doc(hidden)]
pub mod kernels;
pub mod limits;
#[doc(hidden)]
pub mod runtime;
#[doc(hidden)]
pub mod stages;
#[doc(hidden)]
pub mod wgsl;

pub use crate::backend::{Stage, StageTime};
pub use backend::{DevBuf, GpuBackend, GpuField, GpuLabels, PendingMedialAxis};
pub use device::{AdapterOptions, GpuContext};
pub use limits::{
    check_limits, estimate_memory, required_features, required_limits, MemoryEstimate,
};
