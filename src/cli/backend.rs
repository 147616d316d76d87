//! The backend choice (`--backend auto|gpu|cpu`), shared by every command and `hdma bench`,
//! and the environment checks done before any device is opened.
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use hdma::backend::CpuBackend;
use hdma::gpu::{AdapterOptions, GpuBackend};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Where the per-voxel stages run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    // The faster of the two on this machine (see `choose_auto`); `hdma bench` benches both.
    Auto,
    // `GpuBackend` on the adapter chosen from the environment.
    Gpu,
    // `CpuBackend`.
    Cpu,
}

impl BackendKind {
    /// `auto`, `gpu` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Auto => "auto",
            BackendKind::Gpu => "gpu",
            BackendKind::Cpu => "cpu",
        }
    }
}

/// An opened backend.
pub enum Opened {
    Gpu(Box<GpuBackend>),
    Cpu(CpuBackend),
}

/// Opens the backend `kind` names; `auto` takes [`choose_auto`]'s choice and says why with
/// `verbose`; an auto GPU that fails to open falls back to the CPU (with a note).
pub fn open(kind: BackendKind, verbose: bool) -> Result<Opened> {
    match kind {
        BackendKind::Cpu => Ok(Opened::Cpu(CpuBackend)),
        BackendKind::Gpu => Ok(Opened::Gpu(Box::new(
            GpuBackend::new().context("--backend gpu")?,
        ))),
        BackendKind::Auto => {
            let (kind, why) = choose_auto();
            if let (true, Some(why)) = (verbose, why) {
                eprintln!("hdma: backend auto: {}: {why}", kind.name());
            }
            if kind == BackendKind::Cpu {
                return Ok(Opened::Cpu(CpuBackend));
            }
            match GpuBackend::new() {
                Ok(gpu) => Ok(Opened::Gpu(Box::new(gpu))),
                Err(e) => {
                    eprintln!("hdma: no GPU ({e}); running on the CPU");
                    Ok(Opened::Cpu(CpuBackend))
                }
            }
        }
    }
}

/// What `--backend auto` runs on: the CPU when every adapter the GPU backend could open
/// (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME`) is a CPU device (lavapipe, llvmpipe, SwiftShader:
/// the CPU backend is faster than a software Vulkan driver on the same cores), the GPU when
/// there is another one, with the reason in words. Without any adapter it answers gpu and no
/// reason: opening the GPU then fails and says why (and `open` falls back to the CPU).
pub fn choose_auto() -> (BackendKind, Option<String>) {
    let opts = AdapterOptions::from_env();
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = opts.backends;
    let instance = wgpu::Instance::new(desc);
    let infos: Vec<wgpu::AdapterInfo> =
        pollster::block_on(instance.enumerate_adapters(opts.backends))
            .iter()
            .map(|a| a.get_info())
            .filter(|i| match &opts.adapter_name {
                Some(n) => i.name.to_lowercase().contains(&n.to_lowercase()),
                None => true,
            })
            .collect();
    if infos.is_empty() {
        return (BackendKind::Gpu, None);
    }
    let names = |f: &dyn Fn(&wgpu::AdapterInfo) -> bool| -> String {
        let v: Vec<String> = infos
            .iter()
            .filter(|i| f(i))
            .map(|i| i.name.clone())
            .collect();
        v.join(", ")
    };
    let is_cpu = |i: &wgpu::AdapterInfo| i.device_type == wgpu::DeviceType::Cpu;
    if infos.iter().all(is_cpu) {
        return (
            BackendKind::Cpu,
            Some(format!(
                "the only adapters are CPU devices ({}), where the CPU backend is faster",
                names(&is_cpu)
            )),
        );
    }
    (
        BackendKind::Gpu,
        Some(format!(
            "a GPU adapter is present ({})",
            names(&|i| !is_cpu(i))
        )),
    )
}

/// Refuses a `WGPU_BACKEND` naming no backend wgpu knows (wgpu would silently ignore it and
/// find no adapter).
pub fn check_wgpu_backend() -> Result<()> {
    const KNOWN: &[&str] = &[
        "vulkan", "vk", "metal", "mtl", "dx12", "d3d12", "gl", "gles", "opengl", "webgpu", "noop",
    ];
    let Ok(v) = std::env::var("WGPU_BACKEND") else {
        return Ok(());
    };
    for name in v.split(',').map(|s| s.trim().to_ascii_lowercase()) {
        if !name.is_empty() && !KNOWN.contains(&name.as_str()) {
            bail!(
                "WGPU_BACKEND={v:?}: unknown backend {name:?} (hdma's GPU path is built for vulkan; set WGPU_BACKEND=vulkan or unset it)"
            );
        }
    }
    Ok(())
}

/// The Vulkan loader complains on every start when the runtime dir of a headless session is
/// missing; give it a private one.
pub fn quiet_vulkan_loader() {
    let ok = std::env::var_os("XDG_RUNTIME_DIR")
        .map(|d| Path::new(&d).is_dir())
        .unwrap_or(false);
    if !ok {
        let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
        let dir = std::env::temp_dir().join(format!("hdma-runtime-{user}"));
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}
