//! CPU reference of every per-voxel stage. Each function mirrors the WGSL kernel of the same
//! name in `shaders/`, loop for loop; the GPU tests compare the two bit for bit.
pub mod edt;
pub mod envelope;
pub mod or_reduce;
pub mod power;
pub mod rdma;
pub mod reverse;
pub mod union_count;
