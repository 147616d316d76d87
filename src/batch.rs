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
use crate::io::{read_grid, write_atomic, ReadOptions, EXTENSIONS};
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

fn walk(dir: &Path, out: &mut Vec<Source>) -> Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out)?;
        } else if let Some(s) = classify(&p) {
            out.push(s);
        }
    }
    Ok(())
}

fn add_input(spec: &str, base: &Path, depth: usize, out: &mut Vec<Source>) -> Result<()> {
    if let Some(shape) = spec.strip_prefix("shape:") {
        out.push(Source::Shape(shape.to_string()));
        return Ok(());
    }
    let p = base.join(spec);
    let meta = std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?;
    if meta.is_dir() {
        walk(&p, out)
    } else if let Some(s) = classify(&p) {
        out.push(s);
        Ok(())
    } else {
        // A manifest: one input per line.
        if depth > 8 {
            return Err(Error::format(&p, "manifests nested more than 8 deep"));
        }
        let text = std::fs::read_to_string(&p)
            .map_err(|e| Error::format(&p, format!("not a volume and not a text manifest: {e}")))?;
        let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if !line.is_empty() {
                add_input(line, &dir, depth + 1, out)?;
            }
        }
        Ok(())
    }
}

/// FNV-1a, for stable short suffixes.
fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf29ce484222325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    })
}

/// Expands `inputs` into the sorted, de-duplicated item list with unique output names.
pub fn collect_items(inputs: &[String]) -> Result<Vec<Item>> {
    let mut sources = Vec::new();
    for s in inputs {
        add_input(s, Path::new(""), 0, &mut sources)?;
    }
    sources.sort();
    sources.dedup();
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
            .map(|x| x.to_string_lossy().to_string())
            .unwrap_or_else(|| "input".into()),
        Source::Shape(s) => format!("shape-{}", s.replace([':', '/'], "-")),
    };
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    for s in &sources {
        *count.entry(stem(s)).or_default() += 1;
    }
    Ok(sources
        .into_iter()
        .map(|s| {
            let st = stem(&s);
            let key = match &s {
                Source::File(p) | Source::Mesh(p) | Source::Robot(p) => p.display().to_string(),
                Source::Shape(x) => x.clone(),
            };
            let name = if count[&st] > 1 {
                format!("{st}-{:08x}", fnv(&key) as u32)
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
        .collect())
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
}

/// Whether `path` holds a complete tree (parses to the end, right format).
pub fn is_complete(path: &Path) -> bool {
    crate::verify::read_tree(path).is_ok()
}

/// Removes temporary files left in `dir` by killed processes (`.NAME.tmp.PID[.k]` whose PID no
/// longer runs).
fn clean_stale_temps(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().to_string();
        if !name.starts_with('.') {
            continue;
        }
        let Some(pos) = name.rfind(".tmp.") else {
            continue;
        };
        let pid: String = name[pos + 5..]
            .chars()
            .take_while(|c| c.is_ascii_digit())
            .collect();
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        if !alive {
            let _ = std::fs::remove_file(e.path());
        }
    }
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

fn load(item: &Item, opts: &BatchOptions) -> Result<Loaded> {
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

/// Writes the formats beyond the JSON for the tree written at `out`.
fn write_extras(
    tree: &SphereTree,
    out: &Path,
    world: Option<&crate::export::World>,
    extra: &BatchExtras,
) -> Result<()> {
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
                write_atomic(&p, true, |wr| export::sph::write_sph(wr, &p, &t))?;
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
                write_atomic(&p, true, |wr| match f {
                    Format::Flat => export::flat::write_flat(wr, &p, &spheres),
                    Format::Urdf => export::urdf::write_urdf(wr, &p, &name, &spheres),
                    _ => export::obj::write_obj_detail(wr, &p, &spheres, extra.obj_detail),
                })?;
            }
        }
    }
    Ok(())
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
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| Error::io(&opts.out_dir, e))?;
    clean_stale_temps(&opts.out_dir);
    let summary_path = opts.out_dir.join(&opts.summary);
    let mut summary = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&summary_path)
        .map_err(|e| Error::io(&summary_path, e))?;

    let complete = |it: &Item| -> bool {
        let out = opts.out_dir.join(&it.output);
        match &it.source {
            // The folder is renamed into place whole: there means complete.
            Source::Robot(p) => {
                let stem = p
                    .file_stem()
                    .map(|s| crate::export::sanitize_name(&s.to_string_lossy()))
                    .unwrap_or_default();
                out.join(format!("{stem}.urdf")).is_file()
            }
            _ => {
                is_complete(&out)
                    && extra_paths(&out, &opts.extra.formats)
                        .iter()
                        .all(|(_, p)| p.is_file())
            }
        }
    };
    let todo: Vec<usize> = (0..items.len())
        .filter(|&i| opts.force || !complete(&items[i]))
        .collect();
    let mut needed = vec![false; items.len()];
    todo.iter().for_each(|&i| needed[i] = true);
    on_event(Event::Start {
        total: items.len(),
        todo: todo.len(),
    });
    let mut reports: Vec<Option<ItemReport>> = vec![None; items.len()];
    let mut emit = |rep: ItemReport,
                    reports: &mut Vec<Option<ItemReport>>,
                    idx: usize,
                    on_event: &mut dyn FnMut(Event)|
     -> Result<()> {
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
                spheres_per_level: vec![],
                error_percent_per_level: vec![],
                seconds: BTreeMap::new(),
            };
            emit(rep, &mut reports, i, on_event)?;
        }
    }

    std::thread::scope(|scope| -> Result<()> {
        // Reader: inputs ahead of the device.
        let (load_tx, load_rx) = sync_channel::<(usize, Result<Loaded>, f64)>(opts.prefetch.max(1));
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
        let (write_tx, write_rx) =
            sync_channel::<(usize, SphereTree, Option<crate::export::World>, ItemReport)>(2);
        let (done_tx, done_rx) = std::sync::mpsc::channel::<(usize, ItemReport)>();
        scope.spawn(move || {
            for (i, tree, world, mut rep) in write_rx {
                let out = opts.out_dir.join(&items[i].output);
                let t = Instant::now();
                // The extra formats first: the JSON (what resume checks) comes last.
                let r = write_extras(&tree, &out, world.as_ref(), &opts.extra).and_then(|()| {
                    write_atomic(&out, true, |w| {
                        crate::export::write_tree_json(w, &out, &tree, world.as_ref())
                    })
                });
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
                Ok(Loaded::Robot(p)) => {
                    let t = Instant::now();
                    let ro = crate::robot::RobotOptions {
                        build: opts.build.clone(),
                        force: true,
                        ..opts.extra.robot.clone()
                    };
                    let out = opts.out_dir.join(&item.output);
                    let rep =
                        match crate::robot::spherize_robot(backend, &p, &out, &ro, &mut |_| {}) {
                            Ok(r) => {
                                let mut seconds = BTreeMap::new();
                                seconds.insert("build", t.elapsed().as_secs_f64());
                                ItemReport {
                                    input: item.label(),
                                    output: item.output.clone(),
                                    status: "built",
                                    error: None,
                                    spheres_per_level: r.links.iter().map(|l| l.spheres).collect(),
                                    error_percent_per_level: vec![],
                                    seconds,
                                }
                            }
                            Err(e) => report_failed(item, &e),
                        };
                    emit(rep, &mut reports, i, on_event)?;
                }
                Ok(Loaded::Grid(g, world, surface)) => {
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
                            write_tx.send((i, tree, world, rep)).map_err(|_| {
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
