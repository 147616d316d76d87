//! Fuzzes the `.pgm3d` reader, then builds and verifies a tree of what it accepted.
#![no_main]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::volume(
        hdma::io::pgm::parse_pgm3d(std::path::Path::new("fuzz.pgm3d"), data),
        data.len(),
    )
});
