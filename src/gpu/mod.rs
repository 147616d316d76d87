//! GPU backend: WGSL kernels on wgpu/Vulkan (being written).
