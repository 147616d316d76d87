//! `hdma bench`: wall-clock timings of the whole extended build and of each stage, on the GPU
//! and CPU backends side by side, with the one-time GPU costs (device creation, pipeline
//! compilation), voxels per second, peak host memory and a memory-bandwidth floor.
//!
//! # What is measured
//!
//! For every input and backend: `warmup` plain builds, then `runs` rounds of
//!
//! 1. a plain `build` (the number users get; its peak host memory is recorded);
//! 2. an instrumented build: the same build through a wrapper `Backend` that times every
//!    backend call, with profiling switched on (`Backend::set_profiling`: both backends
//!    report their stages as `backend::Stage`s). On the GPU every kernel is submitted and waited for alone and its time attributed to its stage (the
//!    plain build overlaps stages and lets asynchronous work land in whichever later call
//!    waits, so its `BuildStats` split is not a per-stage measure on the GPU). The CPU
//!    backend times each twin it runs (the medial axis as the EDT, then power labeling,
//!    which marks the RDMA in its last pass as the GPU kernel does);
//! 3. direct calls on the finest level: `Backend::upload`, `Backend::edt` (device EDT and
//!    the read-back of DT², the figure comparable with a host EDT library) and
//!    `Backend::download` (a per-voxel read-back: one bit per voxel on the GPU).
//!
//! Steps 2 and 3 run in the first `stage_runs` rounds only when [`config::Config::stage_runs`] is set
//! (very large inputs on a software driver). Each number is reported as the median and the
//! min–max over the runs.
//!
//! # Peak host memory
//!
//! By default every (input, backend) pair runs in a child process (`hdma bench --child JSON`,
//! re-invoking the current executable with its [`config::ChildConfig`] as JSON), so one backend's allocations never count against the
//! other. Inside it, the kernel's peak-RSS counter (`VmHWM` of `/proc/self/status`) is reset
//! before each plain build by writing `5` to `/proc/self/clear_refs` (Linux ≥ 4.0), so the
//! figure is the resident peak of one build (including what the process already holds: the
//! input grid, the device and its pipelines). Where the reset is refused, the child's process

mod bandwidth;
mod child;
mod config;
mod machine;
mod measure;
mod report;

use crate::cli::backend::BackendKind;
use crate::cli::DEFAULT_SHAPE;
use anyhow::Context;
use bandwidth::{bandwidth, DEFAULT_BANDWIDTH_MIB};
use child::{bench_one, run_child};
use clap::Args;
use config::{Config, InputSpec};
use hdma::medial::Border;
use hdma::Result;
use machine::{machine, now_utc};
use report::{Failure, InputInfo, InputReport, Report};
use std::path::PathBuf;

/// `hdma bench [INPUT...] [--shape S...] [...]`.
#[derive(Args, Clone)]
pub struct BenchArgs {
    /// Input volumes (.vol, .longvol, .pgm3d, .pgm).
    pub inputs: Vec<PathBuf>,
    /// Built-in shapes to bench as well (repeatable), e.g. --shape ball:128.
    #[arg(long = "shape")]
    pub shapes: Vec<String>,
    /// Measured runs per input and backend (median and min–max are reported).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Unmeasured builds before the runs.
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// Rounds that also time each stage (instrumented build and direct stage calls);
    /// default: every run; 0: whole builds only.
    #[arg(long)]
    pub stage_runs: Option<usize>,
    /// Print the results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Also measure the memory bandwidth and report the EDT floor (24 bytes per voxel).
    #[arg(long)]
    pub bandwidth: bool,
    /// Size of each buffer of the bandwidth test, in MiB.
    #[arg(long, default_value_t = DEFAULT_BANDWIDTH_MIB)]
    pub bandwidth_mib: usize,
    /// Pyramid factor (≥ 2).
    #[arg(long, default_value_t = 2)]
    pub factor: usize,
    #[arg(long, default_value = "background")]
    pub border: Border,
    /// Foreground = voxel value > threshold.
    #[arg(long, default_value_t = 0)]
    pub threshold: u64,
    /// Run every backend in this process instead of one child process per input and
    /// backend (peak memory then covers both backends unless the per-build reset works).
    #[arg(long)]
    pub in_process: bool,
    /// Internal: measure one input on one backend, given as JSON, and print its JSON.
    #[arg(long, hide = true, value_name = "JSON")]
    pub child: Option<String>,
}

/// Runs `hdma bench`: `auto` benches both backends, `gpu` or `cpu` one.
pub fn run(a: &BenchArgs, kind: BackendKind) -> anyhow::Result<i32> {
    let mut progress = |s: &str| eprintln!("hdma bench: {s}");
    if let Some(json) = &a.child {
        return child::child_main(json, &mut progress);
    }
    let cfg = Config {
        runs: a.runs,
        warmup: a.warmup,
        stage_runs: a.stage_runs,
        factor: a.factor,
        border: a.border,
        threshold: a.threshold,
    };
    let mut specs: Vec<InputSpec> = a.inputs.iter().cloned().map(InputSpec::File).collect();
    specs.extend(a.shapes.iter().cloned().map(InputSpec::Shape));
    if specs.is_empty() && !a.bandwidth {
        specs.push(InputSpec::Shape(DEFAULT_SHAPE.to_string()));
    }
    let backends = match kind {
        BackendKind::Auto => vec![BackendKind::Gpu, BackendKind::Cpu],
        one => vec![one],
    };
    let mode = if a.in_process {
        Mode::InProcess
    } else {
        Mode::Children(std::env::current_exe().context("locating the hdma executable")?)
    };
    let report = bench(
        &specs,
        &backends,
        &cfg,
        &mode,
        a.bandwidth.then_some(a.bandwidth_mib),
        &mut progress,
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report::render(&report));
    }
    // Exit 1 when an input could not be measured on any backend.
    Ok(if report.inputs.iter().any(|i| i.results.is_empty()) {
        1
    } else {
        0
    })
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

/// Benchmarks every input on every backend (see the module docs).
pub fn bench(
    inputs: &[InputSpec],
    backends: &[BackendKind],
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
                    Ok(g) => InputInfo::of(input, &g),
                    Err(_) => InputInfo::unread(input),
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
