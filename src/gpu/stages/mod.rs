//! The [`crate::backend::Backend`] stages of [`crate::gpu::GpuBackend`], one file each,
//! recorded on a [`crate::gpu::runtime::Runtime`] with the typed kernel arguments of
//! [`crate::gpu::kernels`].
//!
//! - [`edt`]: squared EDT (`edt_first`, `edt_pass`);
//! - [`power`]: power labeling, the last pass marking the RDMA (`power_pass`);
//! - [`rdma`]: the RDMA marks and the ball list (`rdma_compact` when the list overflowed);
//! - [`or_reduce`]: the OR pyramid and the label gather (`or_reduce`, `gather`);
//! - [`reverse`]: union of balls (`ball_scatter`, `reverse_pass`, `inside`);
//! - [`error`]: the Hamming counts (`object_bits`, `hamming_pass`);
//! - [`union_count`]: the fitted levels' counts of a union of free-centred balls (`union_count`).
pub mod edt;
pub mod error;
pub mod or_reduce;
pub mod power;
pub mod rdma;
pub mod reverse;
pub mod union_count;
