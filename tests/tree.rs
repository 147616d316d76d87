//! The hierarchy on generated shapes: every tree satisfies G1–G3 as checked by `verify`.
use hdma::backend::CpuBackend;
use hdma::cpu::edt::Border;
use hdma::tree::{build, Algorithm, BuildOptions};
use hdma::verify::verify;
use hdma::volume::Grid;
use rand::{Rng, SeedableRng};

mod common;
use common::seed;

fn random_balls(dims: &[usize], n: usize, rng: &mut impl Rng) -> Grid {
    let d3 = hdma::volume::dims3(dims);
    let balls: Vec<([f64; 3], f64)> = (0..n)
        .map(|_| {
            let c = [
                rng.gen_range(0.0..d3[0] as f64),
                rng.gen_range(0.0..d3[1] as f64),
                rng.gen_range(0.0..d3[2] as f64),
            ];
            (
                c,
                rng.gen_range(1.0..(d3[0].min(d3[1]) as f64 / 3.0).max(1.5)),
            )
        })
        .collect();
    Grid::from_fn(dims, |p| {
        balls.iter().any(|(c, r)| {
            (0..dims.len())
                .map(|a| (p[a] as f64 - c[a]).powi(2))
                .sum::<f64>()
                < r * r
        })
    })
    .unwrap()
}

#[test]
fn trees_of_random_shapes_verify() {
    let seed = seed();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    for case in 0..12 {
        let dims: Vec<usize> = if case % 3 == 0 {
            vec![rng.gen_range(1..40), rng.gen_range(1..40)]
        } else {
            vec![
                rng.gen_range(1..24),
                rng.gen_range(1..24),
                rng.gen_range(1..24),
            ]
        };
        let g = random_balls(&dims, rng.gen_range(1..6), &mut rng);
        if g.count() == 0 {
            continue;
        }
        for algorithm in [Algorithm::Reversible, Algorithm::Extended] {
            for factor in [2, 3, 4] {
                for border in [Border::Background, Border::Ignore] {
                    if border == Border::Ignore && g.count() == g.len() {
                        continue;
                    }
                    let opts = BuildOptions {
                        algorithm,
                        factor,
                        border,
                        dag: false,
                        check_leaves: true,
                    };
                    let (tree, _) = build(&mut CpuBackend, &g, &opts, &mut |_| {})
                        .unwrap_or_else(|e| panic!("seed {seed} case {case} {opts:?}: {e}"));
                    let rep = verify(&tree, &g);
                    assert!(
                        rep.ok(),
                        "seed {seed} case {case} dims {dims:?} {opts:?}: {rep:?}"
                    );
                    assert_eq!(tree.levels.last().unwrap().error_percent, 0.0);
                    for (l, r) in tree.levels.iter().zip(&rep.levels) {
                        assert_eq!(l.extra_voxels, r.extra, "seed {seed} case {case} {opts:?}: builder and verify disagree on the error");
                    }
                }
            }
        }
    }
}
