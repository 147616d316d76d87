//! Set-up costs of the GPU backend, for `hdma bench`: compiling the kernels once more on an
//! open device splits [`GpuContext::new`] into device creation and pipeline compilation.
//! (Kept outside `src/gpu/` because the kernel set is crate-private there.)
use crate::error::Result;
use crate::gpu::GpuContext;

/// Compiles every one-chunk kernel again on `ctx`'s device (what [`GpuContext::new`] did after
/// opening it) and drops the result.
pub fn compile_kernels_again(ctx: &GpuContext) -> Result<()> {
    let again = crate::gpu::kernels::Kernels::new(ctx.device())?;
    drop(again);
    Ok(())
}
