//! Fuzzes the `.pgm` reader, then builds and verifies a tree of what it accepted.
#![no_main]
mod common;

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(img) = hdma::io::pgm::parse_pgm(Path::new("fuzz.pgm"), data) {
        common::image(&img, data.len());
    }
});
