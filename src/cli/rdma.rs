//! `hdma rdma`: the reduced discrete medial axis, one ball per line.
use super::input::{check_and_load, Input, Output};
use super::{write_bytes, Common};
use anyhow::{Context, Result};
use clap::Args;
use hdma::backend::Backend;
use hdma::medial::Border;
use hdma::volume::coords;

/// `hdma rdma INPUT -o OUT`.
#[derive(Args, Clone)]
pub struct RdmaArgs {
    #[command(flatten)]
    pub input: Input,
    #[command(flatten)]
    pub output: Output,
    #[arg(long, default_value = "background")]
    pub border: Border,
}

/// Runs `hdma rdma` on `backend`.
pub fn run<B: Backend>(backend: &mut B, args: &RdmaArgs, common: &Common) -> Result<i32> {
    let (output, border) = (&args.output, args.border);
    let (grid, name) = check_and_load(&args.input, output, true)?;
    let field = backend.upload(&grid).context(name.clone())?;
    let (_, balls) = backend.medial_axis(&field, border).context(name)?;
    let d3 = grid.dims3();
    let mut text = String::with_capacity(balls.len() * 16);
    for b in &balls {
        let c = coords(d3, b.index as usize);
        let cs: Vec<String> = c[..grid.d()].iter().map(|v| v.to_string()).collect();
        text.push_str(&format!("{} {}\n", cs.join(" "), b.r2));
    }
    write_bytes(&output.out, output.force, text.as_bytes())?;
    if common.verbose {
        eprintln!("hdma: {} balls", balls.len());
    }
    Ok(0)
}
