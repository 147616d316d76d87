//! Headless batch processing: many inputs, one device, resumable, shardable.
//!
//! Inputs are files (volumes, meshes, URDF robots), folders (searched recursively for the
//! supported extensions), manifests (any other file: one input per line, relative to the
//! manifest; `#` starts a comment) and built-in shapes written `shape:NAME[:SIZE[:SEED]]`.
//! A mesh is voxelized and bounded as `hdma build` does ([`BatchExtras::voxelize`]); a robot
//! is spherized as `hdma robot` does, into the folder `NAME/`. The list is sorted, so `--shard I/N` (every N-th item from
//! the I-th) splits it the same way in every process: N array tasks cover it exactly once.
//! Reading the next input and writing the previous tree run on their own threads while the
//! current item is built, so one device stays busy.
mod items;
mod record;
mod run;

pub use items::{
    check_names, collect_items, collect_items_noted, lossless_name, parse_shard, shard,
};
pub use record::{input_identity, is_complete, option_record};
pub use run::run_batch;

use crate::io::ReadOptions;
use crate::tree::BuildOptions;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Where an item comes from.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Source {
    /// A volume file.
    File(PathBuf),
    /// A mesh file (voxelized).
    Mesh(PathBuf),
    /// A URDF robot (spherized into a folder).
    Robot(PathBuf),
    /// A built-in shape spec (`NAME[:SIZE[:SEED]]`).
    Shape(String),
}

/// One input of a batch and the name of its output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Item {
    /// Where the input comes from.
    pub source: Source,
    /// Output file name inside the output folder (unique within the batch).
    pub output: String,
}

impl Item {
    /// The input as the user wrote it.
    pub fn label(&self) -> String {
        match &self.source {
            Source::File(p) | Source::Mesh(p) | Source::Robot(p) => p.display().to_string(),
            Source::Shape(s) => format!("shape:{s}"),
        }
    }
}

/// Options of a batch.
#[derive(Clone, Debug)]
pub struct BatchOptions {
    /// Folder the outputs and the summary are written to.
    pub out_dir: PathBuf,
    /// Options of each tree's build.
    pub build: BuildOptions,
    /// Volumes: the object is `value > threshold`.
    pub threshold: u64,
    /// How volume files are read (`.raw` header options).
    pub read: ReadOptions,
    /// Rebuild items whose output exists.
    pub force: bool,
    /// How many inputs may be read ahead of the one being built.
    pub prefetch: usize,
    /// Name of the summary file inside `out_dir` (JSON lines, appended).
    pub summary: String,
    /// Meshes, robots and export formats.
    pub extra: BatchExtras,
}

/// The options of a batch beyond volumes: how meshes are voxelized, how robots are
/// spherized, and which formats are written beside each tree's JSON.
#[derive(Clone, Debug)]
pub struct BatchExtras {
    /// Mesh voxelization (`resolution`, `voxel_size`, `conservative`).
    pub voxelize: crate::mesh::VoxelizeOptions,
    /// Meshes: today's centre cover instead of bounding every triangle.
    pub centre_only: bool,
    /// Formats written beside `NAME.json` (sph, flat, urdf, obj; json is always written).
    pub formats: Vec<crate::export::Format>,
    /// flat/urdf/obj: the finest level with at most this many spheres.
    pub max_spheres: Option<usize>,
    /// sph: branch and levels of the complete tree (defaults 8 and 3).
    pub branch: Option<usize>,
    /// sph: levels of the complete tree (see `branch`).
    pub sph_levels: Option<usize>,
    /// obj: icosahedron subdivisions.
    pub obj_detail: usize,
    /// Volumes: world length of one voxel for the exports (URDF needs it).
    pub voxel_size: Option<f64>,
    /// Robots: everything but the build options (taken from `build`).
    pub robot: crate::robot::RobotOptions,
}

impl Default for BatchExtras {
    fn default() -> Self {
        BatchExtras {
            voxelize: Default::default(),
            centre_only: false,
            formats: Vec::new(),
            max_spheres: None,
            branch: None,
            sph_levels: None,
            obj_detail: crate::export::obj::DEFAULT_DETAIL,
            voxel_size: None,
            robot: Default::default(),
        }
    }
}

/// What happened to one item (one line of the summary file).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ItemReport {
    /// The input as the user wrote it (see [`Item::label`]).
    pub input: String,
    /// Output file name inside the output folder.
    pub output: String,
    /// Built, skipped or failed.
    pub status: Status,
    #[serde(skip_serializing_if = "Option::is_none")]
    /// Why it failed (failed items only).
    pub error: Option<String>,
    /// Why it was built: "new", or what differs from the identity record of its outputs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    /// Spheres of each level, root first.
    pub spheres_per_level: Vec<usize>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    /// Error of each level (extra voxels in percent of the object voxels), root first.
    pub error_percent_per_level: Vec<f64>,
    /// Seconds per stage: read, medial_axis, or_reduce, linking, extension, error, build, write.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub seconds: BTreeMap<&'static str, f64>,
}

/// What happened to an item: written as `built`, `skipped` or `failed` in the summary and in
/// the progress lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Built now (its outputs written).
    Built,
    /// Complete outputs from this input and these options were already there.
    Skipped,
    /// Could not be read, built or written (`ItemReport::error` says why).
    Failed,
}

impl Status {
    /// `built`, `skipped` or `failed`.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Built => "built",
            Status::Skipped => "skipped",
            Status::Failed => "failed",
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl ItemReport {
    /// The report of `item` with `status` and nothing measured yet.
    pub fn new(item: &Item, status: Status) -> Self {
        ItemReport {
            input: item.label(),
            output: item.output.clone(),
            status,
            error: None,
            reason: None,
            spheres_per_level: vec![],
            error_percent_per_level: vec![],
            seconds: BTreeMap::new(),
        }
    }
}

/// Progress events.
pub enum Event<'a> {
    /// The batch starts with `total` items, `todo` of which need building.
    Start {
        /// Items in the batch.
        total: usize,
        /// Items that need building.
        todo: usize,
    },
    /// One item finished.
    Done(&'a ItemReport),
    /// An item with outputs already there is built again, because `why`.
    Rebuild {
        /// The item.
        item: &'a Item,
        /// What differs from the identity record of its outputs.
        why: &'a str,
    },
}
