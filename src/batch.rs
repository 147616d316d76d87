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
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::io::{read_grid, stage, ReadOptions, Staged, EXTENSIONS};
use crate::provenance::{self, Identity, InputId};
use crate::tree::{build, BuildOptions, BuildStats, SphereTree};
use crate::volume::Grid;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::time::Instant;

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

/// The source kind of a file path, from its extension (`None`: not an input file).
fn classify(p: &Path) -> Option<Source> {
    if is_volume(p) {
        Some(Source::File(p.to_path_buf()))
    } else if crate::mesh::is_mesh_path(p) {
        Some(Source::Mesh(p.to_path_buf()))
    } else if p
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("urdf"))
    {
        Some(Source::Robot(p.to_path_buf()))
    } else {
        None
    }
}

fn is_volume(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Folders already searched (device, inode), so that symlink loops end.
type Seen = std::collections::HashSet<(u64, u64)>;

fn dir_key(meta: &std::fs::Metadata) -> (u64, u64) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        (meta.dev(), meta.ino())
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        (0, 0)
    }
}

fn walk(
    dir: &Path,
    out: &mut Vec<Source>,
    seen: &mut Seen,
    notes: &mut Vec<String>,
    depth: usize,
) -> Result<()> {
    let meta = std::fs::metadata(dir).map_err(|e| Error::io(dir, e))?;
    if !seen.insert(dir_key(&meta)) {
        notes.push(format!(
            "{}: skipped: a folder already searched (a symbolic link loop or a second path to it)",
            dir.display()
        ));
        return Ok(());
    }
    if depth > 64 {
        notes.push(format!(
            "{}: skipped: folders nested more than 64 deep",
            dir.display()
        ));
        return Ok(());
    }
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        let meta = match std::fs::metadata(&p) {
            Ok(m) => m,
            Err(e) => {
                if classify(&p).is_some() || p.symlink_metadata().is_ok_and(|m| m.is_symlink()) {
                    notes.push(format!("{}: skipped: {e}", p.display()));
                }
                continue;
            }
        };
        if meta.is_dir() {
            walk(&p, out, seen, notes, depth + 1)?;
        } else if let Some(s) = classify(&p) {
            if meta.is_file() {
                out.push(s);
            } else {
                notes.push(format!(
                    "{}: skipped: {}, not a regular file",
                    p.display(),
                    provenance::special_kind(&meta)
                ));
            }
        }
    }
    Ok(())
}

/// The longest manifest read.
const MAX_MANIFEST: u64 = 64 << 20;

fn add_input(
    spec: &str,
    base: &Path,
    depth: usize,
    out: &mut Vec<Source>,
    seen: &mut Seen,
    notes: &mut Vec<String>,
) -> Result<()> {
    if let Some(shape) = spec.strip_prefix("shape:") {
        out.push(Source::Shape(shape.to_string()));
        return Ok(());
    }
    let p = base.join(spec);
    let meta = std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?;
    if meta.is_dir() {
        walk(&p, out, seen, notes, 0)
    } else if let Some(s) = classify(&p) {
        // Named explicitly: a FIFO or device fails as its item, with the reader's message.
        out.push(s);
        Ok(())
    } else {
        // A manifest: one input per line.
        if depth > 8 {
            return Err(Error::format(&p, "manifests nested more than 8 deep"));
        }
        let (f, meta) = provenance::open_regular(&p).map_err(|e| match e {
            Error::Format { msg, .. } => {
                Error::format(&p, format!("not a volume and not a text manifest: {msg}"))
            }
            e => e,
        })?;
        if meta.len() > MAX_MANIFEST {
            return Err(Error::format(
                &p,
                format!(
                    "not a volume, and too large for a manifest ({} bytes, at most {MAX_MANIFEST})",
                    meta.len()
                ),
            ));
        }
        let mut text = String::new();
        std::io::Read::read_to_string(&mut std::io::Read::take(f, MAX_MANIFEST), &mut text)
            .map_err(|e| Error::format(&p, format!("not a volume and not a text manifest: {e}")))?;
        let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if !line.is_empty() {
                add_input(line, &dir, depth + 1, out, seen, notes)?;
            }
        }
        Ok(())
    }
}

/// A file name's stem, losslessly: valid UTF-8 as it is (`%` as `%25`), every byte that is
/// not UTF-8 as `%XX`. Two different names never give one stem.
pub fn lossless_name(name: &std::ffi::OsStr) -> String {
    let mut s = String::new();
    for chunk in name.as_encoded_bytes().utf8_chunks() {
        s.push_str(&chunk.valid().replace('%', "%25"));
        for b in chunk.invalid() {
            s.push_str(&format!("%{b:02X}"));
        }
    }
    s
}

/// The 128-bit BLAKE3 suffix that tells same-named inputs apart (no collision in practice,
/// unlike the 32-bit one it replaces).
fn suffix(key: &[u8]) -> String {
    let h = blake3::hash(key);
    h.to_hex()[..32].to_string()
}

/// The path an input is known by: its canonical path (one file reached by several paths is
/// one item), or the path as given when it cannot be resolved.
fn canonical(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Expands `inputs` into the sorted, de-duplicated item list with unique output names.
pub fn collect_items(inputs: &[String]) -> Result<Vec<Item>> {
    Ok(collect_items_noted(inputs)?.0)
}

/// [`collect_items`], with notes on what was skipped while searching folders (symlink loops,
/// FIFOs and devices with an input's extension, dangling links).
pub fn collect_items_noted(inputs: &[String]) -> Result<(Vec<Item>, Vec<String>)> {
    let mut sources = Vec::new();
    let mut seen = Seen::new();
    let mut notes = Vec::new();
    for s in inputs {
        add_input(s, Path::new(""), 0, &mut sources, &mut seen, &mut notes)?;
    }
    sources.sort();
    sources.dedup();
    // One file by several paths is one item (the first path in sorted order).
    let key = |s: &Source| -> Vec<u8> {
        match s {
            Source::File(p) | Source::Mesh(p) | Source::Robot(p) => {
                canonical(p).as_os_str().as_encoded_bytes().to_vec()
            }
            Source::Shape(x) => [b"shape:".as_slice(), x.as_bytes()].concat(),
        }
    };
    let mut keys = std::collections::HashSet::new();
    let sources: Vec<(Source, Vec<u8>)> = sources
        .into_iter()
        .filter_map(|s| {
            let k = key(&s);
            keys.insert(k.clone()).then_some((s, k))
        })
        .collect();
    if sources.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no inputs found (volumes .{}, meshes .{}, robots .urdf, shapes shape:NAME)",
            inputs.join(" "),
            EXTENSIONS.join(" ."),
            crate::mesh::EXTENSIONS.join(" .")
        )));
    }
    let stem = |s: &Source| match s {
        Source::File(p) | Source::Mesh(p) | Source::Robot(p) => p
            .file_stem()
            .map(lossless_name)
            .unwrap_or_else(|| "input".into()),
        Source::Shape(s) => format!("shape-{}", s.replace([':', '/'], "-")),
    };
    // Stems equal but for case share one output on case-insensitive file systems.
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    for (s, _) in &sources {
        *count.entry(stem(s).to_lowercase()).or_default() += 1;
    }
    let items: Vec<Item> = sources
        .into_iter()
        .map(|(s, key)| {
            let st = stem(&s);
            let name = if count[&st.to_lowercase()] > 1 {
                format!("{st}-{}", suffix(&key))
            } else {
                st
            };
            // A robot's output is a folder.
            let output = match &s {
                Source::Robot(_) => name,
                _ => format!("{name}.json"),
            };
            Item { source: s, output }
        })
        .collect();
    Ok((items, notes))
}

/// Every file name an item writes in the out-dir: its output, the extra formats, the sidecar.
fn item_files(item: &Item, formats: &[crate::export::Format]) -> Vec<String> {
    let out = Path::new(&item.output);
    let mut v = vec![item.output.clone()];
    if !matches!(item.source, Source::Robot(_)) {
        v.extend(
            extra_paths(out, formats)
                .into_iter()
                .map(|(_, p)| p.to_string_lossy().into_owned()),
        );
    }
    v.push(provenance::sidecar_path(out).to_string_lossy().into_owned());
    v
}

/// Refuses, before any work, two items that would write one file (compared without case, as
/// a case-insensitive file system would), naming both inputs.
pub fn check_names(items: &[Item], formats: &[crate::export::Format]) -> Result<()> {
    let mut owner: std::collections::HashMap<String, (&Item, String)> = Default::default();
    for it in items {
        for f in item_files(it, formats) {
            if let Some((other, g)) = owner.get(&f.to_lowercase()) {
                if !std::ptr::eq(*other, it) {
                    let names = if *g == f {
                        g.clone()
                    } else {
                        format!("{g} and {f}, one file where case is not told apart")
                    };
                    return Err(Error::Invalid(format!(
                        "inputs {} and {} would both write {names}; rename one or give them different --out-dir folders",
                        other.label(),
                        it.label(),
                    )));
                }
            }
            owner.insert(f.to_lowercase(), (it, f));
        }
    }
    Ok(())
}

/// Parses `I/N` (1 ≤ I ≤ N).
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let bad = || {
        Error::Invalid(format!(
            "shard '{s}': expected I/N with 1 ≤ I ≤ N, e.g. 2/8"
        ))
    };
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let i: usize = i.trim().parse().map_err(|_| bad())?;
    let n: usize = n.trim().parse().map_err(|_| bad())?;
    if n == 0 || i == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// The items of shard `i` of `n`: every n-th item of the sorted list, from the i-th.
pub fn shard(items: Vec<Item>, i: usize, n: usize) -> Vec<Item> {
    items
        .into_iter()
        .enumerate()
        .filter(|(k, _)| k % n == i - 1)
        .map(|(_, it)| it)
        .collect()
}

/// Options of a batch.
#[derive(Clone, Debug)]
pub struct BatchOptions {
    pub out_dir: PathBuf,
    pub build: BuildOptions,
    pub threshold: u64,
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

/// The files of an item beyond its JSON, for `formats`.
fn extra_paths(
    out: &Path,
    formats: &[crate::export::Format],
) -> Vec<(crate::export::Format, PathBuf)> {
    formats
        .iter()
        .filter(|f| **f != crate::export::Format::Json)
        .map(|f| (*f, f.path_for(out)))
        .collect()
}

/// What happened to one item (one line of the summary file).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ItemReport {
    pub input: String,
    pub output: String,
    /// "built", "skipped" (complete output already there) or "failed".
    pub status: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Why it was built: "new", or what differs from the identity record of its outputs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub spheres_per_level: Vec<usize>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub error_percent_per_level: Vec<f64>,
    /// Seconds per stage: read, medial_axis, or_reduce, linking, extension, error, build, write.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub seconds: BTreeMap<&'static str, f64>,
}

/// Progress events.
pub enum Event<'a> {
    /// The batch starts with `total` items, `todo` of which need building.
    Start { total: usize, todo: usize },
    /// One item finished.
    Done(&'a ItemReport),
    /// An item with outputs already there is built again, because `why`.
    Rebuild { item: &'a Item, why: &'a str },
}

/// Whether `path` holds a complete tree (parses to the end, right format).
pub fn is_complete(path: &Path) -> bool {
    crate::verify::read_tree(path).is_ok()
}

/// Every option of `opts` that changes what `item` writes, by name, as text. `*_all` entries
/// are the whole option structs, so that an option added later changes the record too.
pub fn option_record(opts: &BatchOptions, item: &Item) -> BTreeMap<String, String> {
    let b = &opts.build;
    let x = &opts.extra;
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    let opt = |v: Option<usize>| v.map_or("none".to_string(), |n| n.to_string());
    put("hdma_version", env!("CARGO_PKG_VERSION").into());
    put("tree_format", "hdma-sphere-tree".into());
    put("algorithm", format!("{:?}", b.algorithm).to_lowercase());
    put("factor", b.factor.to_string());
    put("border", format!("{:?}", b.border).to_lowercase());
    put("nested", b.nested.to_string());
    put("max_spheres", opt(b.max_spheres));
    put("branch", b.branch.to_string());
    put("dag", b.dag.to_string());
    put("check_leaves", b.check_leaves.to_string());
    put("build_all", format!("{b:?}"));
    match &item.source {
        Source::File(_) => {
            put("threshold", opts.threshold.to_string());
            put("raw_dims", format!("{:?}", opts.read.raw_dims));
            put("raw_bytes", opt(opts.read.raw_bytes));
        }
        Source::Mesh(_) => {
            put("resolution", x.voxelize.resolution.to_string());
            put("mesh_voxel_size", format!("{:?}", x.voxelize.voxel_size));
            put("conservative", x.voxelize.conservative.to_string());
            put("centre_only", x.centre_only.to_string());
            put("voxelize_all", format!("{:?}", x.voxelize));
        }
        Source::Robot(_) => {
            let r = crate::robot::RobotOptions {
                build: b.clone(),
                force: false,
                ..x.robot.clone()
            };
            put("robot_all", format!("{r:?}"));
        }
        Source::Shape(_) => {}
    }
    if !matches!(item.source, Source::Robot(_)) {
        let mut f: Vec<String> = x.formats.iter().map(|f| format!("{f:?}")).collect();
        f.sort();
        f.dedup();
        put("formats", f.join(","));
        put("sph_branch", opt(x.branch));
        put("sph_levels", opt(x.sph_levels));
        put("obj_detail", x.obj_detail.to_string());
        put("voxel_size", format!("{:?}", x.voxel_size));
        put(
            "exports_all",
            format!(
                "{:?}",
                (
                    &x.formats,
                    x.max_spheres,
                    x.branch,
                    x.sph_levels,
                    x.obj_detail,
                    x.voxel_size
                )
            ),
        );
    }
    m
}

/// The identity of `item`'s input now (a file's content is hashed; a robot's hash covers its
/// URDF and every collision mesh it references, resolved as the build resolves them).
pub fn input_identity(item: &Item, opts: &BatchOptions) -> Result<InputId> {
    match &item.source {
        Source::File(p) => provenance::file_id("file", p),
        Source::Mesh(p) => provenance::file_id("mesh", p),
        Source::Robot(p) => {
            let mut id = provenance::file_id("robot", p)?;
            let text = String::from_utf8(crate::io::read_file(p)?).unwrap_or_default();
            // A URDF that does not parse fails its build; its own hash is the identity.
            if let Ok(urdf) = crate::robot::urdf::parse(text) {
                let mut h = blake3::Hasher::new();
                h.update(id.blake3.as_deref().unwrap_or("").as_bytes());
                for link in &urdf.links {
                    for c in &link.collisions {
                        if let crate::robot::urdf::Geometry::Mesh { filename, .. } = &c.geometry {
                            let m =
                                crate::robot::resolve_mesh(p, filename, &opts.extra.robot.packages)
                                    .ok()
                                    .and_then(|m| provenance::file_id("mesh", &m).ok());
                            h.update(filename.as_bytes());
                            h.update(m.and_then(|m| m.blake3).unwrap_or_default().as_bytes());
                        }
                    }
                }
                id.blake3 = Some(h.finalize().to_hex().to_string());
            }
            Ok(id)
        }
        Source::Shape(s) => Ok(InputId {
            kind: "shape".into(),
            name: s.clone(),
            size: None,
            mtime_ns: None,
            blake3: None,
        }),
    }
}

/// The out-dir names of the files an item writes, sidecar excluded.
fn output_names(item: &Item, formats: &[crate::export::Format]) -> Vec<String> {
    let mut v = item_files(item, formats);
    v.pop();
    v
}

/// Why `item` must be built (`None`: its outputs are complete, and were built from this
/// input with these options).
fn why_build(item: &Item, opts: &BatchOptions) -> Option<String> {
    let out = opts.out_dir.join(&item.output);
    let side = provenance::sidecar_path(&out);
    let names = output_names(item, &opts.extra.formats);
    if names
        .iter()
        .all(|n| opts.out_dir.join(n).symlink_metadata().is_err())
    {
        return Some("new".into());
    }
    let Some(old) = provenance::read_sidecar(&side) else {
        return Some(format!(
            "no identity record {} (built by an older hdma or not by a batch)",
            side.file_name().unwrap_or_default().to_string_lossy()
        ));
    };
    let input = match input_identity(item, opts) {
        Ok(i) => i,
        // The build reports the input's problem.
        Err(e) => return Some(format!("the input cannot be read: {e}")),
    };
    let hashes: BTreeMap<String, Option<String>> = names
        .iter()
        .map(|n| (n.clone(), provenance::output_hash(&opts.out_dir.join(n))))
        .collect();
    if let Some(why) = provenance::why_rebuild(&old, &input, &option_record(opts, item), &hashes) {
        return Some(why);
    }
    // The JSON must still be a complete tree.
    if !matches!(item.source, Source::Robot(_)) && !is_complete(&out) {
        return Some(format!("{} is not a complete tree", item.output));
    }
    None
}

/// Writes the sidecar of a built item: its input identity, options and output hashes.
fn write_sidecar(item: &Item, opts: &BatchOptions, input: InputId) -> Result<()> {
    let out = opts.out_dir.join(&item.output);
    let mut outputs = BTreeMap::new();
    for n in output_names(item, &opts.extra.formats) {
        let p = opts.out_dir.join(&n);
        let h = provenance::output_hash(&p)
            .ok_or_else(|| Error::format(&p, "missing right after it was written"))?;
        outputs.insert(n, h);
    }
    let id = Identity {
        format: provenance::FORMAT.into(),
        version: provenance::VERSION,
        input,
        options: option_record(opts, item),
        outputs,
    };
    let side = provenance::sidecar_path(&out);
    let text = provenance::to_json(&id);
    stage(&side, |w| {
        w.write_all(text.as_bytes())
            .map_err(|e| Error::io(&side, e))
    })?
    .commit()
}

/// An input read ahead of the device.
enum Loaded {
    /// A grid, with a mesh's placement and surface.
    Grid(
        Grid,
        Option<crate::export::World>,
        Option<crate::mesh::bound::Surface>,
    ),
    /// A robot: spherized on the device thread (it reads its own links).
    Robot(PathBuf),
}

fn load(item: &Item, opts: &BatchOptions) -> Result<(Loaded, InputId)> {
    // The identity is taken just before the read, so it records what was built.
    let id = input_identity(item, opts)?;
    Ok((load_input(item, opts)?, id))
}

fn load_input(item: &Item, opts: &BatchOptions) -> Result<Loaded> {
    match &item.source {
        Source::File(p) => Ok(Loaded::Grid(
            read_grid(p, &opts.read, opts.threshold)?,
            None,
            None,
        )),
        Source::Shape(s) => Ok(Loaded::Grid(crate::shapes::parse_shape(s)?, None, None)),
        Source::Mesh(p) => {
            let mut warn = |_: &str| {};
            if opts.extra.centre_only {
                let v = crate::mesh::load_mesh(p, &opts.extra.voxelize, &mut warn)?;
                Ok(Loaded::Grid(v.grid, Some(v.world), None))
            } else {
                let (v, s) =
                    crate::mesh::bound::load_mesh_bounded(p, &opts.extra.voxelize, &mut warn)?;
                Ok(Loaded::Grid(v.grid, Some(v.world), Some(s)))
            }
        }
        Source::Robot(p) => Ok(Loaded::Robot(p.clone())),
    }
}

/// Stages (writes to temporary files, not yet in place) the formats beyond the JSON for the
/// tree written at `out`.
fn stage_extras(
    tree: &SphereTree,
    out: &Path,
    world: Option<&crate::export::World>,
    extra: &BatchExtras,
) -> Result<Vec<Staged>> {
    let mut staged = Vec::new();
    use crate::export::{self, Format};
    let w = match world {
        Some(w) => *w,
        None => export::World {
            voxel_size: extra.voxel_size.unwrap_or(1.0),
            ..Default::default()
        },
    };
    for (f, p) in extra_paths(out, &extra.formats) {
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "object".into());
        let name = name.strip_suffix(".flat").unwrap_or(&name).to_string();
        match f {
            Format::Json => {}
            Format::Sph => {
                let t = export::sph::to_sph_fixed(
                    tree,
                    &w,
                    extra.branch.unwrap_or(export::sph::DEFAULT_BRANCH),
                    extra.sph_levels.unwrap_or(export::sph::DEFAULT_LEVELS),
                )
                .map_err(|e| Error::format(&p, e.to_string()))?;
                staged.push(stage(&p, |wr| export::sph::write_sph(wr, &p, &t))?);
            }
            Format::Flat | Format::Urdf | Format::Obj => {
                if f == Format::Urdf && world.is_none() && extra.voxel_size.is_none() {
                    return Err(Error::format(
                        &p,
                        "URDF is in metres and a volume's voxels have no unit: give --voxel-size (metres per voxel)",
                    ));
                }
                let level = export::choose_level(tree, extra.max_spheres)
                    .map_err(|e| Error::format(&p, e.to_string()))?;
                let spheres = export::level_spheres(tree, level, &w)?;
                staged.push(stage(&p, |wr| match f {
                    Format::Flat => export::flat::write_flat(wr, &p, &spheres),
                    Format::Urdf => export::urdf::write_urdf(wr, &p, &name, &spheres),
                    _ => export::obj::write_obj_detail(wr, &p, &spheres, extra.obj_detail),
                })?);
            }
        }
    }
    Ok(staged)
}

/// Writes every file of a built item all or nothing: each format to its temporary file first
/// (any failure removes them all and leaves the previous outputs as they were), then the old
/// identity record goes, the files are renamed into place (the JSON last) and the new record
/// is written. A kill part-way leaves no record, so the resume rebuilds the item whole.
fn write_item(
    item: &Item,
    tree: &SphereTree,
    world: Option<&crate::export::World>,
    opts: &BatchOptions,
    input: InputId,
) -> Result<()> {
    let out = opts.out_dir.join(&item.output);
    let mut staged = stage_extras(tree, &out, world, &opts.extra)?;
    staged.push(stage(&out, |w| {
        crate::export::write_tree_json(w, &out, tree, world)
    })?);
    let side = provenance::sidecar_path(&out);
    match std::fs::remove_file(&side) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::io(&side, e)),
    }
    for st in staged {
        st.commit()?;
    }
    write_sidecar(item, opts, input)
}

fn report_built(item: &Item, tree: &SphereTree, st: &BuildStats, read_s: f64) -> ItemReport {
    let mut seconds = BTreeMap::new();
    seconds.insert("read", read_s);
    seconds.insert("medial_axis", st.medial_axis.as_secs_f64());
    seconds.insert("or_reduce", st.or_reduce.as_secs_f64());
    seconds.insert("linking", st.linking.as_secs_f64());
    seconds.insert("extension", st.extension.as_secs_f64());
    seconds.insert("error", st.error.as_secs_f64());
    seconds.insert("build", st.total.as_secs_f64());
    ItemReport {
        input: item.label(),
        output: item.output.clone(),
        status: "built",
        error: None,
        reason: None,
        spheres_per_level: tree.levels.iter().map(|l| l.spheres.len()).collect(),
        error_percent_per_level: tree.levels.iter().map(|l| l.error_percent).collect(),
        seconds,
    }
}

fn report_failed(item: &Item, e: &dyn std::fmt::Display) -> ItemReport {
    ItemReport {
        input: item.label(),
        output: item.output.clone(),
        status: "failed",
        error: Some(e.to_string()),
        reason: None,
        spheres_per_level: vec![],
        error_percent_per_level: vec![],
        seconds: BTreeMap::new(),
    }
}

/// Runs the batch; returns every item's report (in item order). One failing item never stops
/// the batch; the caller decides the exit code from the reports.
pub fn run_batch<B: Backend>(
    backend: &mut B,
    items: &[Item],
    opts: &BatchOptions,
    on_event: &mut dyn FnMut(Event),
) -> Result<Vec<ItemReport>> {
    check_names(items, &opts.extra.formats)?;
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| Error::io(&opts.out_dir, e))?;
    let ours: std::collections::HashSet<String> = items
        .iter()
        .flat_map(|it| item_files(it, &opts.extra.formats))
        .collect();
    crate::io::atomic::clean_stale_temps(&opts.out_dir, &ours, crate::io::atomic::TEMP_GRACE);
    let summary_path = opts.out_dir.join(&opts.summary);
    let mut summary = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&summary_path)
        .map_err(|e| Error::io(&summary_path, e))?;

    let reasons: Vec<Option<String>> = items
        .iter()
        .map(|it| {
            if opts.force {
                Some("--force".to_string())
            } else {
                why_build(it, opts)
            }
        })
        .collect();
    let todo: Vec<usize> = (0..items.len()).filter(|&i| reasons[i].is_some()).collect();
    let mut needed = vec![false; items.len()];
    todo.iter().for_each(|&i| needed[i] = true);
    on_event(Event::Start {
        total: items.len(),
        todo: todo.len(),
    });
    for &i in &todo {
        if let Some(why) = reasons[i].as_deref().filter(|w| *w != "new") {
            on_event(Event::Rebuild {
                item: &items[i],
                why,
            });
        }
    }
    let mut reports: Vec<Option<ItemReport>> = vec![None; items.len()];
    let mut emit = |mut rep: ItemReport,
                    reports: &mut Vec<Option<ItemReport>>,
                    idx: usize,
                    on_event: &mut dyn FnMut(Event)|
     -> Result<()> {
        if rep.status != "skipped" {
            rep.reason = reasons[idx].clone();
        }
        let mut line =
            serde_json::to_string(&rep).map_err(|e| Error::format(&summary_path, e.to_string()))?;
        line.push('\n');
        summary
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&summary_path, e))?;
        on_event(Event::Done(&rep));
        reports[idx] = Some(rep);
        Ok(())
    };
    for (i, item) in items.iter().enumerate() {
        if !needed[i] {
            let rep = ItemReport {
                input: item.label(),
                output: item.output.clone(),
                status: "skipped",
                error: None,
                reason: None,
                spheres_per_level: vec![],
                error_percent_per_level: vec![],
                seconds: BTreeMap::new(),
            };
            emit(rep, &mut reports, i, on_event)?;
        }
    }

    std::thread::scope(|scope| -> Result<()> {
        // Reader: inputs ahead of the device.
        let (load_tx, load_rx) =
            sync_channel::<(usize, Result<(Loaded, InputId)>, f64)>(opts.prefetch.clamp(1, 64));
        let todo_r = &todo;
        scope.spawn(move || {
            for &i in todo_r {
                let t = Instant::now();
                let g = load(&items[i], opts);
                if load_tx.send((i, g, t.elapsed().as_secs_f64())).is_err() {
                    break;
                }
            }
        });
        // Writer: trees to files, behind the device.
        let (write_tx, write_rx) = sync_channel::<(
            usize,
            SphereTree,
            Option<crate::export::World>,
            ItemReport,
            InputId,
        )>(2);
        let (done_tx, done_rx) = std::sync::mpsc::channel::<(usize, ItemReport)>();
        scope.spawn(move || {
            for (i, tree, world, mut rep, id) in write_rx {
                let t = Instant::now();
                let r = write_item(&items[i], &tree, world.as_ref(), opts, id);
                let rep = match r {
                    Ok(()) => {
                        rep.seconds.insert("write", t.elapsed().as_secs_f64());
                        rep
                    }
                    Err(e) => report_failed(&items[i], &e),
                };
                if done_tx.send((i, rep)).is_err() {
                    break;
                }
            }
        });
        for (i, loaded, read_s) in load_rx {
            let item = &items[i];
            match loaded {
                Ok((Loaded::Robot(p), id)) => {
                    let t = Instant::now();
                    let ro = crate::robot::RobotOptions {
                        build: opts.build.clone(),
                        force: true,
                        ..opts.extra.robot.clone()
                    };
                    let out = opts.out_dir.join(&item.output);
                    let _ = std::fs::remove_file(provenance::sidecar_path(&out));
                    let rep =
                        match crate::robot::spherize_robot(backend, &p, &out, &ro, &mut |_| {})
                            .and_then(|r| write_sidecar(item, opts, id).map(|()| r))
                        {
                            Ok(r) => {
                                let mut seconds = BTreeMap::new();
                                seconds.insert("build", t.elapsed().as_secs_f64());
                                ItemReport {
                                    input: item.label(),
                                    output: item.output.clone(),
                                    status: "built",
                                    error: None,
                                    reason: None,
                                    spheres_per_level: r.links.iter().map(|l| l.spheres).collect(),
                                    error_percent_per_level: vec![],
                                    seconds,
                                }
                            }
                            Err(e) => report_failed(item, &e),
                        };
                    emit(rep, &mut reports, i, on_event)?;
                }
                Ok((Loaded::Grid(g, world, surface), id)) => {
                    let res =
                        build(backend, &g, &opts.build, &mut |_| {}).and_then(|(mut tree, st)| {
                            if let Some(s) = &surface {
                                crate::mesh::bound::bound_tree(&mut tree, s)?;
                                crate::tree::recount(&mut tree, &g);
                            }
                            Ok((tree, st))
                        });
                    match res {
                        Ok((tree, st)) => {
                            let rep = report_built(item, &tree, &st, read_s);
                            write_tx.send((i, tree, world, rep, id)).map_err(|_| {
                                Error::Invalid("internal: the writer thread stopped".into())
                            })?;
                        }
                        Err(e) => {
                            let e = match &item.source {
                                Source::Mesh(p) => Error::format(p, e.to_string()),
                                _ => e,
                            };
                            emit(report_failed(item, &e), &mut reports, i, on_event)?
                        }
                    }
                }
                Err(e) => emit(report_failed(item, &e), &mut reports, i, on_event)?,
            }
            while let Ok((j, rep)) = done_rx.try_recv() {
                emit(rep, &mut reports, j, on_event)?;
            }
        }
        drop(write_tx);
        for (j, rep) in done_rx {
            emit(rep, &mut reports, j, on_event)?;
        }
        Ok(())
    })?;
    Ok(reports.into_iter().flatten().collect())
}
