//! One level as flat JSON, the way robot tools (e.g. cuRobo-style sphere lists) read it:
//! `[{"origin":[x,y,z],"radius":r}, ...]`.
use super::{io_err, WorldSphere};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// One entry of the flat list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlatSphere {
    /// Centre in world units.
    pub origin: [f64; 3],
    /// Radius in world units.
    pub radius: f64,
}

/// Writes `spheres` as a flat JSON list; `path` names the file in errors.
pub fn write_flat(w: &mut dyn Write, path: &Path, spheres: &[WorldSphere]) -> Result<()> {
    let list: Vec<FlatSphere> = spheres
        .iter()
        .map(|s| FlatSphere {
            origin: s.center,
            radius: s.radius,
        })
        .collect();
    serde_json::to_writer(&mut *w, &list).map_err(|e| Error::format(path, e.to_string()))?;
    w.write_all(b"\n").map_err(io_err(path))
}

/// Reads a flat JSON list.
pub fn read_flat(path: &Path) -> Result<Vec<FlatSphere>> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))
}
