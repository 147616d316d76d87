//! `build` on every DGtal sample volume gives trees that `verify` accepts, for both
//! algorithms and factors 2 and 3; and the Sphere-DAG equals its definition.
use crate::common::brute::power_labels_brute;
use hdma::backend::CpuBackend;
use hdma::cpu::edt::edt;
use hdma::cpu::or_reduce::or_reduce;
use hdma::io::{read_grid, ReadOptions};
use hdma::medial::Border;
use hdma::tree::{build, Algorithm, BuildOptions};
use hdma::verify::verify;
use std::collections::BTreeSet;
use std::path::Path;

fn dgtal() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/dgtal")
}

#[test]
fn every_dgtal_volume_builds_verified_trees() {
    let mut names: Vec<_> = std::fs::read_dir(dgtal())
        .expect("../shared/data/dgtal")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "vol"))
        .collect();
    names.sort();
    assert!(
        names.len() >= 8,
        "expected the DGtal samples, found {names:?}"
    );
    for path in names {
        let grid = read_grid(&path, &ReadOptions::default(), 0).unwrap();
        for algorithm in [Algorithm::Reversible, Algorithm::Extended] {
            for factor in [2, 3] {
                let opts = BuildOptions {
                    algorithm,
                    factor,
                    border: Border::Background,
                    dag: false,
                    check_leaves: false,
                    ..Default::default()
                };
                let (tree, _) = build(&mut CpuBackend, &grid, &opts, &mut |_| {})
                    .unwrap_or_else(|e| panic!("{}: {opts:?}: {e}", path.display()));
                let rep = verify(&tree, &grid);
                assert!(rep.ok(), "{}: {opts:?}: {rep:?}", path.display());
                assert_eq!(
                    tree.levels[0].spheres.len(),
                    1,
                    "{}: one root",
                    path.display()
                );
                // Error grows towards the root, never below the exact leaves.
                assert_eq!(tree.levels.last().unwrap().error_percent, 0.0);
            }
        }
    }
}

#[test]
fn sphere_dag_matches_its_definition() {
    let grid = hdma::shapes::parse_shape("balls:20").unwrap();
    let opts = BuildOptions {
        algorithm: Algorithm::Reversible,
        factor: 2,
        border: Border::Background,
        dag: true,
        check_leaves: false,
        ..Default::default()
    };
    let (tree, _) = build(&mut CpuBackend, &grid, &opts, &mut |_| {}).unwrap();
    // Finest level pair, from brute-force labels.
    let f1 = or_reduce(&grid, 2).unwrap();
    let dt0 = edt(&grid, Border::Background).unwrap();
    let dt1 = edt(&f1, Border::Background).unwrap();
    let (_, l0) = power_labels_brute(grid.dims3(), &dt0);
    let (_, l1) = power_labels_brute(f1.dims3(), &dt1);
    let leaves = tree.levels.last().unwrap();
    let parents = &tree.levels[tree.levels.len() - 2];
    let find = |spheres: &[hdma::tree::Sphere], dims: [usize; 3], idx: u32| {
        let c = hdma::volume::coords(dims, idx as usize);
        spheres
            .iter()
            .position(|s| s.grid == [c[0] as u32, c[1] as u32, c[2] as u32])
            .expect("label is a sphere") as u32
    };
    let mut want: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); leaves.spheres.len()];
    for v in 0..grid.len() {
        if !grid.get(v) {
            continue;
        }
        let c = grid.coords(v);
        let pv = f1.index([c[0] / 2, c[1] / 2, c[2] / 2]);
        let s = find(&leaves.spheres, grid.dims3(), l0[v]);
        let t = find(&parents.spheres, f1.dims3(), l1[pv]);
        want[s as usize].insert(t);
    }
    let mut edges = 0;
    for (s, w) in leaves.spheres.iter().zip(&want) {
        let got: BTreeSet<u32> = s
            .dag_parents
            .clone()
            .expect("dag recorded")
            .into_iter()
            .collect();
        assert_eq!(&got, w);
        edges += got.len();
    }
    assert!(edges >= leaves.spheres.len());
}
