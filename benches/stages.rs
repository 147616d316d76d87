//! Stage benchmarks (divan) on generated balls of several sizes, on the CPU and GPU backends:
//! `cargo bench --bench stages` (all), `cargo bench --bench stages -- gpu` (a filter).
//!
//! Every stage is one [`Backend`] call on the finest level: `upload`, `edt`, `medial_axis`
//! (EDT + power labeling + RDMA), `or_reduce`, `union_of_balls` (the reconstruction of the
//! RDMA), `hamming` (the error of the leaf level) and the whole extended `build`. GPU calls
//! that only submit (`or_reduce`, `union_of_balls`) run with profiling on, so each is waited
//! for. Without a Vulkan adapter the GPU benchmarks print one line and measure nothing.
//! For timings of real volumes, peak memory and peers, use `hdma bench` and `benches/peers.sh`.
use divan::Bencher;
use hdma::backend::{Backend, CpuBackend};
use hdma::gpu::GpuBackend;
use hdma::medial::Border;
use hdma::medial::Scale;
use hdma::medial::Site;
use hdma::tree::{build, BuildOptions};
use hdma::volume::Grid;
use std::sync::{Mutex, MutexGuard, OnceLock};

/// Cube extents of the `ball:N` shapes.
const SIZES: &[usize] = &[32, 64, 128];

fn main() {
    divan::main();
}

fn ball(n: usize) -> Grid {
    hdma::shapes::parse_shape(&format!("ball:{n}")).expect("built-in shape")
}

/// The RDMA of `g` as reconstruction sites (`weight = r²`) and as leaf-level error sites
/// (`weight = 4 r²`, doubled coordinates).
fn sites(g: &Grid) -> (Vec<Site>, Vec<Site>) {
    let mut cpu = CpuBackend;
    let (_, balls) = cpu.medial_axis(g, Border::Background).expect("medial axis");
    let unit = balls
        .iter()
        .map(|b| Site {
            index: b.index,
            weight: b.r2,
        })
        .collect();
    let doubled = balls
        .iter()
        .map(|b| Site {
            index: b.index,
            weight: 4 * b.r2,
        })
        .collect();
    (unit, doubled)
}

/// Scale of the leaf level in the error pass (tree.rs: qs = 2, ps = 2s, po = s − 1 at s = 1).
const LEAF: Scale = Scale {
    qs: 2,
    ps: 2,
    po: 0,
};

static GPU: OnceLock<Option<Mutex<GpuBackend>>> = OnceLock::new();

/// The Vulkan loader complains when a headless session has no runtime dir (as in main.rs).
fn quiet_vulkan_loader() {
    let ok = std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
    if !ok {
        let dir = std::env::temp_dir().join("hdma-bench-runtime");
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

/// The shared GPU backend, or `None` (reported once) without an adapter.
fn gpu() -> Option<MutexGuard<'static, GpuBackend>> {
    GPU.get_or_init(|| {
        quiet_vulkan_loader();
        match GpuBackend::new() {
            Ok(g) => Some(Mutex::new(g)),
            Err(e) => {
                eprintln!("stages: no GPU ({e}); the gpu benchmarks measure nothing");
                None
            }
        }
    })
    .as_ref()
    .map(|m| m.lock().unwrap_or_else(|p| p.into_inner()))
}

/// Generic bodies, one per stage.
mod body {
    use super::*;

    pub fn upload<B: Backend>(b: Bencher, be: &mut B, n: usize) {
        let g = ball(n);
        b.bench_local(|| be.upload(&g).expect("upload"));
    }

    pub fn edt<B: Backend>(b: Bencher, be: &mut B, n: usize) {
        let f = be.upload(&ball(n)).expect("upload");
        b.bench_local(|| be.edt(&f, Border::Background).expect("edt"));
    }

    pub fn medial_axis<B: Backend>(b: Bencher, be: &mut B, n: usize) {
        let f = be.upload(&ball(n)).expect("upload");
        b.bench_local(|| be.medial_axis(&f, Border::Background).expect("medial axis"));
    }

    pub fn or_reduce<B: Backend>(b: Bencher, be: &mut B, n: usize, after: &mut dyn FnMut(&mut B)) {
        let f = be.upload(&ball(n)).expect("upload");
        b.bench_local(|| {
            let r = be.or_reduce(&f, 2).expect("or_reduce");
            after(be);
            r
        });
    }

    pub fn union_of_balls<B: Backend>(
        b: Bencher,
        be: &mut B,
        n: usize,
        after: &mut dyn FnMut(&mut B),
    ) {
        let g = ball(n);
        let (unit, _) = sites(&g);
        b.bench_local(|| {
            let r = be.union_of_balls(g.dims(), &unit).expect("union of balls");
            after(be);
            r
        });
    }

    pub fn hamming<B: Backend>(b: Bencher, be: &mut B, n: usize) {
        let g = ball(n);
        let (_, doubled) = sites(&g);
        let f = be.upload(&g).expect("upload");
        b.bench_local(|| be.hamming(&f, g.dims(), LEAF, &doubled).expect("hamming"));
    }

    pub fn build<B: Backend>(b: Bencher, be: &mut B, n: usize) {
        let g = ball(n);
        let opts = BuildOptions::default();
        b.bench_local(|| super::build(be, &g, &opts, &mut |_| {}).expect("build"));
    }
}

mod cpu {
    use super::*;

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn upload(b: Bencher, n: usize) {
        body::upload(b, &mut CpuBackend, n);
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn edt(b: Bencher, n: usize) {
        body::edt(b, &mut CpuBackend, n);
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn medial_axis(b: Bencher, n: usize) {
        body::medial_axis(b, &mut CpuBackend, n);
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn or_reduce(b: Bencher, n: usize) {
        body::or_reduce(b, &mut CpuBackend, n, &mut |_| {});
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn union_of_balls(b: Bencher, n: usize) {
        body::union_of_balls(b, &mut CpuBackend, n, &mut |_| {});
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn hamming(b: Bencher, n: usize) {
        body::hamming(b, &mut CpuBackend, n);
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn build(b: Bencher, n: usize) {
        body::build(b, &mut CpuBackend, n);
    }
}

mod gpu {
    use super::*;

    /// Runs `f` on the shared GPU backend with profiling set as asked (off again after).
    fn with_gpu(profiling: bool, f: impl FnOnce(&mut GpuBackend)) {
        if let Some(mut g) = gpu() {
            g.set_profiling(profiling);
            f(&mut g);
            g.set_profiling(false);
            g.take_timings();
        }
    }

    /// Drops the per-stage records profiling keeps (they would grow with every sample).
    fn forget(g: &mut GpuBackend) {
        g.take_timings();
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn upload(b: Bencher, n: usize) {
        with_gpu(false, |g| body::upload(b, g, n));
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn edt(b: Bencher, n: usize) {
        with_gpu(false, |g| body::edt(b, g, n));
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn medial_axis(b: Bencher, n: usize) {
        with_gpu(false, |g| body::medial_axis(b, g, n));
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn or_reduce(b: Bencher, n: usize) {
        with_gpu(true, |g| body::or_reduce(b, g, n, &mut forget));
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn union_of_balls(b: Bencher, n: usize) {
        with_gpu(true, |g| body::union_of_balls(b, g, n, &mut forget));
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn hamming(b: Bencher, n: usize) {
        with_gpu(false, |g| body::hamming(b, g, n));
    }

    #[divan::bench(args = SIZES, sample_count = 10, sample_size = 1)]
    fn build(b: Bencher, n: usize) {
        with_gpu(false, |g| body::build(b, g, n));
    }
}
