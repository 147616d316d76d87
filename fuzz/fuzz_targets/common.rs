//! What every fuzz target does with an input its reader accepted: the rest of the pipeline a
//! user's file would go through, on the CPU, for grids small enough to keep the fuzzer fast.
//! Any error is fine; a panic, or a tree that fails its own verifier, is a finding.
#![allow(dead_code)]

use hdma::backend::CpuBackend;
use hdma::medial::Border;
use hdma::mesh::{voxelize, Mesh, VoxelizeOptions};
use hdma::tree::{build, Algorithm, BuildOptions};
use hdma::volume::{Grid, Image};
use std::path::Path;

/// Grids up to this many voxels are built and verified.
const MAX_BUILD: usize = 4096;

/// The volume targets: what a reader accepted is thresholded at 0 and, when small, built and
/// verified (`salt`, the input's length, picks the options).
pub fn volume(read: hdma::Result<Image>, salt: usize) {
    if let Ok(grid) = read.and_then(|img| img.threshold(0)) {
        grid_tree(&grid, salt);
    }
}

/// Builds a tree of a small `grid` (algorithm, factor and border picked by `salt`) and checks
/// that it verifies.
pub fn grid_tree(grid: &Grid, salt: usize) {
    if grid.len() > MAX_BUILD {
        return;
    }
    let opts = BuildOptions {
        algorithm: [Algorithm::Extended, Algorithm::Reversible, Algorithm::Tight][salt % 3],
        branch: 2 + (salt >> 4) % 7,
        nested: salt % 3 == 2 && salt & 32 != 0,
        factor: 2 + (salt >> 1) % 3,
        border: if salt & 8 == 0 {
            Border::Background
        } else {
            Border::Ignore
        },
        dag: false,
        check_leaves: false,
        ..Default::default()
    };
    let tree = match build(&mut CpuBackend, grid, &opts, &mut |_| {}) {
        Ok((tree, _)) => tree,
        // The builder's own consistency checks are findings, whatever the input.
        Err(e) if e.to_string().contains("internal:") => panic!("{e}"),
        Err(_) => return,
    };
    let report = hdma::verify::verify(&tree, grid);
    assert!(
        report.ok(),
        "tree of an accepted input fails: {:?}",
        report.problems
    );
}

/// The `.raw` target: the first bytes pick the extents and the voxel size a user would give
/// on the command line, the rest is the file.
pub fn raw(data: &[u8]) {
    if data.len() < 4 {
        return;
    }
    let axes = 2 + (data[0] & 1) as usize;
    let dims: Vec<usize> = data[1..1 + axes].iter().map(|&b| b as usize).collect();
    let bytes = [1, 2, 4, 8, 3, 0][(data[0] >> 1) as usize % 6];
    let body = &data[1 + axes..];
    volume(
        hdma::io::raw::parse_raw(Path::new("fuzz.raw"), body, &dims, bytes),
        data[0] as usize >> 4,
    );
}

/// The mesh targets: what a reader accepted is voxelized at a small resolution, then built.
pub fn mesh(read: hdma::Result<Mesh>, data: &[u8]) {
    let Ok(mesh) = read else {
        return;
    };
    let opts = VoxelizeOptions {
        resolution: 1 + data.len() % 12,
        voxel_size: None,
        conservative: data.len() % 2 == 1,
    };
    if let Ok(v) = voxelize(&mesh, &opts, &mut |_| {}) {
        grid_tree(&v.grid, data.len());
    }
}

/// The tree JSON target: the reader of `hdma verify`, `plot` and `render`, then the verifier
/// and the plot on what it accepted, against a grid of the tree's own extents.
pub fn tree_json(data: &[u8]) {
    let Ok(tree) = hdma::verify::parse_tree(Path::new("fuzz.json"), data) else {
        return;
    };
    let _ = hdma::export::plot::plot_svg(&tree, "fuzz");
    // What a library user or `render` does with a tree read from a file.
    let _ = hdma::layout::flatten(&tree);
    let world = hdma::export::World::default();
    let _ = hdma::export::choose_level(&tree, Some(8));
    for level in 0..tree.levels.len().min(4) {
        let _ = hdma::export::level_spheres(&tree, level, &world);
    }
    if tree.levels.iter().map(|l| l.spheres.len()).sum::<usize>() <= 4096 {
        let opts = hdma::export::sph::SphOptions {
            branch: None,
            levels: None,
        };
        if let Ok(sph) = hdma::export::sph::to_sph(&tree, &world, &opts) {
            let mut out = Vec::new();
            let _ = hdma::export::sph::write_sph(&mut out, Path::new("fuzz.sph"), &sph);
        }
    }
    let n = tree.dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if matches!(n, Some(n) if n <= MAX_BUILD) {
        if let Ok(grid) = Grid::from_fn(&tree.dims, |p| (p[0] + p[1] + p[2]) % 3 != 0) {
            let _ = hdma::verify::verify(&tree, &grid);
        }
    }
}
