//! The report of a benchmark (serialized as `hdma bench --json` prints it) and its text
//! tables.
use super::bandwidth::Bandwidth;
use super::config::{Config, InputSpec};
use super::machine::Machine;
use crate::cli::backend::BackendKind;
use hdma::volume::Grid;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::time::Duration;

/// Median and range of a set of durations, in seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
    /// Number of samples.
    pub n: usize,
}

impl Stat {
    /// Summarises samples in seconds (`None` when there is none).
    pub fn of(samples: &[f64]) -> Option<Stat> {
        if samples.is_empty() {
            return None;
        }
        let mut v = samples.to_vec();
        v.sort_by(|a, b| a.total_cmp(b));
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        };
        Some(Stat {
            median_s: median,
            min_s: v[0],
            max_s: v[n - 1],
            n,
        })
    }
}

/// A named stage time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageStat {
    /// Machine name (`edt`, `power`, ...).
    pub key: String,
    /// What it covers, in words.
    pub label: String,
    pub stat: Stat,
}

/// Host memory of one backend on one input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Memory {
    /// Resident set just before the first measured build (input grid, device, pipelines).
    pub baseline_bytes: u64,
    /// Largest resident peak of one plain build (VmHWM reset before each), when the kernel
    /// allows the reset.
    pub build_peak_bytes: Option<u64>,
    /// Peak of the whole process (one input and one backend when run as a child).
    pub process_peak_bytes: u64,
    /// `build_peak_bytes` (or the process peak without it) per finest voxel.
    pub peak_bytes_per_voxel: f64,
    /// (`build_peak_bytes` − `baseline_bytes`) per finest voxel: what the build itself adds.
    pub added_bytes_per_voxel: Option<f64>,
    /// How the peak was taken.
    pub method: String,
}

/// One level of the built tree, to compare backends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelSummary {
    pub dims: Vec<usize>,
    pub spheres: usize,
    pub extra_voxels: u64,
}

/// Everything measured for one backend on one input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BackendRun {
    pub backend: BackendKind,
    /// [`Backend::describe`]: adapter, backend and driver for the GPU.
    pub device: String,
    /// Instance, adapter and device (GPU; once per process).
    pub device_creation_s: Option<f64>,
    /// Compiling the one-chunk variant of every kernel (GPU; once per process).
    pub pipeline_compilation_s: Option<f64>,
    /// How the two above were split.
    pub setup_note: Option<String>,
    /// Reading and thresholding the input.
    pub load_s: f64,
    /// The warm-up builds (the first one pays lavapipe's lazy shader JIT and, on chunked
    /// volumes, the chunked kernel variants).
    pub warmup_s: Vec<f64>,
    /// Whole extended build (plain, unprofiled).
    pub build: Stat,
    /// Finest voxels (grid size, not object voxels) per second of the median build.
    pub voxels_per_s: f64,
    /// [`BuildStats`] of the plain builds (on the GPU an attribution of host waits).
    pub build_stats: Vec<StageStat>,
    /// Per-stage times from the instrumented builds and the direct calls.
    pub stages: Vec<StageStat>,
    /// Total of the instrumented build (GPU: profiled, no overlap between stages).
    pub instrumented_build: Option<Stat>,
    /// GPU kernels (profiled) or CPU twins, summed over the levels of one build.
    pub kernels: Vec<StageStat>,
    /// Bytes read back from the device during one plain build (GPU).
    pub read_back_bytes_per_build: Option<u64>,
    /// Bytes of the `read_back` stage on the GPU (one bit per voxel, in 32-bit words).
    pub read_back_field_bytes: u64,
    /// Peak device memory of a plain build per finest voxel (GPU: the buffers the backend
    /// holds at once, staging and uniforms aside).
    pub device_bytes_per_voxel: Option<f64>,
    pub memory: Memory,
    /// The tree of the last plain build, level by level (root first).
    pub levels: Vec<LevelSummary>,
    /// Whether the instrumented build gave the same tree as the plain one.
    pub instrumented_tree_same: bool,
}

/// The input as measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputInfo {
    pub name: String,
    pub spec: InputSpec,
    pub dims: Vec<usize>,
    pub voxels: u64,
    pub object_voxels: u64,
}

impl InputInfo {
    /// `spec` as read into `grid`.
    pub fn of(spec: &InputSpec, grid: &Grid) -> Self {
        InputInfo {
            name: spec.name(),
            spec: spec.clone(),
            dims: grid.dims().to_vec(),
            voxels: grid.len() as u64,
            object_voxels: grid.count() as u64,
        }
    }

    /// `spec` when it could not be read: its name only.
    pub fn unread(spec: &InputSpec) -> Self {
        InputInfo {
            name: spec.name(),
            spec: spec.clone(),
            dims: Vec::new(),
            voxels: 0,
            object_voxels: 0,
        }
    }
}

/// What a child process prints (one JSON line).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChildOutput {
    pub input: InputInfo,
    pub run: BackendRun,
}

/// A backend that could not be measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    pub backend: BackendKind,
    pub error: String,
}

/// All backends on one input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputReport {
    pub input: InputInfo,
    pub results: Vec<BackendRun>,
    pub failures: Vec<Failure>,
    /// Whether every measured backend built the same tree (sphere counts and errors per level).
    pub backends_agree: Option<bool>,
    /// [`super::bandwidth::EDT_BYTES_PER_VOXEL`] × voxels at the measured bandwidth.
    pub edt_floor_s: Option<f64>,
}

/// A whole benchmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// When it started, UTC (`YYYY-MM-DD HH:MM:SS`).
    pub date_utc: String,
    pub machine: Machine,
    pub config: Config,
    pub inputs: Vec<InputReport>,
    pub bandwidth: Option<Bandwidth>,
    /// Whether each backend ran in its own child process.
    pub child_processes: bool,
}

/// Stage keys, labels and how they are taken, in report order.
pub const STAGES: &[(&str, &str)] = &[
    ("upload", "upload of the finest grid (direct call)"),
    ("edt", "EDT, all levels"),
    ("edt_finest", "EDT, finest level"),
    (
        "edt_call",
        "Backend::edt on the finest level, incl. DT² read-back (direct call)",
    ),
    (
        "power",
        "power labeling, all levels (kernels/twins named power*)",
    ),
    (
        "rdma",
        "RDMA marking + compaction, all levels (kernels/twins named rdma*)",
    ),
    (
        "medial_axis",
        "medial axis (EDT + power + RDMA + ball list to host), all levels",
    ),
    ("or_reduce", "OR reduction, all levels"),
    ("linking", "linking (label gather + parent search)"),
    (
        "reconstruction",
        "reconstruction: union of the grown balls (reverse EDT), all levels",
    ),
    ("extension", "extension (radius growth + reconstruction)"),
    ("error", "error (Hamming at the finest grid), all levels"),
    (
        "read_back",
        "read-back of the finest field, 4 B/voxel on the GPU (Backend::download, direct call)",
    ),
];

pub fn label_of(key: &str) -> String {
    STAGES
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, l)| l.to_string())
        .unwrap_or_else(|| key.to_string())
}

/// Samples of named quantities, in first-seen order.
#[derive(Default)]
pub struct Samples(Vec<(String, Vec<f64>)>);

impl Samples {
    pub fn push(&mut self, key: &str, d: Duration) {
        let s = d.as_secs_f64();
        match self.0.iter_mut().find(|(k, _)| k == key) {
            Some((_, v)) => v.push(s),
            None => self.0.push((key.to_string(), vec![s])),
        }
    }
    fn get(&self, key: &str) -> Option<Stat> {
        self.0
            .iter()
            .find(|(k, _)| k == key)
            .and_then(|(_, v)| Stat::of(v))
    }
    pub fn stats(&self, order: &[&str]) -> Vec<StageStat> {
        let mut keys: Vec<&str> = order
            .iter()
            .copied()
            .filter(|k| self.0.iter().any(|(n, _)| n == k))
            .collect();
        for (k, _) in &self.0 {
            if !keys.contains(&k.as_str()) {
                keys.push(k);
            }
        }
        keys.into_iter()
            .filter_map(|k| {
                self.get(k).map(|stat| StageStat {
                    key: k.to_string(),
                    label: label_of(k),
                    stat,
                })
            })
            .collect()
    }
}

/// A duration with a unit: `1.23 s`, `45.6 ms`, `789 µs`.
fn secs(s: f64) -> String {
    if s >= 100.0 {
        format!("{s:.1} s")
    } else if s >= 1.0 {
        format!("{s:.2} s")
    } else if s >= 0.1 {
        format!("{:.0} ms", s * 1e3)
    } else if s >= 0.001 {
        format!("{:.1} ms", s * 1e3)
    } else {
        format!("{:.0} µs", s * 1e6)
    }
}

fn cell(s: &Stat) -> String {
    if s.n > 1 {
        format!("{} ({}–{})", secs(s.median_s), secs(s.min_s), secs(s.max_s))
    } else {
        secs(s.median_s)
    }
}

fn mib(b: u64) -> String {
    format!("{:.0} MiB", b as f64 / (1u64 << 20) as f64)
}

pub fn find<'a>(v: &'a [StageStat], key: &str) -> Option<&'a Stat> {
    v.iter().find(|s| s.key == key).map(|s| &s.stat)
}

/// The report as text tables (median (min–max) over the runs).
pub fn render(r: &Report) -> String {
    let mut o = String::new();
    let m = &r.machine;
    let _ = writeln!(
        o,
        "hdma bench, {} UTC: {} cores ({} rayon threads), {}, {:.1} GiB",
        r.date_utc,
        m.nproc,
        m.rayon_threads,
        m.cpu_model,
        m.mem_total_bytes as f64 / (1u64 << 30) as f64
    );
    let _ = writeln!(
        o,
        "{} measured runs after {} warm-up build(s) per input and backend; extended tree, factor {}, border {:?}; {}",
        r.config.runs,
        r.config.warmup,
        r.config.factor,
        r.config.border,
        if r.child_processes {
            "each backend in its own child process"
        } else {
            "all in one process"
        }
    );
    let mut devices: Vec<String> = Vec::new();
    for res in r.inputs.iter().flat_map(|i| i.results.iter()) {
        let d = format!("{}: {}", res.backend.name(), res.device);
        if !devices.contains(&d) {
            devices.push(d);
        }
    }
    for d in &devices {
        let _ = writeln!(o, "device {d}");
    }
    if let Some(b) = &r.bandwidth {
        let _ = writeln!(
            o,
            "memory bandwidth (2 × {} MiB, read + write counted, best of 5): copy {:.2} GB/s \
             (1 thread {:.2}), stream {:.2} GB/s (1 thread {:.2}); EDT floor = {} B/voxel at {:.2} GB/s",
            b.buffer_mib,
            b.copy_all_gbs,
            b.copy_1t_gbs,
            b.stream_all_gbs,
            b.stream_1t_gbs,
            b.edt_bytes_per_voxel,
            b.best_gbs
        );
    }
    for ir in &r.inputs {
        let i = &ir.input;
        let _ = writeln!(
            o,
            "\n{}: {:?} = {:.2} M voxels, {} object voxels",
            i.name,
            i.dims,
            i.voxels as f64 / 1e6,
            i.object_voxels
        );
        for f in &ir.failures {
            let _ = writeln!(o, "  {}: not measured: {}", f.backend.name(), f.error);
        }
        if ir.results.is_empty() {
            continue;
        }
        let w = 34;
        let mut row = |name: &str, cells: Vec<String>| {
            let _ = write!(o, "  {name:<w$}");
            for c in cells {
                let _ = write!(o, " {c:>28}");
            }
            let _ = writeln!(o);
        };
        let res = &ir.results;
        row(
            "median (min–max)",
            res.iter().map(|x| x.backend.name().to_string()).collect(),
        );
        let opt = |v: Option<f64>| v.map(secs).unwrap_or_else(|| "-".into());
        row(
            "device creation (once)",
            res.iter().map(|x| opt(x.device_creation_s)).collect(),
        );
        row(
            "pipeline compilation (once)",
            res.iter().map(|x| opt(x.pipeline_compilation_s)).collect(),
        );
        row(
            "first build (warm-up)",
            res.iter()
                .map(|x| opt(x.warmup_s.first().copied()))
                .collect(),
        );
        row(
            "WHOLE EXTENDED BUILD",
            res.iter().map(|x| cell(&x.build)).collect(),
        );
        row(
            "  voxels per second",
            res.iter()
                .map(|x| format!("{:.1} M/s", x.voxels_per_s / 1e6))
                .collect(),
        );
        row(
            "instrumented build (profiled)",
            res.iter()
                .map(|x| {
                    x.instrumented_build
                        .as_ref()
                        .map(cell)
                        .unwrap_or_else(|| "-".into())
                })
                .collect(),
        );
        for (key, _) in STAGES {
            row(
                key,
                res.iter()
                    .map(|x| find(&x.stages, key).map(cell).unwrap_or_else(|| "-".into()))
                    .collect(),
            );
        }
        if let Some(f) = ir.edt_floor_s {
            row(
                "edt floor (bandwidth)",
                res.iter().map(|_| secs(f)).collect(),
            );
        }
        row(
            "read-back bytes per build",
            res.iter()
                .map(|x| {
                    x.read_back_bytes_per_build
                        .map(|b| format!("{:.2} MiB", b as f64 / (1u64 << 20) as f64))
                        .unwrap_or_else(|| "-".into())
                })
                .collect(),
        );
        row(
            "peak device memory (one build)",
            res.iter()
                .map(|x| {
                    x.device_bytes_per_voxel
                        .map(|b| format!("{b:.2} B/voxel"))
                        .unwrap_or_else(|| "-".into())
                })
                .collect(),
        );
        row(
            "peak host memory (one build)",
            res.iter()
                .map(|x| {
                    let p = x
                        .memory
                        .build_peak_bytes
                        .unwrap_or(x.memory.process_peak_bytes);
                    format!("{} = {:.1} B/voxel", mib(p), x.memory.peak_bytes_per_voxel)
                })
                .collect(),
        );
        row(
            "  added by the build",
            res.iter()
                .map(|x| match x.memory.added_bytes_per_voxel {
                    Some(a) => format!("{a:.1} B/voxel"),
                    None => "-".into(),
                })
                .collect(),
        );
        row(
            "  process peak / baseline",
            res.iter()
                .map(|x| {
                    format!(
                        "{} / {}",
                        mib(x.memory.process_peak_bytes),
                        mib(x.memory.baseline_bytes)
                    )
                })
                .collect(),
        );
        row(
            "plain-build split (BuildStats)",
            res.iter().map(|_| String::new()).collect(),
        );
        for key in ["medial_axis", "or_reduce", "linking", "extension", "error"] {
            row(
                &format!("  {key}"),
                res.iter()
                    .map(|x| {
                        find(&x.build_stats, key)
                            .map(cell)
                            .unwrap_or_else(|| "-".into())
                    })
                    .collect(),
            );
        }
        let mut names: Vec<String> = Vec::new();
        for x in res {
            for k in &x.kernels {
                if !names.contains(&k.key) {
                    names.push(k.key.clone());
                }
            }
        }
        row(
            "kernels / CPU twins (sum of levels)",
            res.iter().map(|_| String::new()).collect(),
        );
        for n in &names {
            row(
                &format!("  {n}"),
                res.iter()
                    .map(|x| find(&x.kernels, n).map(cell).unwrap_or_else(|| "-".into()))
                    .collect(),
            );
        }
        let levels = &res[0].levels;
        let _ = writeln!(
            o,
            "  tree: {} levels, spheres per level (root first) {:?}; backends agree: {}; instrumented = plain: {}",
            levels.len(),
            levels.iter().map(|l| l.spheres).collect::<Vec<_>>(),
            match ir.backends_agree {
                Some(true) => "yes",
                Some(false) => "NO",
                None => "n/a",
            },
            if res.iter().all(|x| x.instrumented_tree_same) {
                "yes"
            } else {
                "NO"
            }
        );
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_median_and_range() {
        let s = Stat::of(&[3.0, 1.0, 2.0, 10.0]).expect("stat");
        assert_eq!(s.median_s, 2.5);
        assert_eq!((s.min_s, s.max_s, s.n), (1.0, 10.0, 4));
        assert_eq!(Stat::of(&[4.0, 1.0, 2.0]).expect("stat").median_s, 2.0);
        assert!(Stat::of(&[]).is_none());
    }
}
