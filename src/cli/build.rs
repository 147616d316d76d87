//! `hdma build`: one sphere-tree, written in every format asked for (all or none).
use super::export::{check_units, write_outputs, ExportArgs};
use super::input::{check_output, load_build, Input};
use super::tree_args::TreeArgs;
use super::{error_line, Common};
use anyhow::{Context, Result};
use clap::Args;
use hdma::backend::Backend;
use hdma::tree::{build, BuildStats, SphereTree};
use hdma::volume::Grid;
use std::path::{Path, PathBuf};

/// `hdma build [INPUT | --shape S] [-o OUT] [...]`.
#[derive(Args, Clone)]
pub struct BuildArgs {
    #[command(flatten)]
    pub input: Input,
    /// Output JSON; without it only the summary is printed.
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub tree: TreeArgs,
    /// Also record the Sphere-DAG (Algorithm 1) parents of every sphere (reversible only).
    #[arg(long)]
    pub dag: bool,
    #[command(flatten)]
    pub export: ExportArgs,
}

/// Runs `hdma build` on `backend`.
pub fn run<B: Backend>(backend: &mut B, args: &BuildArgs, common: &Common) -> Result<i32> {
    let BuildArgs {
        input,
        out,
        force,
        tree: tree_args,
        dag,
        export,
    } = args;
    // Outputs are checked before the input is read: no one waits for a build that
    // cannot be written.
    tree_args.check()?;
    let outputs = export.outputs(out.as_deref())?;
    for (_, o) in &outputs {
        // A killed earlier build of this output leaves its temporary: removed here
        // (only that output's own, exactly matched, of a process that is gone).
        if let (Some(dir), Some(name)) = (o.parent(), o.file_name()) {
            let dir = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            let ours = [name.to_string_lossy().into_owned()].into();
            hdma::io::atomic::clean_stale_temps(dir, &ours, hdma::io::atomic::TEMP_GRACE);
        }
        check_output(o, &input.input, *force)?;
    }
    let is_mesh = input.mesh_path().is_some();
    check_units(&outputs, is_mesh, input.mesh.voxel_size)?;
    // A volume's world map before the read (a mesh's voxel size is checked when it
    // is voxelized).
    if !is_mesh {
        export.world(None, input.mesh.voxel_size)?;
    }
    let (grid, name, _, mesh_world, surface) = load_build(input)?;
    export
        .world(mesh_world, input.mesh.voxel_size)?
        .check_span(grid.dims())?;
    let opts = tree_args.options(*dag);
    // Per-level progress with -v, or on a terminal for inputs big enough to wait for.
    let verbose = common.verbose
        || (grid.len() >= 1 << 24 && std::io::IsTerminal::is_terminal(&std::io::stderr()));
    let mut progress = |s: &str| {
        if verbose {
            eprintln!("hdma: {s}");
        }
    };
    let (mut tree, stats) = build(backend, &grid, &opts, &mut progress).context(name.clone())?;
    if let Some(s) = &surface {
        hdma::mesh::bound::bound_tree(&mut tree, s).context(name.clone())?;
        hdma::tree::recount(&mut tree, &grid);
    }
    let world = export.world(mesh_world, input.mesh.voxel_size)?;
    let (wrote, failed) = write_outputs(&tree, &outputs, *force, export, &world);
    print_summary(&name, &grid, &tree, &stats, &backend.describe());
    for o in wrote {
        println!("wrote {}", o.display());
    }
    for e in &failed {
        eprintln!("hdma: error: {}", error_line(e));
    }
    Ok(if failed.is_empty() { 0 } else { 2 })
}

/// The tree's summary on stdout: grid, levels, stage times.
pub fn print_summary(name: &str, grid: &Grid, tree: &SphereTree, stats: &BuildStats, device: &str) {
    let tight = tree.algorithm == hdma::tree::Algorithm::Tight;
    println!(
        "{name}: {:?} grid, {} object voxels, {:?} tree{}{}, on {device}",
        grid.dims(),
        tree.object_voxels,
        tree.algorithm,
        if tight {
            String::new()
        } else {
            format!(", factor {}", tree.factor)
        },
        if tree.nested { ", nested" } else { "" },
    );
    if tight {
        println!("{:>5} {:>9} {:>9}", "level", "spheres", "error %");
    } else {
        println!(
            "{:>5} {:>6} {:>16} {:>9} {:>9}",
            "level", "scale", "grid", "spheres", "error %"
        );
    }
    for (i, l) in tree.levels.iter().enumerate() {
        if tight {
            println!("{:>5} {:>9} {:>9.3}", i, l.spheres.len(), l.error_percent);
            continue;
        }
        println!(
            "{:>5} {:>6} {:>16} {:>9} {:>9.3}",
            i,
            l.scale,
            format!("{:?}", l.dims),
            l.spheres.len(),
            l.error_percent
        );
    }
    println!(
        "time {:.3} s (medial axis {:.3}, OR {:.3}, linking {:.3}, extension {:.3}, fitting {:.3}, errors {:.3})",
        stats.total.as_secs_f64(),
        stats.medial_axis.as_secs_f64(),
        stats.or_reduce.as_secs_f64(),
        stats.linking.as_secs_f64(),
        stats.extension.as_secs_f64(),
        stats.fitting.as_secs_f64(),
        stats.error.as_secs_f64()
    );
}
