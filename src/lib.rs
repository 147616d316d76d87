//! hdma: sphere-trees of voxel objects from a Hierarchical Discrete Medial Axis
//! (Broutta, Coeurjolly, Sivignon), on the GPU through wgpu/Vulkan, with a bit-exact CPU twin.
#![warn(missing_docs)]
pub mod backend;
pub mod batch;
pub mod cpu;
pub mod error;
pub mod export;
pub mod gpu;
pub mod io;
pub mod layout;
pub mod limits;
pub mod medial;
pub mod mesh;
pub mod provenance;
pub mod render;
pub mod robot;
pub mod shapes;
pub mod spirv;
pub mod tree;
pub mod verify;
pub mod verify_mesh;
pub mod volume;

pub use error::{Error, Result};
