//! Fuzzes the `.raw` reader (see `common::raw`), then builds and verifies what it accepted.
#![no_main]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| common::raw(data));
