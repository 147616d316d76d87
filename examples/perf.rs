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
