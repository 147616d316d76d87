//! Headless batch processing: many inputs, one device, resumable, shardable.
//!
//! Inputs are files, folders (searched recursively for the supported extensions), manifests
//! (one input per line, relative to the manifest; `#` starts a comment) and built-in shapes
//! written `shape:NAME[:SIZE[:SEED]]`. The list is sorted, so `--shard I/N` (every N-th item from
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
            Source::File(p) => p.display().to_string(),
            Source::Shape(s) => format!("shape:{s}"),
        }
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
        } else if is_volume(&p) {
            out.push(Source::File(p));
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
    } else if is_volume(&p) {
        out.push(Source::File(p));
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
    let stem = |s: &Source| match s {
        Source::File(p) => p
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
                Source::File(p) => p.display().to_string(),
                Source::Shape(x) => x.clone(),
            };
            let output = if count[&st] > 1 {
                format!("{st}-{:08x}.json", fnv(&key) as u32)
            } else {
                format!("{st}.json")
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

fn load(item: &Item, opts: &BatchOptions) -> Result<Grid> {
    match &item.source {
        Source::File(p) => read_grid(p, &opts.read, opts.threshold),
        Source::Shape(s) => crate::shapes::parse_shape(s),
    }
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

    let todo: Vec<usize> = (0..items.len())
        .filter(|&i| opts.force || !is_complete(&opts.out_dir.join(&items[i].output)))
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
        let (load_tx, load_rx) = sync_channel::<(usize, Result<Grid>, f64)>(opts.prefetch.max(1));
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
        let (write_tx, write_rx) = sync_channel::<(usize, SphereTree, ItemReport)>(2);
        let (done_tx, done_rx) = std::sync::mpsc::channel::<(usize, ItemReport)>();
        scope.spawn(move || {
            for (i, tree, mut rep) in write_rx {
                let out = opts.out_dir.join(&items[i].output);
                let t = Instant::now();
                let r = write_atomic(&out, true, |w| {
                    serde_json::to_writer(&mut *w, &tree)
                        .map_err(|e| Error::format(&out, e.to_string()))?;
                    w.write_all(b"\n").map_err(|e| Error::io(&out, e))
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
        for (i, grid, read_s) in load_rx {
            let item = &items[i];
            let res = grid.and_then(|g| build(backend, &g, &opts.build, &mut |_| {}));
            match res {
                Ok((tree, st)) => {
                    let rep = report_built(item, &tree, &st, read_s);
                    write_tx.send((i, tree, rep)).map_err(|_| {
                        Error::Invalid("internal: the writer thread stopped".into())
                    })?;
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
