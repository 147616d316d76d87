//! Fuzzes the sphere-tree JSON reader used by `hdma verify`, `plot` and `render`, then runs
//! the verifier and the plot on what it accepted, against a grid of the tree's own extents.
#![no_main]

use hdma::volume::Grid;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(tree) = hdma::verify::parse_tree(Path::new("fuzz.json"), data) else {
        return;
    };
    let _ = hdma::export::plot::plot_svg(&tree, "fuzz");
    let n = tree.dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if matches!(n, Some(n) if n <= 4096) {
        if let Ok(grid) = Grid::from_fn(&tree.dims, |p| (p[0] + p[1] + p[2]) % 3 != 0) {
            let _ = hdma::verify::verify(&tree, &grid);
        }
    }
});
