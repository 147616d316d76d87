//! The library's tests, in one binary (linking is most of a test build's time): every stage
//! against its CPU twin, brute force and DGtal's gold files; trees and their guarantees on
//! random shapes; the kernels through naga and SPIR-V; the renderer hand-over; the fuzz corpus.
#[path = "../common/mod.rs"]
mod common;

mod adoption;
mod ash;
mod cpu_exact;
mod dgtal_trees;
mod fused_exact;
mod fuzz_corpus;
mod gpu;
mod gpu_trees;
mod instanced;
mod layout;
mod properties;
mod render_example;
mod shaders;
mod spirv;
mod surface;
