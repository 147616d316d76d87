//! Large volumes (run with `cargo test --test large -- --ignored`; minutes on lavapipe, ~8 GB):
//! bunny-512 needs several storage bindings per buffer on lavapipe; the GPU tree must equal the
//! CPU tree: the paper's extended tree (every kernel at scale) and a tight tree of 8 spheres
//! (the leaves' medial axis and labels from the GPU, the fit on the host).
use hdma::backend::CpuBackend;
use hdma::gpu::GpuBackend;
use hdma::io::{read_grid, ReadOptions};
use hdma::tree::{build, BuildOptions};
use std::path::Path;
use std::time::Instant;

#[test]
#[ignore]
fn bunny_512_tree_gpu_equals_cpu() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/volgallery/bunny-512.vol");
    let grid = read_grid(&path, &ReadOptions::default(), 0).unwrap();
    for opts in [
        BuildOptions {
            algorithm: hdma::tree::Algorithm::Extended,
            ..Default::default()
        },
        BuildOptions {
            // The backend gives the leaves' medial axis and labels; the fit on the host is the
            // same code on both, so its coarsest levels suffice.
            max_spheres: Some(8),
            ..Default::default()
        },
    ] {
        same_tree(&grid, &opts);
    }
}

fn same_tree(grid: &hdma::volume::Grid, opts: &BuildOptions) {
    let t = Instant::now();
    let mut gpu = GpuBackend::new().unwrap();
    let (g, gs) = build(&mut gpu, grid, opts, &mut |l| eprintln!("gpu: {l}")).unwrap();
    eprintln!("gpu build {:.1} s {gs:?}", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let (c, cs) = build(&mut CpuBackend, grid, opts, &mut |l| eprintln!("cpu: {l}")).unwrap();
    eprintln!("cpu build {:.1} s {cs:?}", t.elapsed().as_secs_f64());
    assert!(g == c, "GPU and CPU trees of bunny-512 differ");
    let rep = hdma::verify::verify(&g, grid);
    assert!(rep.ok(), "{rep:?}");
    eprintln!(
        "levels {} leaves {}",
        g.levels.len(),
        g.levels.last().unwrap().spheres.len()
    );
}
