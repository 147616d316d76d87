//! Fuzzes the `.sph` reader (the spheretree toolkit's format).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = hdma::export::sph::parse_sph(Path::new("fuzz.sph"), data);
});
