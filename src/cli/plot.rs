//! `hdma plot`: spheres and error per level of one or more trees, as an SVG.
use super::input::refuse_same;
use super::write_bytes;
use anyhow::{Context, Result};
use clap::Args;
use hdma::io::check_writable;
use std::path::PathBuf;

/// `hdma plot TREE... -o OUT.svg`.
#[derive(Args, Clone)]
pub struct PlotArgs {
    /// Tree JSON files written by `hdma build`.
    #[arg(required = true)]
    pub trees: Vec<PathBuf>,
    /// Extra curves from a CSV file of lines `label,spheres,error_percent` (e.g. a peer
    /// tool measured by benches/toolkit.sh), drawn dashed.
    #[arg(long)]
    pub series: Option<PathBuf>,
    /// Title of the panels (default: the file name).
    #[arg(long)]
    pub title: Option<String>,
    /// Output SVG.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Runs `hdma plot`.
pub fn run(args: &PlotArgs) -> Result<i32> {
    let (tree_paths, out, force) = (&args.trees, &args.out, args.force);
    let (series, title) = (args.series.as_deref(), args.title.as_deref());
    check_writable(out, force)?;
    let mut trees = Vec::new();
    for p in tree_paths {
        refuse_same(out, p, "input")?;
        let t = hdma::verify::read_tree(p)?;
        let label = format!(
            "{} ({:?})",
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            t.algorithm
        )
        .to_lowercase();
        trees.push((t, label));
    }
    let title = match (title, tree_paths.as_slice()) {
        (Some(t), _) => t.to_string(),
        (None, [one]) => one
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        (None, _) => format!("{} trees", tree_paths.len()),
    };
    let mut curves: Vec<hdma::export::plot::Series> = trees
        .iter()
        .map(|(t, l)| hdma::export::plot::tree_series(t, l))
        .collect();
    if let Some(p) = series {
        let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
        let more = hdma::export::plot::parse_series_csv(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        curves.extend(more);
    }
    let svg = hdma::export::plot::plot_series(&curves, &title);
    write_bytes(out, force, svg.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(0)
}
