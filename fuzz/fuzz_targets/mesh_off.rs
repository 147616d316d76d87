//! Fuzzes the `.off` mesh reader, then voxelizes what it accepted at a small resolution and
//! builds and verifies a tree of it.
#![no_main]
mod common;

use hdma::mesh::{voxelize, VoxelizeOptions};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(mesh) = hdma::mesh::formats::read_off(Path::new("fuzz.off"), data) else {
        return;
    };
    let opts = VoxelizeOptions {
        resolution: 1 + data.len() % 12,
        voxel_size: None,
        conservative: data.len() % 2 == 1,
    };
    if let Ok(v) = voxelize(&mesh, &opts, &mut |_| {}) {
        common::grid_tree(&v.grid, data.len());
    }
});
