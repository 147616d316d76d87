//! Exports of a sphere-tree for other tools: the Bradshaw/O'Sullivan spheretree toolkit's
//! `.sph` ([`sph`]), flat per-level JSON as robot tools read it ([`flat`]), URDF collision
//! spheres ([`urdf`]) and a Wavefront `.obj` of a level's spheres as UV-sphere meshes
//! ([`obj`]).
//!
//! Every export works in world units: a tree's centres and radii are in the input's
//! voxel-index space, and [`World`] maps them as `world = origin + voxel_size · c`,
//! `r_world = voxel_size · r` (for meshes, the mesh's own coordinates and units).
use crate::error::{Error, Result};
use crate::tree::SphereTree;
use std::path::{Path, PathBuf};

pub mod flat;
pub mod obj;
pub mod plot;
pub mod sph;
pub mod urdf;

/// The map from voxel-index space to world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct World {
    /// World position of voxel-index coordinates (0, 0, 0).
    pub origin: [f64; 3],
    /// World length of one voxel.
    pub voxel_size: f64,
}

impl Default for World {
    fn default() -> Self {
        World {
            origin: [0.0; 3],
            voxel_size: 1.0,
        }
    }
}

impl World {
    /// Checks that the voxel size is positive and everything is finite.
    pub fn check(&self) -> Result<()> {
        if !(self.voxel_size.is_finite() && self.voxel_size > 0.0) {
            return Err(Error::Invalid(format!(
                "voxel size {}: expected a positive number",
                self.voxel_size
            )));
        }
        if self.origin.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "origin {:?}: expected finite numbers",
                self.origin
            )));
        }
        // Half a voxel (the smallest radius) must stay a normal number.
        if !(self.voxel_size / 2.0).is_normal() {
            return Err(Error::Invalid(format!(
                "voxel size {:e}: too small to give finite, non-zero world radii",
                self.voxel_size
            )));
        }
        Ok(())
    }

    /// Checks that the world coordinates of a grid of extents `dims` (and of spheres reaching
    /// up to the grid's size past it) stay finite.
    pub fn check_span(&self, dims: &[usize]) -> Result<()> {
        let n = dims.iter().copied().max().unwrap_or(1) as f64;
        let reach = self.voxel_size * (4.0 * n + 4.0);
        if self.origin.iter().any(|o| !(o.abs() + reach).is_finite()) {
            return Err(Error::Invalid(format!(
                "origin {:?} and voxel size {:e}: the world coordinates of a {dims:?} grid overflow (not finite)",
                self.origin, self.voxel_size
            )));
        }
        Ok(())
    }
    /// World position of a centre given in voxel-index coordinates (1 to 3 axes; missing axes
    /// are 0).
    pub fn point(&self, c: &[f64]) -> [f64; 3] {
        let mut p = self.origin;
        for (a, v) in c.iter().take(3).enumerate() {
            p[a] += self.voxel_size * v;
        }
        p
    }
    /// World length of a length given in voxels.
    pub fn length(&self, r: f64) -> f64 {
        self.voxel_size * r
    }
}

/// An output format of `hdma build`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Format {
    /// The whole tree as hdma's JSON (schema in the README).
    Json,
    /// The spheretree toolkit's `.sph`: a complete B-ary tree, breadth first.
    Sph,
    /// One level as `[{"origin":[x,y,z],"radius":r}, ...]`.
    Flat,
    /// One level as URDF collision spheres of one link.
    Urdf,
    /// One level as UV-sphere meshes in a Wavefront `.obj`.
    Obj,
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "json" => Ok(Format::Json),
            "sph" => Ok(Format::Sph),
            "flat" => Ok(Format::Flat),
            "urdf" => Ok(Format::Urdf),
            "obj" => Ok(Format::Obj),
            _ => Err(Error::Invalid(format!(
                "format '{s}': expected json, sph, flat, urdf or obj"
            ))),
        }
    }
}

impl Format {
    /// The file ending this format's output gets in place of the base path's extension.
    pub fn suffix(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Sph => "sph",
            Format::Flat => "flat.json",
            Format::Urdf => "urdf",
            Format::Obj => "obj",
        }
    }
    /// The output path of this format for the base path `base` (`--out`): JSON keeps `base`
    /// as given, the others swap their ending in (`tree.json` → `tree.sph`, `tree.flat.json`,
    /// `tree.urdf`, `tree.obj`).
    pub fn path_for(self, base: &Path) -> PathBuf {
        if self == Format::Json {
            return base.to_path_buf();
        }
        let stem = base
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "tree".into());
        base.with_file_name(format!("{stem}.{}", self.suffix()))
    }
}

/// The index (root first) of the finest level with at most `max_spheres` spheres; the leaves
/// without a limit. An error when even the root level has more.
pub fn choose_level(tree: &SphereTree, max_spheres: Option<usize>) -> Result<usize> {
    if tree.levels.is_empty() {
        return Err(Error::Invalid("the tree has no level".into()));
    }
    let Some(k) = max_spheres else {
        return Ok(tree.levels.len() - 1);
    };
    tree.levels
        .iter()
        .rposition(|l| l.spheres.len() <= k)
        .ok_or_else(|| {
            Error::Invalid(format!(
                "--max-spheres {k}: even the coarsest level has {} spheres",
                tree.levels[0].spheres.len()
            ))
        })
}

/// One sphere in world units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldSphere {
    /// Centre.
    pub center: [f64; 3],
    /// Radius.
    pub radius: f64,
}

/// The spheres of level `level` (root first) of `tree`, in world units, each distinct sphere
/// once, in order: a tree's level can list one ball more than once (the copies of a big leaf
/// set's ball, one per orthant, under different parents), and a flat set needs it once.
pub fn level_spheres(tree: &SphereTree, level: usize, world: &World) -> Result<Vec<WorldSphere>> {
    let l = tree.levels.get(level).ok_or_else(|| {
        Error::Invalid(format!(
            "level {level}: the tree has {} levels",
            tree.levels.len()
        ))
    })?;
    let mut seen = std::collections::HashSet::new();
    Ok(l.spheres
        .iter()
        .filter(|s| {
            let bits: Vec<u64> = s.center.iter().map(|c| c.to_bits()).collect();
            seen.insert((bits, s.radius.to_bits()))
        })
        .map(|s| WorldSphere {
            center: world.point(&s.center),
            radius: world.length(s.radius),
        })
        .collect())
}

/// A name usable as an XML attribute and a URDF link name: letters, digits, `_`, `-` and `.`
/// kept, anything else turned into `_`.
pub fn sanitize_name(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "object".into()
    } else {
        s
    }
}

/// Maps a write error on `path` to the crate's error.
pub(crate) fn io_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::io(path, e)
}

/// A tree with its world placement, as written to JSON: the tree's fields, then `origin` and
/// `voxel_size` (readers of the plain schema, `hdma verify` included, ignore them).
#[derive(serde::Serialize)]
struct TreeWithWorld<'a> {
    #[serde(flatten)]
    tree: &'a SphereTree,
    origin: [f64; 3],
    voxel_size: f64,
}

/// The optional placement fields of a tree file.
#[derive(serde::Deserialize)]
struct WorldFields {
    origin: Option<[f64; 3]>,
    voxel_size: Option<f64>,
}

/// Writes `tree` as hdma's JSON (one line and a newline), with top-level `origin` and
/// `voxel_size` fields when `world` is given.
pub fn write_tree_json(
    w: &mut dyn std::io::Write,
    path: &Path,
    tree: &SphereTree,
    world: Option<&World>,
) -> Result<()> {
    let r = match world {
        Some(wd) => serde_json::to_writer(
            &mut *w,
            &TreeWithWorld {
                tree,
                origin: wd.origin,
                voxel_size: wd.voxel_size,
            },
        ),
        None => serde_json::to_writer(&mut *w, tree),
    };
    r.map_err(|e| Error::format(path, e.to_string()))?;
    w.write_all(b"\n").map_err(io_err(path))
}

/// The placement a tree file records (`origin`, `voxel_size`), the identity when absent.
pub fn read_world(path: &Path) -> Result<World> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let f: WorldFields =
        serde_json::from_slice(&bytes).map_err(|e| Error::format(path, e.to_string()))?;
    let w = World {
        origin: f.origin.unwrap_or([0.0; 3]),
        voxel_size: f.voxel_size.unwrap_or(1.0),
    };
    w.check().map_err(|e| Error::format(path, e.to_string()))?;
    Ok(w)
}
