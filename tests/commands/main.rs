//! The command line's tests, in one binary (linking is most of a test build's time): every
//! command run as a user would (the `hdma` binary in a child process), batches, exports,
//! readers, meshes, robots, and the catalogue of bad inputs with their exact messages.
#[path = "../common/mod.rs"]
mod common;

mod batch;
mod bench_cli;
mod catalogue;
mod cli;
mod export;
mod io;
mod mesh;
mod mesh_bound;
mod robot;
mod robot_formats;
