//! Fuzzes the sphere-tree JSON reader, then runs the verifier and the plot on what it accepted
//! (see `common::tree_json`).
#![no_main]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| common::tree_json(data));
