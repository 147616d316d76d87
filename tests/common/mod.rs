//! Helpers shared by the test files (each includes this with `mod common;`): the run's random
//! seed and the rule for GPU tests.
#![allow(dead_code)]

use std::sync::{Arc, OnceLock};

use hdma::gpu::{GpuBackend, GpuContext};

/// The run's seed: `HDMA_SEED` when set (to replay a failure), else the system time. Printed
/// once per test binary, so a failing run shows it.
pub fn seed() -> u64 {
    static SEED: OnceLock<u64> = OnceLock::new();
    *SEED.get_or_init(|| {
        let s = match std::env::var("HDMA_SEED") {
            Ok(v) => v
                .trim()
                .parse()
                .expect("HDMA_SEED must be an unsigned integer"),
            Err(_) => std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64,
        };
        eprintln!("HDMA_SEED={s}");
        s
    })
}

/// Whether GPU tests may be skipped when no adapter exists (`HDMA_SKIP_GPU_TESTS` set to
/// anything but `0`); otherwise a missing adapter fails them.
pub fn may_skip_gpu() -> bool {
    std::env::var("HDMA_SKIP_GPU_TESTS").is_ok_and(|v| !v.is_empty() && v != "0")
}

/// The test binary's GPU context, or `None` (with a note) when there is no adapter and
/// [`may_skip_gpu`]; panics naming the way out otherwise.
pub fn gpu_context() -> Option<Arc<GpuContext>> {
    static CTX: OnceLock<Result<Arc<GpuContext>, String>> = OnceLock::new();
    match CTX.get_or_init(|| GpuContext::new().map(Arc::new).map_err(|e| e.to_string())) {
        Ok(c) => Some(c.clone()),
        Err(e) if may_skip_gpu() => {
            eprintln!("skipping GPU test (HDMA_SKIP_GPU_TESTS): {e}");
            None
        }
        Err(e) => panic!("{e} (set HDMA_SKIP_GPU_TESTS=1 to skip the GPU tests)"),
    }
}

/// A device of the test's own (a renderer's, not [`gpu_context`]'s), created with `limits`,
/// or `None` when the GPU tests are skipped.
pub fn own_device(limits: wgpu::Limits) -> Option<(wgpu::Device, wgpu::Queue)> {
    gpu_context()?;
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(desc);
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .expect("adapter");
    Some(
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("the test's own device"),
            required_limits: limits,
            ..Default::default()
        }))
        .expect("device"),
    )
}

/// A GPU backend on [`gpu_context`], or `None` when the GPU tests are skipped (the name says
/// what a caller does with it: `let Some(mut g) = gpu_or_skip() else { return };`).
pub fn gpu_or_skip() -> Option<GpuBackend> {
    Some(GpuBackend::with_context(gpu_context()?).expect("GPU backend"))
}

/// A `.vol` file: the DGtal header (Version `version`, `voxel_bytes` bytes per voxel: 1 for
/// `.vol`, 8 for `.longvol`) followed by `body` as given (raw or already compressed).
pub fn vol_file(dims: [usize; 3], voxel_bytes: usize, version: u32, body: &[u8]) -> Vec<u8> {
    let [x, y, z] = dims;
    let mut v = format!(
        "X: {x}\nY: {y}\nZ: {z}\nVoxel-Size: {voxel_bytes}\nAlpha-Color: 0\nVoxel-Endian: 0\nInt-Endian: 0123\nVersion: {version}\n.\n"
    )
    .into_bytes();
    v.extend_from_slice(body);
    v
}
pub mod brute;

/// The `hdma` binary of this build. `option_env!`: the library's tests also build without the
/// `cli` feature, where there is no binary; only the tests that run it fail then.
pub fn hdma_exe() -> &'static str {
    match option_env!("CARGO_BIN_EXE_hdma") {
        Some(exe) => exe,
        None => panic!("this test runs the hdma binary: build with the `cli` feature"),
    }
}

/// Runs the `hdma` binary of this build with `args` and returns what it did.
pub fn hdma(args: &[&str]) -> std::process::Output {
    std::process::Command::new(hdma_exe())
        .args(args)
        .output()
        .expect("run hdma")
}
