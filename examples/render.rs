//! Renders one level of a sphere-tree over its object offscreen (wgpu compute ray-casting of
//! the flat node buffer) and writes a PNG:
//!
//! ```sh
//! cargo run --release --example render -- [--shape torus:64 | FILE] [--level K] [--size WxH] --out level.png
//! ```
//!
//! The tree is built on the GPU ([`hdma::gpu::GpuBackend`]); the picture comes from
//! [`hdma::render::render_level`], on the same device.
use hdma::gpu::{GpuBackend, GpuContext};
use hdma::render::{render_level, write_png, RenderOptions};
use hdma::tree::{build, BuildOptions};
use std::path::PathBuf;
use std::sync::Arc;

fn usage() -> ! {
    eprintln!(
        "usage: render [--shape NAME[:SIZE[:SEED]] | FILE] [--level K] [--size WxH] \
         [--threshold T] --out OUT.png"
    );
    std::process::exit(2)
}

fn run() -> hdma::Result<()> {
    let mut shape: Option<String> = None;
    let mut file: Option<PathBuf> = None;
    let mut level: Option<usize> = None;
    let mut out: Option<PathBuf> = None;
    let mut size = (512u32, 512u32);
    let mut threshold = 0u64;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| usage());
        match a.as_str() {
            "--shape" => shape = Some(value()),
            "--level" => level = Some(value().parse().unwrap_or_else(|_| usage())),
            "--out" | "-o" => out = Some(PathBuf::from(value())),
            "--threshold" => threshold = value().parse().unwrap_or_else(|_| usage()),
            "--size" => {
                let v = value();
                let (w, h) = v.split_once('x').unwrap_or_else(|| usage());
                size = (
                    w.parse().unwrap_or_else(|_| usage()),
                    h.parse().unwrap_or_else(|_| usage()),
                );
            }
            "-h" | "--help" => usage(),
            s if s.starts_with('-') => usage(),
            s => file = Some(PathBuf::from(s)),
        }
    }
    let Some(out) = out else { usage() };
    let grid = match (&shape, &file) {
        (Some(_), Some(_)) => usage(),
        (_, Some(f)) => hdma::io::read_grid(f, &Default::default(), threshold)?,
        (s, None) => hdma::shapes::parse_shape(s.as_deref().unwrap_or("torus:64"))?,
    };
    let ctx = Arc::new(GpuContext::new()?);
    let mut backend = GpuBackend::with_context(ctx.clone())?;
    let (tree, _) = build(&mut backend, &grid, &BuildOptions::default(), &mut |_| {})?;
    let level = level.unwrap_or(tree.levels.len() / 2);
    let opts = RenderOptions {
        level,
        width: size.0,
        height: size.1,
        ..Default::default()
    };
    let img = render_level(&ctx, &tree, &grid, &opts)?;
    write_png(&out, &img)?;
    let l = tree.levels.get(level);
    println!(
        "{}: level {level} of {} ({} spheres, error {:.2} %), {}x{}, on {}",
        out.display(),
        tree.levels.len(),
        l.map_or(0, |l| l.spheres.len()),
        l.map_or(0.0, |l| l.error_percent),
        size.0,
        size.1,
        ctx.describe()
    );
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("render: error: {e}");
        std::process::exit(2);
    }
}
