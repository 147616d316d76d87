//! The commands of the `hdma` binary, one file each, and the pieces they share: the backend
//! choice ([`backend`]), input loading ([`input`]), the tree options ([`tree_args`]) and the
//! export writing ([`export`]).
pub mod backend;
pub mod batch;
pub mod bench;
pub mod build;
pub mod edt;
pub mod export;
pub mod input;
pub mod plot;
pub mod rdma;
pub mod render;
pub mod robot;
pub mod shaders;
pub mod tree_args;
pub mod verify;

use clap::Args;

/// The built-in object used when no input is given.
pub const DEFAULT_SHAPE: &str = "balls:96";

/// The options every command takes.
#[derive(Args, Clone)]
pub struct Common {
    /// Where the per-voxel stages run: gpu (Vulkan through wgpu), cpu, or auto (the faster
    /// one: cpu when the only adapters are CPU devices such as lavapipe, llvmpipe or
    /// SwiftShader, gpu otherwise; cpu without an adapter).
    #[arg(long, value_enum, default_value_t = backend::BackendKind::Auto, global = true)]
    pub backend: backend::BackendKind,
    /// Print the device and per-level progress.
    #[arg(short, long, global = true)]
    pub verbose: bool,
}

/// The error and its causes on one line, each cause once: library errors already carry their
/// source's text in their own message.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if line.contains(&s) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&s);
    }
    hdma::flags::as_flags(&line)
}

/// Writes `bytes` to `out` atomically (replacing it only with `force`).
pub fn write_bytes(out: &std::path::Path, force: bool, bytes: &[u8]) -> anyhow::Result<()> {
    hdma::io::write_atomic(out, force, |w| {
        w.write_all(bytes).map_err(|e| hdma::Error::io(out, e))
    })?;
    Ok(())
}
