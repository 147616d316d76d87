//! Peak device memory of whole builds on the GPU backend:
//! `cargo run --release --example device_memory -- FILE...` prints, per file and algorithm,
//! [`hdma::gpu::GpuBackend::peak_device_bytes`] in bytes and per voxel (the figure behind the
//! backend's `memory_need`, BENCHMARKS.md), and the build's submissions
//! ([`hdma::gpu::GpuBackend::submissions`]).
use hdma::tree::{build, Algorithm, BuildOptions};

fn main() {
    let mut gpu = hdma::gpu::GpuBackend::new().expect("gpu");
    for path in std::env::args().skip(1) {
        let img =
            hdma::io::read_image(std::path::Path::new(&path), &Default::default()).expect("read");
        let g = img.threshold(0).expect("threshold");
        for algorithm in [Algorithm::Tight, Algorithm::Reversible, Algorithm::Extended] {
            let opts = BuildOptions {
                algorithm,
                ..Default::default()
            };
            gpu.reset_peak();
            let before = gpu.device_bytes();
            let (s0, w0) = gpu.submissions();
            let (tree, _) = build(&mut gpu, &g, &opts, &mut |_| {}).expect("build");
            let peak = gpu.peak_device_bytes() - before;
            let (s1, w1) = gpu.submissions();
            println!(
                "{path} {:?} {algorithm:?}: peak {peak} device bytes = {:.2} B/voxel; {} levels, {} submissions, {} of them blocking read-backs",
                g.dims(),
                peak as f64 / g.len() as f64,
                tree.levels.len(),
                s1 - s0,
                w1 - w0
            );
        }
    }
}
