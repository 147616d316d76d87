//! Fuzzes the `.off` mesh reader, then voxelizes what it accepted at a small resolution and
//! builds and verifies a tree of it (see `common::mesh`).
#![no_main]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::mesh(
        hdma::mesh::formats::read_off(std::path::Path::new("fuzz.off"), data),
        data,
    )
});
