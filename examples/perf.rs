//! Performance probe (not a benchmark): `cargo run --release --example perf -- FILE [gpu|cpu|both] [reps]`.
//! Prints the build's stage times, the GPU per-kernel times (profiled run), and the peak RSS.
use hdma::backend::{Backend, CpuBackend};
use hdma::tree::{build, BuildOptions};
use std::collections::BTreeMap;

fn rss_peak_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

fn run<B: Backend>(b: &mut B, g: &hdma::volume::Grid, what: &str) {
    let t = std::time::Instant::now();
    let (tree, st) = build(b, g, &BuildOptions::default(), &mut |_| {}).expect("build");
    println!(
        "{what}: total {:.3} s (wall {:.3}) medial {:.3} or {:.3} link {:.3} ext {:.3} err {:.3}; levels {} errs {:?}",
        st.total.as_secs_f64(),
        t.elapsed().as_secs_f64(),
        st.medial_axis.as_secs_f64(),
        st.or_reduce.as_secs_f64(),
        st.linking.as_secs_f64(),
        st.extension.as_secs_f64(),
        st.error.as_secs_f64(),
        tree.levels.len(),
        tree.levels.iter().map(|l| l.extra_voxels).collect::<Vec<_>>()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = &args[1];
    let mode = args.get(2).map(String::as_str).unwrap_or("both");
    let reps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let img = hdma::io::read_image(std::path::Path::new(path), &Default::default()).expect("read");
    let g = img.threshold(0).expect("threshold");
    println!(
        "{path}: {:?}, {} inside; rss after load {} KiB",
        g.dims(),
        g.count(),
        rss_peak_kib()
    );
    if mode == "medial" || mode == "medialcpu" || mode == "medialgpu" {
        medial(&g, reps, mode != "medialcpu", mode != "medialgpu");
        return;
    }
    if mode == "cpu" || mode == "both" {
        for _ in 0..reps {
            run(&mut CpuBackend, &g, "cpu");
        }
        println!("cpu peak rss {} KiB", rss_peak_kib());
    }
    if mode == "gpu" || mode == "both" || mode == "gpuprof" {
        let mut gpu = hdma::gpu::GpuBackend::new().expect("gpu");
        for _ in 0..reps {
            run(&mut gpu, &g, "gpu");
        }
        println!("gpu peak rss {} KiB", rss_peak_kib());
        if mode == "gpuprof" {
            gpu.set_profiling(true);
            run(&mut gpu, &g, "gpu profiled");
            let mut agg: BTreeMap<(usize, String), (f64, usize)> = BTreeMap::new();
            let mut order = Vec::new();
            for s in gpu.take_timings() {
                let n: usize = s.dims.iter().product();
                let key = (usize::MAX - n, s.stage.to_string());
                if !agg.contains_key(&key) {
                    order.push(key.clone());
                }
                let e = agg.entry(key).or_insert((0.0, 0));
                e.0 += s.time.as_secs_f64() * 1e3;
                e.1 += 1;
            }
            let mut tot = 0.0;
            for ((n, st), (ms, c)) in &agg {
                tot += ms;
                println!(
                    "  {:>10} {:<14} {:>9.1} ms ({} calls)",
                    usize::MAX - n,
                    st,
                    ms,
                    c
                );
            }
            println!("  profiled sum {tot:.1} ms");
        }
    }
}

/// User + system CPU seconds of this process (all threads), from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = s
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Per-pass times of the medial axis (EDT x, y, z; power x, y, z with the RDMA marks), CPU
/// twin and GPU (profiled), medians of `reps` runs.
fn medial(g: &hdma::volume::Grid, reps: usize, with_gpu: bool, with_cpu: bool) {
    use hdma::cpu::edt::{edt_first, edt_pass};
    use hdma::cpu::power::power_pass_marking;
    use hdma::medial::Border;
    use std::sync::atomic::AtomicU32;
    use std::time::Instant;
    let d = g.dims3();
    let n = g.len();
    let mut cpu: Vec<Vec<f64>> = vec![Vec::new(); 7];
    let mut dt_ref = Vec::new();
    for _ in 0..if with_cpu { reps } else { 0 } {
        let mut a = vec![0i32; n];
        let mut b = vec![0i32; n];
        let t = Instant::now();
        edt_first(d, Border::Background, g.data(), &mut a);
        cpu[0].push(t.elapsed().as_secs_f64() * 1e3);
        for axis in 1..3 {
            let t = Instant::now();
            edt_pass(d, axis, Border::Background, &a, &mut b);
            cpu[axis].push(t.elapsed().as_secs_f64() * 1e3);
            std::mem::swap(&mut a, &mut b);
        }
        let marks: Vec<AtomicU32> = (0..(n >> 5) + 1).map(|_| AtomicU32::new(0)).collect();
        let (mut va, mut la) = (b, vec![0u32; n]);
        let (mut vb, mut lb) = (vec![0i32; n], vec![0u32; n]);
        let t = Instant::now();
        power_pass_marking(d, 0, true, &a, &[], &[], &mut va, &mut la, None);
        cpu[3].push(t.elapsed().as_secs_f64() * 1e3);
        for axis in 1..3 {
            let m = (axis == 2).then_some(&marks[..]);
            let t = Instant::now();
            power_pass_marking(d, axis, false, &a, &va, &la, &mut vb, &mut lb, m);
            cpu[3 + axis].push(t.elapsed().as_secs_f64() * 1e3);
            std::mem::swap(&mut va, &mut vb);
            std::mem::swap(&mut la, &mut lb);
        }
        let t = Instant::now();
        let (_, _, r) = hdma::cpu::power::power_labels_rdma(d, 3, &a);
        cpu[6].push(t.elapsed().as_secs_f64() * 1e3);
        println!("cpu rdma balls {}", r.len());
        dt_ref = a;
    }
    let names = [
        "edt_x",
        "edt_y",
        "edt_z",
        "pow_x",
        "pow_y",
        "pow_z(+mark)",
        "power_labels_rdma",
    ];
    for (nm, v) in names.iter().zip(&cpu).filter(|(_, v)| !v.is_empty()) {
        println!(
            "  cpu {nm:<18} {:>8.1} ms (median of {})",
            median(v.clone()),
            v.len()
        );
    }
    if !with_gpu {
        return;
    }
    let mut gpu = hdma::gpu::GpuBackend::new().expect("gpu");
    let f = gpu.upload(g).expect("upload");
    gpu.set_profiling(true);
    let cpu0 = cpu_seconds();
    let mut gt: Vec<Vec<f64>> = vec![Vec::new(); 7];
    for _ in 0..reps {
        let (_, balls) = gpu.medial_axis(&f, Border::Background).expect("medial");
        println!("gpu rdma balls {}", balls.len());
        for (i, s) in gpu.take_timings().iter().enumerate().take(7) {
            gt[i].push(s.time.as_secs_f64() * 1e3);
        }
    }
    let gn = [
        "edt_first",
        "edt_pass_y",
        "edt_pass_z",
        "power_x",
        "power_y",
        "power_z(+mark)",
        "rdma",
    ];
    for (nm, v) in gn.iter().zip(&gt) {
        if !v.is_empty() {
            println!(
                "  gpu {nm:<18} {:>8.1} ms (median of {})",
                median(v.clone()),
                v.len()
            );
        }
    }
    println!(
        "  gpu process cpu time {:.3} s per medial axis (user + sys, all threads)",
        (cpu_seconds() - cpu0) / reps as f64
    );
    let dt = gpu.edt(&f, Border::Background).expect("edt");
    if with_cpu {
        println!("gpu dt == cpu dt: {}", dt == dt_ref);
    }
}
