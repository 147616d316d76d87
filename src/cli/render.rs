//! `hdma render`: one level's spheres over the object, shaded, as a PNG.
use super::input::{check_output, load, refuse_same, Input};
use super::write_bytes;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::PathBuf;

/// `hdma render TREE INPUT -o OUT.png`.
#[derive(Args, Clone)]
pub struct RenderArgs {
    /// The tree JSON written by `hdma build`.
    pub tree: PathBuf,
    #[command(flatten)]
    pub input: Input,
    /// Level to draw (0 = root level; default: the middle level).
    #[arg(long)]
    pub level: Option<usize>,
    /// Number of views side by side (1 to 3).
    #[arg(long, default_value_t = 3)]
    pub views: usize,
    /// Size of each view in pixels.
    #[arg(long, default_value_t = 384)]
    pub size: u32,
    /// Output PNG.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Runs `hdma render` (on the GPU whatever `--backend` says: the spheres are drawn there).
pub fn run(args: &RenderArgs) -> Result<i32> {
    let RenderArgs {
        tree: tree_path,
        input,
        level,
        views,
        size,
        out,
        force,
    } = args;
    let (level, views, size, force) = (*level, *views, *size, *force);
    if !(1..=3).contains(&views) {
        bail!("--views {views}: expected 1, 2 or 3");
    }
    if !(16..=4096).contains(&size) {
        bail!("--size {size}: expected 16 to 4096 pixels");
    }
    check_output(out, &input.input, force)?;
    refuse_same(out, tree_path, "tree")?;
    let tree = hdma::verify::read_tree(tree_path)?;
    let (grid, _, _) = load(input, None, false)?;
    let level = level.unwrap_or(tree.levels.len() / 2);
    let ctx = hdma::gpu::GpuContext::new().context("render needs a Vulkan adapter")?;
    let dirs = [[-1.0, -0.8, -0.6], [0.0, -1.0, -0.25], [-1.0, 0.0, -0.25]];
    let mut imgs = Vec::new();
    for dir in dirs.iter().take(views) {
        let opts = hdma::render::RenderOptions {
            level,
            width: size,
            height: size,
            view_dir: *dir,
            ..Default::default()
        };
        imgs.push(
            hdma::render::render_level(&ctx, &tree, &grid, &opts)
                .with_context(|| tree_path.display().to_string())?,
        );
    }
    // Side by side.
    let w = size * views as u32;
    let mut rgba = vec![0u8; (w * size * 4) as usize];
    for (v, img) in imgs.iter().enumerate() {
        for y in 0..size as usize {
            let src = &img.rgba[y * size as usize * 4..(y + 1) * size as usize * 4];
            let dst = (y * w as usize + v * size as usize) * 4;
            rgba[dst..dst + src.len()].copy_from_slice(src);
        }
    }
    let img = hdma::render::Image {
        width: w,
        height: size,
        rgba,
    };
    let bytes = hdma::render::encode_png(&img)?;
    write_bytes(out, force, &bytes)?;
    let l = &tree.levels[level];
    println!(
        "wrote {}: level {level} of {} ({} spheres, error {:.2} %), {views} view(s)",
        out.display(),
        tree.levels.len(),
        l.spheres.len(),
        l.error_percent
    );
    Ok(0)
}
