//! What every fuzz target does with an input its reader accepted: the rest of the pipeline a
//! user's file would go through, on the CPU, for grids small enough to keep the fuzzer fast.
//! Any error is fine; a panic, or a tree that fails its own verifier, is a finding.
#![allow(dead_code)]

use hdma::backend::CpuBackend;
use hdma::cpu::edt::Border;
use hdma::tree::{build, Algorithm, BuildOptions};
use hdma::volume::{Grid, Image};

/// Grids up to this many voxels are built and verified.
const MAX_BUILD: usize = 4096;

/// Thresholds `img` at 0 and, when small, builds and verifies a tree of it.
pub fn image(img: &Image, salt: usize) {
    if let Ok(grid) = img.threshold(0) {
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
        algorithm: if salt & 1 == 0 {
            Algorithm::Extended
        } else {
            Algorithm::Reversible
        },
        factor: 2 + (salt >> 1) % 3,
        border: if salt & 8 == 0 {
            Border::Background
        } else {
            Border::Ignore
        },
        dag: false,
    };
    let Ok((tree, _)) = build(&mut CpuBackend, grid, &opts, &mut |_| {}) else {
        return;
    };
    let report = hdma::verify::verify(&tree, grid);
    assert!(report.ok(), "tree of an accepted input fails: {:?}", report.problems);
}
