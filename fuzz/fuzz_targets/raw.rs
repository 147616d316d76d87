//! Fuzzes the `.raw` reader: the first bytes pick the extents and the voxel size that a user
//! would give on the command line, the rest is the file.
#![no_main]
mod common;

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let axes = 2 + (data[0] & 1) as usize;
    let dims: Vec<usize> = data[1..1 + axes].iter().map(|&b| b as usize).collect();
    let bytes = [1, 2, 4, 8, 3, 0][(data[0] >> 1) as usize % 6];
    let body = &data[1 + axes..];
    if let Ok(img) = hdma::io::raw::parse_raw(Path::new("fuzz.raw"), body, &dims, bytes) {
        common::image(&img, data[0] as usize >> 4);
    }
});
