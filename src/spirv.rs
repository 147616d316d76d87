//! SPIR-V of every kernel, for renderers that load hdma's kernels into their own pipelines.
//! Each kernel is assembled exactly as the GPU backend loads it (params, envelope, bindings —
//! one storage binding per buffer — and the kernel), validated by naga and written by naga's
//! SPIR-V back end.
use crate::error::{Error, Result};
use crate::gpu::kernels::{kernel_source, Kernel, KernelDef};
use std::path::{Path, PathBuf};

/// SPIR-V words of one kernel's entry point (buffers in one binding each).
pub fn kernel_spirv(def: &KernelDef) -> Result<Vec<u32>> {
    let src = kernel_source(def, 1, 0);
    let label = format!("{}.wgsl:{}", def.file, def.entry);
    let module = naga::front::wgsl::parse_str(&src)
        .map_err(|e| Error::Gpu(format!("{label}: {}", e.emit_to_string(&src))))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| Error::Gpu(format!("{label}: {}", e.emit_to_string(&src))))?;
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: def.entry.to_string(),
    };
    naga::back::spv::write_vec(
        &module,
        &info,
        &naga::back::spv::Options::default(),
        Some(&pipeline),
    )
    .map_err(|e| Error::Gpu(format!("{label}: SPIR-V: {e}")))
}

/// Writes `FILE.ENTRY.spv` for every kernel into `dir` (created if needed); returns the paths.
pub fn write_spirv(dir: &Path, overwrite: bool) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = Vec::new();
    for def in Kernel::ALL.iter().map(|k| k.def()) {
        let words = kernel_spirv(def)?;
        let path = dir.join(format!("{}.{}.spv", def.file, def.entry));
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        crate::io::write_atomic(&path, overwrite, |w| {
            w.write_all(&bytes).map_err(|e| Error::io(&path, e))
        })?;
        out.push(path);
    }
    Ok(out)
}
