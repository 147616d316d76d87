//! One input on one backend: the measuring loop ([`bench_one`]), run in a child process of
//! this executable (`hdma bench --child JSON`, see [`run_child`]) or in this process.
use super::config::{ChildConfig, Config, InputSpec};
use super::machine::{peak_rss_bytes, reset_peak_rss, rss_bytes};
use super::measure::{direct_calls, instrumented_build, plain_build, Bench};
use super::report::{
    BackendRun, ChildOutput, InputInfo, LevelSummary, Memory, Samples, Stat, STAGES,
};
use crate::cli::backend::BackendKind;
use hdma::backend::CpuBackend;
use hdma::gpu::{GpuBackend, GpuContext};
use hdma::tree::{BuildStats, SphereTree};
use hdma::volume::Grid;
use hdma::{Error, Result};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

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

struct Setup {
    device_creation_s: Option<f64>,
    pipeline_compilation_s: Option<f64>,
    note: Option<String>,
}

/// What `measure` is told about the backend it measures.
struct Job {
    which: BackendKind,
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
    let mut device_peak: Option<u64> = None;
    let mut levels = Vec::new();
    let mut same = true;
    let n = grid.len();
    for run in 0..cfg.runs {
        // 1. Plain build.
        can_reset = can_reset && reset_peak_rss();
        let rb0 = b.read_back();
        b.reset_device_peak();
        let t = Instant::now();
        let (tree, st) = plain_build(b, plain_cpu, grid, &opts)?;
        let total = t.elapsed();
        if let Some(p) = b.device_peak() {
            device_peak = Some(device_peak.map_or(p, |q| q.max(p)));
        }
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

        // 2. Instrumented build; 3. direct calls on the finest level.
        let (itree, itotal) = instrumented_build(b, grid, &opts, &mut stages, &mut kernels)?;
        same = same && summary(&itree) == levels;
        drop(itree);
        instrumented.push(itotal.as_secs_f64());
        direct_calls(b, grid, cfg.border, &mut stages)?;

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
        read_back_field_bytes: (n.div_ceil(32) * 4) as u64,
        device_bytes_per_voxel: device_peak.map(|p| p as f64 / n.max(1) as f64),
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
    which: BackendKind,
    cfg: &Config,
    progress: &mut dyn FnMut(&str),
) -> Result<ChildOutput> {
    cfg.check()?;
    progress(&format!("{} [{}]: loading", input.name(), which.name()));
    let t = Instant::now();
    let grid = input.load(cfg.threshold)?;
    let load_s = t.elapsed().as_secs_f64();
    let info = InputInfo::of(input, &grid);
    let job = |plain_cpu, setup| Job {
        which,
        plain_cpu,
        setup,
        load_s,
    };
    let run = match which {
        BackendKind::Auto => {
            return Err(Error::Invalid(
                "bench: one backend per measure (gpu or cpu)".into(),
            ))
        }
        BackendKind::Cpu => {
            let setup = Setup {
                device_creation_s: None,
                pipeline_compilation_s: None,
                note: None,
            };
            let mut b = CpuBackend;
            measure(&mut b, job(true, setup), &info, &grid, cfg, progress)?
        }
        BackendKind::Gpu => {
            progress(&format!("{} [gpu]: creating the device", info.name));
            let t = Instant::now();
            let ctx = GpuContext::new()?;
            let with_kernels = t.elapsed().as_secs_f64();
            // GpuContext::new compiles every kernel; compile them once more on the same device
            // to split the two costs.
            let t = Instant::now();
            ctx.compile_kernels_again()?;
            let compile = t.elapsed().as_secs_f64();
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
            measure(&mut b, job(false, setup), &info, &grid, cfg, progress)?
        }
    };
    Ok(ChildOutput { input: info, run })
}

/// Measures `input` on `which` in a child process of `exe` (`hdma bench --child JSON`, the
/// [`ChildConfig`] as JSON); its report is the JSON line it prints.
pub fn run_child(
    exe: &Path,
    input: &InputSpec,
    which: BackendKind,
    cfg: &Config,
) -> std::result::Result<ChildOutput, String> {
    let config = ChildConfig {
        input: input.clone(),
        backend: which,
        config: cfg.clone(),
    };
    let json = serde_json::to_string(&config).map_err(|e| format!("the child's config: {e}"))?;
    let mut cmd = std::process::Command::new(exe);
    cmd.args(["bench", "--child", &json])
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

/// What `hdma bench --child JSON` does: measures the [`ChildConfig`] and prints its
/// [`ChildOutput`] as one JSON line.
pub fn child_main(json: &str, progress: &mut dyn FnMut(&str)) -> anyhow::Result<i32> {
    use anyhow::Context;
    let c: ChildConfig = serde_json::from_str(json).context("bench --child: reading the config")?;
    let out = bench_one(&c.input, c.backend, &c.config, progress).context(c.input.name())?;
    println!("{}", serde_json::to_string(&out)?);
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::super::machine::{machine, now_utc};
    use super::super::report::{find, render, InputReport, Report};
    use super::*;

    #[test]
    fn cpu_bench_on_a_small_shape() {
        let cfg = Config {
            runs: 2,
            warmup: 0,
            ..Default::default()
        };
        let out = bench_one(
            &InputSpec::Shape("ball:16".into()),
            BackendKind::Cpu,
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
