//! Fuzzes the `.longvol` reader, then builds and verifies a tree of what it accepted.
#![no_main]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::volume(
        hdma::io::vol::parse_longvol(std::path::Path::new("fuzz.longvol"), data),
        data.len(),
    )
});
