//! `hdma bench`: wall-clock timings of the whole extended build and of each stage, on the GPU
//! and CPU backends side by side, with the one-time GPU costs (device creation, pipeline
//! compilation), voxels per second, peak host memory and a memory-bandwidth floor.
//!
//! # What is measured
//!
//! For every input and backend: `warmup` plain builds, then `runs` rounds of
//!
//! 1. a plain [`build`] (the number users get; its peak host memory is recorded);
//! 2. an instrumented build: the same build through a wrapper [`Backend`] that times every
//!    backend call. On the GPU, profiling is switched on ([`GpuBackend::set_profiling`]), so
//!    every kernel is submitted and waited for alone and its time attributed to its stage (the
//!    plain build overlaps stages and lets asynchronous work land in whichever later call
//!    waits, so its [`BuildStats`] split is not a per-stage measure on the GPU). On the CPU,
//!    the medial axis is split into its CPU twins (EDT; power labeling, which marks the RDMA
//!    in its last pass as the GPU kernel does);
//! 3. direct calls on the finest level: [`Backend::upload`], [`Backend::edt`] (device EDT and
//!    the read-back of DT², the figure comparable with a host EDT library) and
//!    [`Backend::download`] (a per-voxel read-back: one u32 per voxel on the GPU).
//!
//! Steps 2 and 3 run in the first `stage_runs` rounds only when [`Config::stage_runs`] is set
//! (very large inputs on a software driver). Each number is reported as the median and the
//! min–max over the runs.
//!
//! # Peak host memory
//!
//! By default every (input, backend) pair runs in a child process (`hdma bench --child`,
//! re-invoking the current executable), so one backend's allocations never count against the
//! other. Inside it, the kernel's peak-RSS counter (`VmHWM` of `/proc/self/status`) is reset
//! before each plain build by writing `5` to `/proc/self/clear_refs` (Linux ≥ 4.0), so the
//! figure is the resident peak of one build (including what the process already holds: the
//! input grid, the device and its pipelines). Where the reset is refused, the child's process
//! peak is reported and marked as such. On lavapipe, device memory is host memory, so it is in
//! these figures.
use crate::backend::{Backend, CpuBackend, CpuLabels};
use crate::cpu::edt::Border;
use crate::cpu::envelope::Scale;
use crate::cpu::rdma::Ball;
use crate::cpu::reverse::Site;
use crate::error::{Error, Result};
use crate::gpu::{GpuBackend, GpuContext};
use crate::tree::{build, Algorithm, BuildOptions, BuildStats, SphereTree};
use crate::volume::Grid;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ffi::OsString;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Bytes the separable EDT moves per voxel at best: three passes, each reading and writing
/// one 4-byte word per voxel.
pub const EDT_BYTES_PER_VOXEL: f64 = 24.0;

/// Default buffer of the bandwidth test, in MiB.
pub const DEFAULT_BANDWIDTH_MIB: usize = 256;

/// One input of a benchmark.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InputSpec {
    /// A volume file (any format [`crate::io::read_image`] reads).
    File(PathBuf),
    /// A built-in shape ([`crate::shapes::parse_shape`]).
    Shape(String),
}

impl InputSpec {
    /// A short name: the file name, or `shape SPEC`.
    pub fn name(&self) -> String {
        match self {
            InputSpec::File(p) => p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.display().to_string()),
            InputSpec::Shape(s) => format!("shape {s}"),
        }
    }

    /// Reads the object (`value > threshold` for files).
    pub fn load(&self, threshold: u64) -> Result<Grid> {
        match self {
            InputSpec::File(p) => {
                crate::io::read_grid(p, &crate::io::ReadOptions::default(), threshold)
            }
            InputSpec::Shape(s) => crate::shapes::parse_shape(s),
        }
    }

    fn child_args(&self) -> Vec<OsString> {
        match self {
            InputSpec::File(p) => vec![p.clone().into_os_string()],
            InputSpec::Shape(s) => vec!["--shape".into(), s.into()],
        }
    }
}

/// A backend to benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Which {
    /// [`GpuBackend`] on the adapter chosen from the environment.
    Gpu,
    /// [`CpuBackend`].
    Cpu,
}

impl Which {
    /// `gpu` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            Which::Gpu => "gpu",
            Which::Cpu => "cpu",
        }
    }
}

/// What every measured build does.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Config {
    /// Measured rounds per input and backend (≥ 1).
    pub runs: usize,
    /// Unmeasured builds before them.
    pub warmup: usize,
    /// Rounds (of the first `runs`) that also do the instrumented build and the direct stage
    /// calls; `None` = every round, 0 = whole builds only (for very large inputs).
    #[serde(default)]
    pub stage_runs: Option<usize>,
    /// Pyramid factor.
    pub factor: usize,
    /// Border mode.
    pub border: Border,
    /// Foreground threshold of file inputs.
    pub threshold: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            runs: 5,
            warmup: 1,
            stage_runs: None,
            factor: 2,
            border: Border::Background,
            threshold: 0,
        }
    }
}

impl Config {
    fn check(&self) -> Result<()> {
        if self.runs == 0 {
            return Err(Error::Invalid("--runs must be at least 1".into()));
        }
        if self.factor < 2 {
            return Err(Error::Invalid(format!(
                "factor {}: the pyramid needs a factor of at least 2",
                self.factor
            )));
        }
        Ok(())
    }

    fn options(&self) -> BuildOptions {
        BuildOptions {
            algorithm: Algorithm::Extended,
            factor: self.factor,
            border: self.border,
            dag: false,
            check_leaves: false,
            ..Default::default()
        }
    }
}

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
    pub backend: Which,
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
    /// Bytes of the `read_back` stage on the GPU (one u32 per voxel).
    pub read_back_field_bytes: u64,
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

/// What a child process prints (one JSON line).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChildOutput {
    pub input: InputInfo,
    pub run: BackendRun,
}

/// A backend that could not be measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    pub backend: Which,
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
    /// [`EDT_BYTES_PER_VOXEL`] × voxels at the measured bandwidth.
    pub edt_floor_s: Option<f64>,
}

/// The machine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    pub nproc: usize,
    pub cpu_model: String,
    pub mem_total_bytes: u64,
    pub rayon_threads: usize,
}

/// Result of the memory-bandwidth test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bandwidth {
    /// Size of each of the source and destination buffers.
    pub buffer_mib: usize,
    pub threads: usize,
    /// Best of the repetitions, bytes read + bytes written per second (the STREAM count).
    pub copy_1t_gbs: f64,
    pub copy_all_gbs: f64,
    /// `dst[i] = src[i] + 1` over u32.
    pub stream_1t_gbs: f64,
    pub stream_all_gbs: f64,
    /// The best of the four: the floor below uses it.
    pub best_gbs: f64,
    /// The best single-thread figure (for single-thread peers).
    pub best_1t_gbs: f64,
    pub edt_bytes_per_voxel: f64,
}

impl Bandwidth {
    /// Time to move [`EDT_BYTES_PER_VOXEL`] per voxel at the best bandwidth.
    pub fn edt_floor_s(&self, voxels: u64) -> f64 {
        EDT_BYTES_PER_VOXEL * voxels as f64 / (self.best_gbs * 1e9)
    }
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

// ---- memory and machine ------------------------------------------------------------------

fn status_kib(key: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Peak resident set of this process (`VmHWM`), bytes (0 where unknown).
pub fn peak_rss_bytes() -> u64 {
    status_kib("VmHWM:").unwrap_or(0) * 1024
}

/// Current resident set (`VmRSS`), bytes (0 where unknown).
pub fn rss_bytes() -> u64 {
    status_kib("VmRSS:").unwrap_or(0) * 1024
}

/// Resets `VmHWM` to the current resident set; false where the kernel refuses.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// This machine: cores, CPU model, memory.
pub fn machine() -> Machine {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let mem_total_bytes = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
        })
        .unwrap_or(0)
        * 1024;
    Machine {
        nproc: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        cpu_model,
        mem_total_bytes,
        rayon_threads: rayon::current_num_threads(),
    }
}

/// The current time, UTC, as `YYYY-MM-DD HH:MM:SS`.
pub fn now_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86400), secs.rem_euclid(86400));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

// ---- bandwidth ---------------------------------------------------------------------------

/// Measures copy and stream bandwidth over two buffers of `mib` MiB, single-threaded and on
/// every rayon thread; best of `reps` repetitions each.
pub fn bandwidth(mib: usize, reps: usize) -> Result<Bandwidth> {
    if mib == 0 || mib > 16384 {
        return Err(Error::Invalid(format!(
            "bandwidth buffer of {mib} MiB: expected 1..=16384"
        )));
    }
    let reps = reps.max(1);
    let n = mib * (1 << 20) / 4;
    let src: Vec<u32> = (0..n as u32).collect();
    let mut dst = vec![1u32; n];
    let bytes = 2.0 * (n * 4) as f64;
    const CHUNK: usize = 1 << 18;
    let mut best = |f: &mut dyn FnMut(&[u32], &mut [u32])| {
        let mut b = 0.0f64;
        for _ in 0..reps {
            let t = Instant::now();
            f(&src, &mut dst);
            let s = t.elapsed().as_secs_f64().max(1e-9);
            b = b.max(bytes / s / 1e9);
        }
        b
    };
    let copy_1t = best(&mut |s, d| d.copy_from_slice(s));
    let copy_all = best(&mut |s, d| {
        d.par_chunks_mut(CHUNK)
            .zip(s.par_chunks(CHUNK))
            .for_each(|(d, s)| d.copy_from_slice(s))
    });
    let stream_1t = best(&mut |s, d| {
        for (d, s) in d.iter_mut().zip(s) {
            *d = s.wrapping_add(1);
        }
    });
    let stream_all = best(&mut |s, d| {
        d.par_chunks_mut(CHUNK)
            .zip(s.par_chunks(CHUNK))
            .for_each(|(d, s)| {
                for (d, s) in d.iter_mut().zip(s) {
                    *d = s.wrapping_add(1);
                }
            })
    });
    std::hint::black_box(&dst);
    let best_1t = copy_1t.max(stream_1t);
    Ok(Bandwidth {
        buffer_mib: mib,
        threads: rayon::current_num_threads(),
        copy_1t_gbs: copy_1t,
        copy_all_gbs: copy_all,
        stream_1t_gbs: stream_1t,
        stream_all_gbs: stream_all,
        best_gbs: best_1t.max(copy_all).max(stream_all),
        best_1t_gbs: best_1t,
        edt_bytes_per_voxel: EDT_BYTES_PER_VOXEL,
    })
}

// ---- instrumented backends ---------------------------------------------------------------

/// A phase inside one backend call: a GPU kernel (profiled) or a CPU twin.
struct Phase {
    name: String,
    time: Duration,
}

/// A backend that can say where the time of its last calls went.
trait Clocked: Backend {
    /// Phases recorded since the last call.
    fn take_phases(&mut self) -> Vec<Phase>;
}

impl Clocked for GpuBackend {
    fn take_phases(&mut self) -> Vec<Phase> {
        self.take_timings()
            .into_iter()
            .map(|t| Phase {
                name: t.stage.to_string(),
                time: t.time,
            })
            .collect()
    }
}

/// The CPU backend with the medial axis split into its CPU twins (EDT; power labeling with
/// the RDMA marked in the last pass), timed one by one.
#[derive(Default)]
struct SplitCpu {
    cpu: CpuBackend,
    phases: Vec<Phase>,
}

impl SplitCpu {
    fn timed<T>(&mut self, name: &str, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let r = f();
        self.phases.push(Phase {
            name: name.to_string(),
            time: t.elapsed(),
        });
        r
    }
}

impl Clocked for SplitCpu {
    fn take_phases(&mut self) -> Vec<Phase> {
        std::mem::take(&mut self.phases)
    }
}

impl Backend for SplitCpu {
    type Field = Grid;
    type Labels = CpuLabels;
    fn describe(&self) -> String {
        self.cpu.describe()
    }
    fn memory_need(&self) -> crate::limits::Need {
        self.cpu.memory_need()
    }
    fn field_dims(&self, f: &Grid) -> Vec<usize> {
        self.cpu.field_dims(f)
    }
    fn upload(&mut self, grid: &Grid) -> Result<Grid> {
        self.cpu.upload(grid)
    }
    fn download(&mut self, f: &Grid) -> Result<Grid> {
        self.cpu.download(f)
    }
    fn edt(&mut self, f: &Grid, border: Border) -> Result<Vec<i32>> {
        self.cpu.edt(f, border)
    }
    fn medial_axis(&mut self, f: &Grid, border: Border) -> Result<(CpuLabels, Vec<Ball>)> {
        // The same calls as CpuBackend::medial_axis: the EDT, then power labeling with the
        // RDMA marked in its last pass (fused since the RDMA-fusion change).
        let dt = self.timed("edt", || crate::cpu::edt::edt(f, border))?;
        let (val, lab, balls) = self.timed("power_rdma", || {
            crate::cpu::power::power_labels_rdma(f.dims3(), f.d(), &dt)
        });
        Ok((
            CpuLabels {
                dims: f.dims().to_vec(),
                dt,
                val,
                lab,
            },
            balls,
        ))
    }
    fn read_dt(&mut self, l: &CpuLabels) -> Result<Vec<i32>> {
        self.cpu.read_dt(l)
    }
    fn read_labels(&mut self, l: &CpuLabels) -> Result<(Vec<i32>, Vec<u32>)> {
        self.cpu.read_labels(l)
    }
    fn labels_at(&mut self, l: &CpuLabels, points: &[u32]) -> Result<Vec<u32>> {
        self.cpu.labels_at(l, points)
    }
    fn or_reduce(&mut self, f: &Grid, factor: usize) -> Result<Grid> {
        self.cpu.or_reduce(f, factor)
    }
    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<Grid> {
        self.cpu.union_of_balls(dims, sites)
    }
    fn hamming(
        &mut self,
        object: &Grid,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)> {
        self.cpu.hamming(object, site_dims, sc, sites)
    }
}

/// One backend call of an instrumented build.
struct Event {
    method: &'static str,
    host: Duration,
    phases: Vec<Phase>,
}

/// Times every call of the wrapped backend.
struct Instrumented<'a, B: Clocked> {
    inner: &'a mut B,
    events: Vec<Event>,
}

impl<'a, B: Clocked> Instrumented<'a, B> {
    fn new(inner: &'a mut B) -> Self {
        let _ = inner.take_phases();
        Instrumented {
            inner,
            events: Vec::new(),
        }
    }
    fn call<T>(&mut self, method: &'static str, f: impl FnOnce(&mut B) -> T) -> T {
        let t = Instant::now();
        let r = f(self.inner);
        let host = t.elapsed();
        let phases = self.inner.take_phases();
        self.events.push(Event {
            method,
            host,
            phases,
        });
        r
    }
    fn host(&self, method: &str) -> Duration {
        self.events
            .iter()
            .filter(|e| e.method == method)
            .map(|e| e.host)
            .sum()
    }
    /// Total of the phases of `method` calls whose name starts with `prefix` (every level, or
    /// the first call only: the finest level).
    /// `None` when no such phase ran.
    fn phases(&self, method: &str, prefix: &str, first_only: bool) -> Option<Duration> {
        let mut it: Box<dyn Iterator<Item = &Event>> =
            Box::new(self.events.iter().filter(|e| e.method == method));
        if first_only {
            it = Box::new(it.take(1));
        }
        let times: Vec<Duration> = it
            .flat_map(|e| e.phases.iter())
            .filter(|p| p.name.starts_with(prefix))
            .map(|p| p.time)
            .collect();
        (!times.is_empty()).then(|| times.into_iter().sum())
    }
    /// Every phase name with its total, in order of first appearance.
    fn phase_totals(&self) -> Vec<(String, Duration)> {
        let mut out: Vec<(String, Duration)> = Vec::new();
        for p in self.events.iter().flat_map(|e| e.phases.iter()) {
            match out.iter_mut().find(|(n, _)| *n == p.name) {
                Some((_, d)) => *d += p.time,
                None => out.push((p.name.clone(), p.time)),
            }
        }
        out
    }
}

impl<'a, B: Clocked> Backend for Instrumented<'a, B> {
    type Field = B::Field;
    type Labels = B::Labels;
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn memory_need(&self) -> crate::limits::Need {
        self.inner.memory_need()
    }
    fn device_memory(&self) -> Option<u64> {
        self.inner.device_memory()
    }
    fn field_dims(&self, f: &Self::Field) -> Vec<usize> {
        self.inner.field_dims(f)
    }
    fn upload(&mut self, grid: &Grid) -> Result<Self::Field> {
        self.call("upload", |b| b.upload(grid))
    }
    fn download(&mut self, f: &Self::Field) -> Result<Grid> {
        self.call("download", |b| b.download(f))
    }
    fn edt(&mut self, f: &Self::Field, border: Border) -> Result<Vec<i32>> {
        self.call("edt", |b| b.edt(f, border))
    }
    fn medial_axis(
        &mut self,
        f: &Self::Field,
        border: Border,
    ) -> Result<(Self::Labels, Vec<Ball>)> {
        self.call("medial_axis", |b| b.medial_axis(f, border))
    }
    fn read_dt(&mut self, l: &Self::Labels) -> Result<Vec<i32>> {
        self.call("read_dt", |b| b.read_dt(l))
    }
    fn read_labels(&mut self, l: &Self::Labels) -> Result<(Vec<i32>, Vec<u32>)> {
        self.call("read_labels", |b| b.read_labels(l))
    }
    fn labels_at(&mut self, l: &Self::Labels, points: &[u32]) -> Result<Vec<u32>> {
        self.call("labels_at", |b| b.labels_at(l, points))
    }
    fn or_reduce(&mut self, f: &Self::Field, factor: usize) -> Result<Self::Field> {
        self.call("or_reduce", |b| b.or_reduce(f, factor))
    }
    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<Self::Field> {
        self.call("union_of_balls", |b| b.union_of_balls(dims, sites))
    }
    fn hamming(
        &mut self,
        object: &Self::Field,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)> {
        self.call("hamming", |b| b.hamming(object, site_dims, sc, sites))
    }
}

// ---- one backend on one input ------------------------------------------------------------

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

fn label_of(key: &str) -> String {
    STAGES
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, l)| l.to_string())
        .unwrap_or_else(|| key.to_string())
}

/// Samples of named quantities, in first-seen order.
#[derive(Default)]
struct Samples(Vec<(String, Vec<f64>)>);

impl Samples {
    fn push(&mut self, key: &str, d: Duration) {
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
    fn stats(&self, order: &[&str]) -> Vec<StageStat> {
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

fn push_build_stats(s: &mut Samples, st: &BuildStats) {
    s.push("medial_axis", st.medial_axis);
    s.push("or_reduce", st.or_reduce);
    s.push("linking", st.linking);
    s.push("extension", st.extension);
    s.push("error", st.error);
    s.push("total", st.total);
}

fn summary(tree: &SphereTree) -> Vec<LevelSummary> {
    tree.levels
        .iter()
        .map(|l| LevelSummary {
            dims: l.dims.clone(),
            spheres: l.spheres.len(),
            extra_voxels: l.extra_voxels,
        })
        .collect()
}

/// Hooks of a backend the generic measuring loop needs.
trait Bench: Clocked {
    fn read_back(&self) -> Option<u64>;
}

impl Bench for GpuBackend {
    fn read_back(&self) -> Option<u64> {
        Some(self.read_back_bytes())
    }
}

impl Bench for SplitCpu {
    fn read_back(&self) -> Option<u64> {
        None
    }
}

/// The plain build of the CPU must be the real [`CpuBackend`]; the GPU's is the backend itself.
fn plain_build<B: Bench>(
    b: &mut B,
    plain_cpu: bool,
    grid: &Grid,
    opts: &BuildOptions,
) -> Result<(SphereTree, BuildStats)> {
    b.set_profiling(false);
    if plain_cpu {
        build(&mut CpuBackend, grid, opts, &mut |_| {})
    } else {
        build(b, grid, opts, &mut |_| {})
    }
}

struct Setup {
    device_creation_s: Option<f64>,
    pipeline_compilation_s: Option<f64>,
    note: Option<String>,
}

/// What `measure` is told about the backend it measures.
struct Job {
    which: Which,
    /// Plain builds on [`CpuBackend`] itself rather than on the measured wrapper.
    plain_cpu: bool,
    setup: Setup,
    load_s: f64,
}

fn measure<B: Bench>(
    b: &mut B,
    job: Job,
    info: &InputInfo,
    grid: &Grid,
    cfg: &Config,
    progress: &mut dyn FnMut(&str),
) -> Result<BackendRun> {
    let Job {
        which,
        plain_cpu,
        setup,
        load_s,
    } = job;
    let opts = cfg.options();
    let tag = format!("{} [{}]", info.name, which.name());
    let mut warmup_s = Vec::new();
    for i in 0..cfg.warmup {
        progress(&format!("{tag}: warm-up {}/{} ...", i + 1, cfg.warmup));
        let t = Instant::now();
        plain_build(b, plain_cpu, grid, &opts)?;
        warmup_s.push(t.elapsed().as_secs_f64());
    }
    let baseline = rss_bytes();
    let mut builds = Vec::new();
    let mut stats = Samples::default();
    let mut stages = Samples::default();
    let mut kernels = Samples::default();
    let mut instrumented = Vec::new();
    let mut build_peak: Option<u64> = None;
    let mut can_reset = true;
    let mut read_back_bytes = None;
    let mut levels = Vec::new();
    let mut same = true;
    let n = grid.len();
    for run in 0..cfg.runs {
        // 1. Plain build.
        can_reset = can_reset && reset_peak_rss();
        let rb0 = b.read_back();
        let t = Instant::now();
        let (tree, st) = plain_build(b, plain_cpu, grid, &opts)?;
        let total = t.elapsed();
        if can_reset {
            let p = peak_rss_bytes();
            build_peak = Some(build_peak.map_or(p, |q| q.max(p)));
        }
        if let (Some(a), Some(z)) = (rb0, b.read_back()) {
            read_back_bytes = Some(z.saturating_sub(a));
        }
        builds.push(total.as_secs_f64());
        push_build_stats(&mut stats, &st);
        levels = summary(&tree);
        drop(tree);

        let stage_round = run < cfg.stage_runs.unwrap_or(cfg.runs);
        if !stage_round {
            progress(&format!(
                "{tag}: run {}/{}: build {:.3} s",
                run + 1,
                cfg.runs,
                total.as_secs_f64()
            ));
            continue;
        }

        // 2. Instrumented build.
        b.set_profiling(true);
        let mut ib = Instrumented::new(&mut *b);
        let t = Instant::now();
        let r = build(&mut ib, grid, &opts, &mut |_| {});
        let itotal = t.elapsed();
        let (itree, ist) = r?;
        same = same && summary(&itree) == levels;
        drop(itree);
        instrumented.push(itotal.as_secs_f64());
        // Kernels (GPU) and twins (CPU) are grouped by name: edt_*, power_*, rdma_*.
        for (key, prefix, first) in [
            ("edt", "edt", false),
            ("edt_finest", "edt", true),
            ("power", "power", false),
            ("rdma", "rdma", false),
        ] {
            if let Some(d) = ib.phases("medial_axis", prefix, first) {
                stages.push(key, d);
            }
        }
        stages.push("medial_axis", ib.host("medial_axis"));
        stages.push("or_reduce", ib.host("or_reduce"));
        stages.push("linking", ist.linking);
        stages.push("reconstruction", ib.host("union_of_balls"));
        stages.push("extension", ist.extension);
        stages.push("error", ist.error);
        for (name, d) in ib.phase_totals() {
            kernels.push(&name, d);
        }
        b.set_profiling(false);
        let _ = b.take_phases();

        // 3. Direct calls on the finest level.
        let t = Instant::now();
        let field = b.upload(grid)?;
        stages.push("upload", t.elapsed());
        let t = Instant::now();
        let dt = b.edt(&field, cfg.border)?;
        stages.push("edt_call", t.elapsed());
        drop(dt);
        let t = Instant::now();
        let back = b.download(&field)?;
        stages.push("read_back", t.elapsed());
        drop((back, field));
        let _ = b.take_phases();

        progress(&format!(
            "{tag}: run {}/{}: build {:.3} s, instrumented {:.3} s",
            run + 1,
            cfg.runs,
            total.as_secs_f64(),
            itotal.as_secs_f64()
        ));
    }
    let build = Stat::of(&builds).ok_or_else(|| Error::Invalid("no run".into()))?;
    let process_peak = peak_rss_bytes();
    let peak = build_peak.unwrap_or(process_peak);
    let stage_order: Vec<&str> = STAGES.iter().map(|(k, _)| *k).collect();
    Ok(BackendRun {
        backend: which,
        device: b.describe(),
        device_creation_s: setup.device_creation_s,
        pipeline_compilation_s: setup.pipeline_compilation_s,
        setup_note: setup.note,
        load_s,
        warmup_s,
        voxels_per_s: n as f64 / build.median_s.max(1e-12),
        build,
        build_stats: stats.stats(&[
            "medial_axis",
            "or_reduce",
            "linking",
            "extension",
            "error",
            "total",
        ]),
        stages: stages.stats(&stage_order),
        instrumented_build: Stat::of(&instrumented),
        kernels: kernels.stats(&[]),
        read_back_bytes_per_build: read_back_bytes,
        read_back_field_bytes: (n * 4) as u64,
        memory: Memory {
            baseline_bytes: baseline,
            build_peak_bytes: build_peak,
            process_peak_bytes: process_peak,
            peak_bytes_per_voxel: peak as f64 / n.max(1) as f64,
            added_bytes_per_voxel: build_peak
                .map(|p| p.saturating_sub(baseline) as f64 / n.max(1) as f64),
            method: if build_peak.is_some() {
                "per plain build: VmHWM reset through /proc/self/clear_refs before each".into()
            } else {
                "process peak (VmHWM could not be reset)".into()
            },
        },
        levels,
        instrumented_tree_same: same,
    })
}

/// Benchmarks one backend on one input in this process (what a child does).
pub fn bench_one(
    input: &InputSpec,
    which: Which,
    cfg: &Config,
    progress: &mut dyn FnMut(&str),
) -> Result<ChildOutput> {
    cfg.check()?;
    let name = input.name();
    progress(&format!("{name} [{}]: loading", which.name()));
    let t = Instant::now();
    let grid = input.load(cfg.threshold)?;
    let load_s = t.elapsed().as_secs_f64();
    let info = InputInfo {
        name,
        spec: input.clone(),
        dims: grid.dims().to_vec(),
        voxels: grid.len() as u64,
        object_voxels: grid.count() as u64,
    };
    let run = match which {
        Which::Cpu => {
            let mut b = SplitCpu::default();
            let setup = Setup {
                device_creation_s: None,
                pipeline_compilation_s: None,
                note: None,
            };
            let job = Job {
                which,
                plain_cpu: true,
                setup,
                load_s,
            };
            measure(&mut b, job, &info, &grid, cfg, progress)?
        }
        Which::Gpu => {
            progress(&format!("{} [gpu]: creating the device", info.name));
            let t = Instant::now();
            let ctx = GpuContext::new()?;
            let with_kernels = t.elapsed().as_secs_f64();
            // GpuContext::new compiles every kernel; compile them once more on the same device
            // to split the two costs.
            let t = Instant::now();
            let again = crate::gpu::kernels::Kernels::new(&ctx.device)?;
            let compile = t.elapsed().as_secs_f64();
            drop(again);
            let mut b = GpuBackend::with_context(Arc::new(ctx))?;
            let setup = Setup {
                device_creation_s: Some((with_kernels - compile).max(0.0)),
                pipeline_compilation_s: Some(compile),
                note: Some(
                    "GpuContext::new timed whole; compilation = compiling every one-chunk kernel \
                     again on the same device; device creation = the rest. lavapipe JITs each \
                     shader on its first dispatch, which lands in the first warm-up build"
                        .into(),
                ),
            };
            let job = Job {
                which,
                plain_cpu: false,
                setup,
                load_s,
            };
            measure(&mut b, job, &info, &grid, cfg, progress)?
        }
    };
    Ok(ChildOutput { input: info, run })
}

/// How the backends are run.
#[derive(Clone, Debug)]
pub enum Mode {
    /// Each (input, backend) in a child process of this executable (`bench --child`).
    Children(PathBuf),
    /// Everything in this process (memory figures are then per build only where the VmHWM
    /// reset works, and the backends share one process).
    InProcess,
}

fn run_child(
    exe: &Path,
    input: &InputSpec,
    which: Which,
    cfg: &Config,
) -> std::result::Result<ChildOutput, String> {
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("bench")
        .arg("--child")
        .args(["--backend", which.name()])
        .args(["--runs", &cfg.runs.to_string()])
        .args(["--warmup", &cfg.warmup.to_string()])
        .args(
            cfg.stage_runs
                .map(|n| vec!["--stage-runs".to_string(), n.to_string()])
                .unwrap_or_default(),
        )
        .args(["--factor", &cfg.factor.to_string()])
        .args([
            "--border",
            match cfg.border {
                Border::Background => "background",
                Border::Ignore => "ignore",
            },
        ])
        .args(["--threshold", &cfg.threshold.to_string()])
        .args(input.child_args())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit());
    let out = cmd
        .output()
        .map_err(|e| format!("starting {}: {e}", exe.display()))?;
    if !out.status.success() {
        return Err(format!(
            "the child process failed ({}); its error is above",
            out.status
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("reading the child's report: {e}"))
}

/// Benchmarks every input on every backend (see the module docs).
pub fn bench(
    inputs: &[InputSpec],
    backends: &[Which],
    cfg: &Config,
    mode: &Mode,
    bandwidth_mib: Option<usize>,
    progress: &mut dyn FnMut(&str),
) -> Result<Report> {
    cfg.check()?;
    let date_utc = now_utc();
    let bw = match bandwidth_mib {
        Some(mib) => {
            progress(&format!("bandwidth: 2 × {mib} MiB buffers ..."));
            let b = bandwidth(mib, 5)?;
            progress(&format!(
                "bandwidth: best {:.2} GB/s (single thread {:.2} GB/s)",
                b.best_gbs, b.best_1t_gbs
            ));
            Some(b)
        }
        None => None,
    };
    let mut reports = Vec::new();
    for input in inputs {
        let mut results = Vec::new();
        let mut failures = Vec::new();
        let mut info = None;
        for &which in backends {
            let r = match mode {
                Mode::Children(exe) => run_child(exe, input, which, cfg),
                Mode::InProcess => {
                    bench_one(input, which, cfg, progress).map_err(|e| e.to_string())
                }
            };
            match r {
                Ok(o) => {
                    info = Some(o.input);
                    results.push(o.run);
                }
                Err(e) => {
                    progress(&format!("{} [{}]: FAILED: {e}", input.name(), which.name()));
                    failures.push(Failure {
                        backend: which,
                        error: e,
                    });
                }
            }
        }
        let info = match info {
            Some(i) => i,
            None => {
                // Nothing ran: describe the input from a fresh load (or just its name).
                match input.load(cfg.threshold) {
                    Ok(g) => InputInfo {
                        name: input.name(),
                        spec: input.clone(),
                        dims: g.dims().to_vec(),
                        voxels: g.len() as u64,
                        object_voxels: g.count() as u64,
                    },
                    Err(_) => InputInfo {
                        name: input.name(),
                        spec: input.clone(),
                        dims: Vec::new(),
                        voxels: 0,
                        object_voxels: 0,
                    },
                }
            }
        };
        let backends_agree = if results.len() > 1 {
            Some(results.windows(2).all(|w| w[0].levels == w[1].levels))
        } else {
            None
        };
        let edt_floor_s = bw.as_ref().map(|b| b.edt_floor_s(info.voxels));
        reports.push(InputReport {
            input: info,
            results,
            failures,
            backends_agree,
            edt_floor_s,
        });
    }
    Ok(Report {
        date_utc,
        machine: machine(),
        config: cfg.clone(),
        inputs: reports,
        bandwidth: bw,
        child_processes: matches!(mode, Mode::Children(_)),
    })
}

// ---- text report -------------------------------------------------------------------------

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

fn find<'a>(v: &'a [StageStat], key: &str) -> Option<&'a Stat> {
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

    #[test]
    fn utc_date_format() {
        let d = now_utc();
        assert_eq!(d.len(), 19);
        assert!(d.starts_with("20"));
    }

    #[test]
    fn cpu_bench_on_a_small_shape() {
        let cfg = Config {
            runs: 2,
            warmup: 0,
            ..Default::default()
        };
        let out = bench_one(
            &InputSpec::Shape("ball:16".into()),
            Which::Cpu,
            &cfg,
            &mut |_| {},
        )
        .expect("bench");
        assert_eq!(out.input.voxels, 16 * 16 * 16);
        assert_eq!(out.run.build.n, 2);
        assert!(out.run.instrumented_tree_same);
        for key in [
            "edt",
            "power",
            "medial_axis",
            "error",
            "edt_call",
            "read_back",
        ] {
            assert!(find(&out.run.stages, key).is_some(), "{key}");
        }
        let r = Report {
            date_utc: now_utc(),
            machine: machine(),
            config: cfg,
            inputs: vec![InputReport {
                input: out.input.clone(),
                results: vec![out.run.clone()],
                failures: vec![],
                backends_agree: None,
                edt_floor_s: None,
            }],
            bandwidth: None,
            child_processes: false,
        };
        let text = render(&r);
        assert!(text.contains("WHOLE EXTENDED BUILD"));
        let json = serde_json::to_string(&r).expect("json");
        let back: Report = serde_json::from_str(&json).expect("parse");
        let (a, b) = (&back.inputs[0].results[0].build, &out.run.build);
        assert_eq!(a.n, b.n);
        assert!((a.median_s - b.median_s).abs() <= 1e-12 * b.median_s.max(1.0));
    }
}
