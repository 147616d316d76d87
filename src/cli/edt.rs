//! `hdma edt`: the squared Euclidean distance transform, little-endian u32 per voxel.
use super::input::{check_and_load, Input, Output};
use super::{write_bytes, Common};
use anyhow::{Context, Result};
use clap::Args;
use hdma::backend::Backend;
use hdma::medial::Border;
use std::time::Instant;

/// `hdma edt INPUT -o OUT`.
#[derive(Args, Clone)]
pub struct EdtArgs {
    #[command(flatten)]
    pub input: Input,
    #[command(flatten)]
    pub output: Output,
    /// background: outside the grid is background; ignore: only in-grid background counts.
    #[arg(long, default_value = "background")]
    pub border: Border,
}

/// Runs `hdma edt` on `backend`.
pub fn run<B: Backend>(backend: &mut B, args: &EdtArgs, common: &Common) -> Result<i32> {
    let (output, border) = (&args.output, args.border);
    let (grid, name) = check_and_load(&args.input, output, false)?;
    let t = Instant::now();
    let field = backend.upload(&grid).context(name.clone())?;
    let dt = backend.edt(&field, border).context(name)?;
    if common.verbose {
        eprintln!(
            "hdma: edt of {:?} in {:.3} s",
            grid.dims(),
            t.elapsed().as_secs_f64()
        );
    }
    let bytes: Vec<u8> = dt.iter().flat_map(|&v| (v as u32).to_le_bytes()).collect();
    write_bytes(&output.out, output.force, &bytes)?;
    Ok(0)
}
