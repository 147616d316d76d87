//! `hdma shaders`: the SPIR-V of every kernel.
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

/// `hdma shaders --spirv DIR`.
#[derive(Args, Clone)]
pub struct ShadersArgs {
    /// Folder for FILE.ENTRY.spv.
    #[arg(long)]
    pub spirv: PathBuf,
    /// Replace existing files.
    #[arg(long)]
    pub force: bool,
}

/// Runs `hdma shaders`.
pub fn run(args: &ShadersArgs) -> Result<i32> {
    for p in hdma::spirv::write_spirv(&args.spirv, args.force)? {
        println!("{}", p.display());
    }
    Ok(0)
}
