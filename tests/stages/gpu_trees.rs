//! The GPU backend builds exactly the trees of the CPU twin: both algorithms, both border
//! modes, factors 2 and 3, on the DGtal samples, some VolGallery volumes and random shapes.
use hdma::backend::CpuBackend;
use hdma::gpu::GpuBackend;
use hdma::io::{read_grid, ReadOptions};
use hdma::medial::Border;
use hdma::tree::{build, Algorithm, BuildOptions};
use hdma::volume::Grid;
use std::path::Path;

use crate::common;
use common::gpu_or_skip;

fn same_trees(
    gpu: &mut GpuBackend,
    grid: &Grid,
    name: &str,
    configs: &[(Algorithm, usize, Border)],
) {
    for &(algorithm, factor, border) in configs {
        if border == Border::Ignore && grid.count() == grid.len() {
            continue;
        }
        let opts = BuildOptions {
            algorithm,
            factor,
            border,
            dag: false,
            check_leaves: false,
            ..Default::default()
        };
        let cpu = build(&mut CpuBackend, grid, &opts, &mut |_| {});
        let gpu = build(gpu, grid, &opts, &mut |_| {});
        match (cpu, gpu) {
            (Ok((c, _)), Ok((g, _))) => assert!(
                c == g,
                "{name} {opts:?}: GPU tree differs from the CPU tree"
            ),
            (Err(c), Err(g)) => assert_eq!(c.to_string(), g.to_string(), "{name} {opts:?}"),
            (c, g) => panic!("{name} {opts:?}: cpu {:?} gpu {:?}", c.err(), g.err()),
        }
    }
}

fn all_configs() -> Vec<(Algorithm, usize, Border)> {
    let mut v = Vec::new();
    for a in [Algorithm::Reversible, Algorithm::Extended] {
        for f in [2, 3] {
            for b in [Border::Background, Border::Ignore] {
                v.push((a, f, b));
            }
        }
    }
    v
}

#[test]
fn dgtal_samples() {
    let Some(mut g) = gpu_or_skip() else { return };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/dgtal");
    for name in [
        "Al.100.vol",
        "cat10.vol",
        "bunny-32.vol",
        "bunny-64.vol",
        "bunny-128.vol",
        "lobsterCroped.vol",
        "synthetic_ball16_r7.vol",
        "test.longvol",
        "cat10.pgm3d",
        "ascii_ball.pgm3d",
    ] {
        let grid = read_grid(&dir.join(name), &ReadOptions::default(), 0).unwrap();
        same_trees(&mut g, &grid, name, &all_configs());
    }
    let grid = read_grid(&dir.join("lobster.vol"), &ReadOptions::default(), 0).unwrap();
    same_trees(
        &mut g,
        &grid,
        "lobster.vol",
        &[
            (Algorithm::Extended, 2, Border::Background),
            (Algorithm::Reversible, 3, Border::Ignore),
        ],
    );
}

#[test]
fn volgallery_samples() {
    let Some(mut g) = gpu_or_skip() else { return };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/volgallery");
    for name in [
        "bunny-64.vol",
        "fandisk-64.vol",
        "hairball-64.vol",
        "filigree-64.vol",
        "cubesphere-64.vol",
        "Torus_Knot-64.vol",
        "fertility-64.vol",
        "buddha-64.vol",
        "hollow-64.vol",
        "horse-64.vol",
        "lucy-64.vol",
        "spot-64.vol",
    ] {
        let grid = read_grid(&dir.join(name), &ReadOptions::default(), 0).unwrap();
        same_trees(&mut g, &grid, name, &all_configs());
    }
    for name in ["dragon-128.vol", "cubesphere-128.vol"] {
        let grid = read_grid(&dir.join(name), &ReadOptions::default(), 0).unwrap();
        same_trees(
            &mut g,
            &grid,
            name,
            &[
                (Algorithm::Extended, 2, Border::Background),
                (Algorithm::Reversible, 3, Border::Ignore),
            ],
        );
    }
}

#[test]
fn random_and_odd_shapes() {
    let Some(mut g) = gpu_or_skip() else { return };
    let seed = common::seed();
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut shapes: Vec<(String, Grid)> = vec![
        (
            "1x1x1".into(),
            Grid::from_data(&[1, 1, 1], vec![1]).unwrap(),
        ),
        (
            "1x9x1".into(),
            Grid::from_data(&[1, 9, 1], vec![1; 9]).unwrap(),
        ),
        (
            "full 7x13x5".into(),
            Grid::from_data(&[7, 13, 5], vec![1; 455]).unwrap(),
        ),
        ("disk".into(), hdma::shapes::parse_shape("disk:37").unwrap()),
        (
            "ring".into(),
            hdma::shapes::parse_shape("ring:41x29").unwrap(),
        ),
        (
            "torus".into(),
            hdma::shapes::parse_shape("torus:31").unwrap(),
        ),
    ];
    for i in 0..6 {
        let dims: Vec<usize> = if i % 2 == 0 {
            vec![rng.gen_range(1..50), rng.gen_range(1..50)]
        } else {
            vec![
                rng.gen_range(1..23),
                rng.gen_range(1..23),
                rng.gen_range(1..23),
            ]
        };
        let p = rng.gen_range(0.4..0.95);
        let n: usize = dims.iter().product();
        let data = (0..n).map(|_| rng.gen_bool(p) as u8).collect();
        shapes.push((
            format!("seed {seed} random {dims:?}"),
            Grid::from_data(&dims, data).unwrap(),
        ));
    }
    for (name, grid) in &shapes {
        if grid.count() == 0 {
            continue;
        }
        same_trees(&mut g, grid, name, &all_configs());
    }
}

/// The tight trees (and a paper tree) with the levels counted on the device
/// (`union_count.wgsl`, off by default): the same trees as the CPU backend's, whose counts run
/// on the host.
#[test]
fn tight_trees_with_device_counts() {
    let Some(mut g) = gpu_or_skip() else { return };
    g.set_device_counts(true);
    let seed = common::seed();
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let bunny =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/volgallery/bunny-64.vol");
    let mut shapes: Vec<(String, Grid)> = vec![
        ("disk".into(), hdma::shapes::parse_shape("disk:37").unwrap()),
        (
            "torus".into(),
            hdma::shapes::parse_shape("torus:31").unwrap(),
        ),
        (
            "balls".into(),
            hdma::shapes::parse_shape("balls:40").unwrap(),
        ),
    ];
    if let Ok(grid) = read_grid(&bunny, &ReadOptions::default(), 0) {
        shapes.push(("bunny-64".into(), grid));
    }
    let dims = [
        rng.gen_range(5..23),
        rng.gen_range(5..23),
        rng.gen_range(5..23),
    ];
    let n: usize = dims.iter().product();
    let data = (0..n).map(|_| rng.gen_bool(0.7) as u8).collect();
    shapes.push((
        format!("seed {seed} random {dims:?}"),
        Grid::from_data(&dims, data).unwrap(),
    ));
    let tight = [
        BuildOptions::default(),
        BuildOptions {
            nested: true,
            ..Default::default()
        },
        BuildOptions {
            max_spheres: Some(20),
            ..Default::default()
        },
        BuildOptions {
            algorithm: Algorithm::Extended,
            ..Default::default()
        },
    ];
    for (name, grid) in &shapes {
        for opts in &tight {
            let (c, _) = build(&mut CpuBackend, grid, opts, &mut |_| {}).unwrap();
            let (t, _) = build(&mut g, grid, opts, &mut |_| {}).unwrap();
            assert!(
                c == t,
                "{name} {opts:?}: GPU tree differs from the CPU tree"
            );
        }
    }
}
