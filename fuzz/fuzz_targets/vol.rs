//! Fuzzes the `.vol` reader, then builds and verifies a tree of what it accepted.
#![no_main]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::volume(
        hdma::io::vol::parse_vol(std::path::Path::new("fuzz.vol"), data),
        data.len(),
    )
});
