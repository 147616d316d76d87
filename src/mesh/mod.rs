//! Mesh input: readers for `.obj`, `.stl`, `.off` and `.ply` ([`formats`]) and solid
//! voxelization ([`voxelize()`]) into a [`Grid`](crate::volume::Grid) with the mesh→grid placement kept as a
//! [`World`](crate::export::World), so that exported spheres come out in the mesh's own coordinates and units:
//! `world = origin + voxel_size · (voxel-index coordinates)`.
use crate::error::{Error, Result};

use std::path::Path;

pub mod bound;
pub mod clip;
pub mod formats;
pub mod polyhedra;
mod voxelize;

pub use voxelize::{boundary_edges, consistently_oriented, voxelize, VoxelizeOptions, Voxelized};

/// The mesh file extensions (lower case, without the dot).
pub const EXTENSIONS: &[&str] = &["obj", "stl", "off", "ply"];

/// A triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as indices into `vertices` (checked by the readers).
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// The mesh with every vertex mapped by `f`.
    pub fn map(&self, f: impl Fn([f64; 3]) -> [f64; 3]) -> Mesh {
        Mesh {
            vertices: self.vertices.iter().map(|&v| f(v)).collect(),
            triangles: self.triangles.clone(),
        }
    }
    /// Writes the mesh as a Wavefront `.obj` text.
    pub fn to_obj(&self) -> String {
        let mut s = String::new();
        for v in &self.vertices {
            s.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2]));
        }
        for t in &self.triangles {
            s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
        }
        s
    }
}

/// Whether `path` has a mesh extension.
pub fn is_mesh_path(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Reads a mesh, choosing the format from the extension of `path`; a mesh without triangles
/// is an error.
pub fn read_mesh(path: &Path) -> Result<Mesh> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    let bytes = crate::io::read_file(path)?;
    let m = match ext.as_str() {
        "obj" => formats::read_obj(path, &bytes)?,
        "stl" => formats::read_stl(path, &bytes)?,
        "off" => formats::read_off(path, &bytes)?,
        "ply" => formats::read_ply(path, &bytes)?,
        _ => {
            return Err(Error::format(
                path,
                "not a mesh: supported mesh formats are .obj, .stl, .off, .ply",
            ))
        }
    };
    if m.triangles.is_empty() {
        return Err(Error::format(path, "the mesh has no faces"));
    }
    Ok(m)
}

/// Reads and voxelizes a mesh file; `warn` hears the non-watertight warning.
pub fn load_mesh(
    path: &Path,
    opts: &VoxelizeOptions,
    warn: &mut dyn FnMut(&str),
) -> Result<Voxelized> {
    let m = read_mesh(path)?;
    let v = voxelize(&m, opts, warn).map_err(|e| match e {
        Error::Invalid(msg) | Error::Format { msg, .. } => Error::format(path, msg),
        Error::Dims { dims, msg } => Error::format(path, format!("grid {dims:?}: {msg}")),
        Error::Memory(msg) => Error::format(path, format!("not enough memory: {msg}")),
        e => e,
    })?;
    if v.grid.count() == 0 {
        return Err(Error::format(
            path,
            format!(
                "the mesh encloses no voxel centre at voxel size {} (a flat or open surface? try VoxelizeOptions::conservative or a finer VoxelizeOptions::resolution)",
                v.world.voxel_size
            ),
        ));
    }
    Ok(v)
}
