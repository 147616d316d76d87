//! hdma: sphere-trees of voxel objects from a Hierarchical Discrete Medial Axis
//! (Broutta, Coeurjolly, Sivignon), on the GPU through wgpu/Vulkan, with a bit-exact CPU twin.
//!
//! A build takes a binary voxel [`volume::Grid`] (read with [`io`], voxelized from a mesh with
//! [`mesh`], or one of the built-in [`shapes`]), runs on a [`backend::Backend`] (the GPU one,
//! [`gpu::GpuBackend`], or the CPU twin, [`backend::CpuBackend`]) and gives a
//! [`tree::SphereTree`]: levels root first, each covering every object voxel (G1), every voxel
//! with a root-to-leaf chain of spheres that hold it (G2p), exact leaves (G3). [`verify`]
//! re-derives those guarantees from the tree and the grid alone; [`export`] writes the formats
//! other tools read; [`layout`] lays the tree out for a renderer's buffers.
//!
//! ```
//! # fn main() -> hdma::Result<()> {
//! use hdma::backend::CpuBackend;
//! use hdma::tree::{build, BuildOptions};
//! // A built-in shape (or hdma::io::read_grid(path, &Default::default(), 0)?).
//! let grid = hdma::shapes::parse_shape("torus:32")?;
//! // The GPU backend when there is a device, the CPU twin otherwise: same tree, bit for bit.
//! let (tree, stats) = match hdma::gpu::GpuBackend::new() {
//!     Ok(mut gpu) => build(&mut gpu, &grid, &BuildOptions::default(), &mut |_| {})?,
//!     Err(_) => build(&mut CpuBackend, &grid, &BuildOptions::default(), &mut |_| {})?,
//! };
//! assert!(hdma::verify::verify(&tree, &grid).ok());
//! let root = &tree.levels[0];
//! println!("{} levels, root radius {:.1}, built in {:?}", tree.levels.len(),
//!          root.spheres[0].radius, stats.total);
//! # Ok(()) }
//! ```
//!
//! On a renderer's own device: [`gpu::GpuContext::from_device`] borrows it (no handler or
//! callback replaced), [`gpu::required_limits`] says what to request,
//! [`gpu::GpuBackend::encode_medial_axis`] records into its encoder, [`tree::spawn_build`]
//! builds off its frame thread with progress and cancel, [`layout::upload_to`] puts the tree in
//! buffers of the usages it wants (`VERTEX` for instanced drawing). Without the default `cli`
//! feature the crate has no command-line dependency.
#![deny(missing_docs)]
pub mod backend;
#[doc(hidden)]
pub mod batch;
pub mod cpu;
pub mod error;
pub mod export;
#[doc(hidden)]
pub mod flags;
pub mod gpu;
pub mod io;
pub mod layout;
pub mod limits;
pub mod medial;
pub mod mesh;
#[doc(hidden)]
pub mod provenance;
pub mod render;
pub mod robot;
pub mod shapes;
#[doc(hidden)]
pub mod spirv;
pub mod tree;
pub mod verify;
#[doc(hidden)]
pub mod verify_mesh;
pub mod volume;

pub use error::{Error, Result};
pub use medial::{Ball, Border};
/// The wgpu this crate is built with: use `hdma::wgpu` to name the same types.
pub use wgpu;

/// The README's Rust examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
