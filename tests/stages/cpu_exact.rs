//! Exactness of the CPU reference stages (`hdma::cpu`).
//!
//! Part 1 (gold): DGtal's own outputs in `/work/shared/data/dgtal/gold/` (border `ignore`):
//! squared EDT byte for byte, RDMA as a set of balls, and the small 2-D cases of `gold2d.txt`.
//!
//! Part 2 (brute force): fresh random shapes every run, compared with independent brute-force
//! evaluations. The seed comes from the system time, or from `HDMA_SEED` to replay a failure;
//! every assertion message carries it (`HDMA_SEED=<seed>`) and the case number.
use std::collections::BTreeSet;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::common::brute::{edt_brute, power_labels_brute, reverse_edt_brute};
use hdma::cpu::edt::edt;

use hdma::cpu::envelope::{INF, NONE};
use hdma::cpu::or_reduce::{or_reduce, reduced_dims};
use hdma::cpu::power::power_labels;
use hdma::cpu::rdma::rdma;
use hdma::cpu::reverse::{hamming, reverse_edt, reverse_values};
use hdma::medial::Ball;
use hdma::medial::Border;
use hdma::medial::Scale;
use hdma::medial::Site;
use hdma::volume::{coords, dims3, Grid};
use hdma::Error;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

// ---------------------------------------------------------------------------------------------
// Seeds and reporting
// ---------------------------------------------------------------------------------------------

use crate::common;

/// The run's base seed (`HDMA_SEED` replays it).
fn base_seed() -> u64 {
    common::seed()
}

/// A generator for one test, derived from the base seed and the test's name.
fn rng_for(test: &str) -> (StdRng, String) {
    let seed = base_seed();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in test.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
    }
    (
        StdRng::seed_from_u64(seed ^ h),
        format!("HDMA_SEED={seed} test={test}"),
    )
}

/// The first few differing positions of two equally long sequences, for messages.
fn diffs<A: PartialEq + std::fmt::Debug, B: std::fmt::Debug>(
    dims: [usize; 3],
    a: &[A],
    b: &[B],
    eq: impl Fn(&A, &B) -> bool,
) -> String {
    let bad: Vec<usize> = (0..a.len()).filter(|&i| !eq(&a[i], &b[i])).collect();
    let mut s = format!("{} of {} differ", bad.len(), a.len());
    for &i in bad.iter().take(6) {
        s += &format!("; at {:?}: {:?} vs {:?}", coords(dims, i), a[i], b[i]);
    }
    s
}

// ---------------------------------------------------------------------------------------------
// Random shapes
// ---------------------------------------------------------------------------------------------

const PRIMES: [usize; 9] = [2, 3, 5, 7, 11, 13, 17, 19, 23];

/// Random extents with `d` axes (1 to 24 each, often primes or 1), at most `max_vox` voxels.
fn random_dims(rng: &mut StdRng, d: usize, max_vox: usize) -> Vec<usize> {
    let mut dims: Vec<usize> = (0..d)
        .map(|_| match rng.gen_range(0..10) {
            0 => 1,
            1..=3 => PRIMES[rng.gen_range(0..PRIMES.len())],
            _ => rng.gen_range(1..=24),
        })
        .collect();
    // Sometimes a 1 x N x 1 style line.
    if d >= 2 && rng.gen_bool(0.12) {
        let keep = rng.gen_range(0..d);
        for (a, n) in dims.iter_mut().enumerate() {
            if a != keep {
                *n = 1;
            }
        }
        dims[keep] = rng.gen_range(1..=24);
    }
    while dims.iter().product::<usize>() > max_vox {
        let a = (0..d).max_by_key(|&a| dims[a]).unwrap();
        dims[a] -= 1;
    }
    dims
}

/// A random object on `dims`, with a short description.
fn random_shape(rng: &mut StdRng, dims: &[usize]) -> (Grid, String) {
    let d3 = dims3(dims);
    let d = dims.len();
    let maxn = *dims.iter().max().unwrap() as i64;
    let kind = rng.gen_range(0..9);
    let rand_ball = |rng: &mut StdRng| {
        let c: Vec<i64> = (0..3)
            .map(|a| {
                if a < d {
                    rng.gen_range(-2..d3[a] as i64 + 2)
                } else {
                    0
                }
            })
            .collect();
        let r2 = rng.gen_range(1..=(maxn * maxn / 2).max(2));
        (c, r2)
    };
    let in_ball = |p: [usize; 3], c: &[i64], r2: i64| {
        (0..3).map(|a| (p[a] as i64 - c[a]).pow(2)).sum::<i64>() < r2
    };
    let (g, desc) = match kind {
        0 | 1 => {
            let k = rng.gen_range(1..=6);
            let balls: Vec<_> = (0..k).map(|_| rand_ball(rng)).collect();
            let g = Grid::from_fn(dims, |p| balls.iter().any(|(c, r2)| in_ball(p, c, *r2)));
            (g.unwrap(), format!("union of balls {balls:?}"))
        }
        2 => {
            let k = rng.gen_range(1..=4);
            let balls: Vec<_> = (0..k).map(|_| rand_ball(rng)).collect();
            let g = Grid::from_fn(dims, |p| !balls.iter().any(|(c, r2)| in_ball(p, c, *r2)));
            (g.unwrap(), format!("complement of balls {balls:?}"))
        }
        3 | 4 => {
            let p = rng.gen_range(0.3..0.9);
            let mut g = Grid::new(dims).unwrap();
            for i in 0..g.len() {
                g.set(i, rng.gen_bool(p));
            }
            (g, format!("noise density {p:.3}"))
        }
        5 => {
            // Thin shapes: 1-voxel lines along axes and diagonals, thin slabs.
            let mut g = Grid::new(dims).unwrap();
            let k = rng.gen_range(1..=5);
            let mut what = Vec::new();
            for _ in 0..k {
                let t = rng.gen_range(0..3);
                let fix: Vec<usize> = (0..3).map(|a| rng.gen_range(0..d3[a])).collect();
                let axis = rng.gen_range(0..d);
                let off = rng.gen_range(-(maxn as i64)..=maxn as i64);
                for i in 0..g.len() {
                    let p = g.coords(i);
                    let on = match t {
                        0 => (0..3).all(|a| a == axis || p[a] == fix[a]),
                        1 => p[axis] == fix[axis],
                        _ => {
                            let b = (axis + 1) % d.max(1);
                            p[axis] as i64 == p[b] as i64 + off
                                && (0..3).all(|a| a == axis || a == b || p[a] == fix[a])
                        }
                    };
                    if on {
                        g.set(i, true);
                    }
                }
                what.push((t, axis, fix, off));
            }
            (g, format!("thin shapes {what:?}"))
        }
        6 => {
            let k = rng.gen_range(1..=4);
            let boxes: Vec<(Vec<usize>, Vec<usize>)> = (0..k)
                .map(|_| {
                    let lo: Vec<usize> = (0..3).map(|a| rng.gen_range(0..d3[a])).collect();
                    let hi: Vec<usize> = (0..3).map(|a| rng.gen_range(lo[a]..d3[a]) + 1).collect();
                    (lo, hi)
                })
                .collect();
            let g = Grid::from_fn(dims, |p| {
                boxes
                    .iter()
                    .any(|(lo, hi)| (0..3).all(|a| lo[a] <= p[a] && p[a] < hi[a]))
            });
            (g.unwrap(), format!("boxes {boxes:?}"))
        }
        7 => {
            // Full grid with a few background voxels: long distances in ignore mode.
            let mut g = Grid::from_fn(dims, |_| true).unwrap();
            let k = rng.gen_range(0..=2);
            for _ in 0..k {
                let i = rng.gen_range(0..g.len());
                g.set(i, false);
            }
            (g, format!("full minus {k} random voxels"))
        }
        _ => {
            let full = rng.gen_bool(0.5);
            (
                Grid::from_fn(dims, |_| full).unwrap(),
                format!("constant {full}"),
            )
        }
    };
    (g, desc)
}

/// A random case: dimension 1 (rarely), 2 or 3.
fn random_case(rng: &mut StdRng, max_vox: usize) -> (Grid, String) {
    let d = match rng.gen_range(0..10) {
        0 => 1,
        1..=4 => 2,
        _ => 3,
    };
    let dims = random_dims(rng, d, max_vox);
    let (g, desc) = random_shape(rng, &dims);
    let desc = format!("dims {dims:?}, {desc}");
    (g, desc)
}

// ---------------------------------------------------------------------------------------------
// Independent brute-force references kept in this file
// ---------------------------------------------------------------------------------------------

fn sq_dist(a: [usize; 3], b: [usize; 3]) -> i64 {
    (0..3).map(|k| (a[k] as i64 - b[k] as i64).pow(2)).sum()
}

/// RDMA straight from its definition, given (brute) labels: sites c with some p such that
/// label(p) = c and σ_c(p) < 0.
fn rdma_from_labels(dt: &[i32], val: &[i64], lab: &[u32]) -> Vec<Ball> {
    let mut set = BTreeSet::new();
    for p in 0..lab.len() {
        if lab[p] != NONE && val[p] < 0 {
            set.insert(lab[p]);
        }
    }
    set.into_iter()
        .map(|c| Ball {
            index: c,
            r2: dt[c as usize],
        })
        .collect()
}

fn val64(v: i32) -> i64 {
    if v == INF {
        i64::MAX
    } else {
        v as i64
    }
}

// ---------------------------------------------------------------------------------------------
// Part 2: brute force
// ---------------------------------------------------------------------------------------------

/// One full check of EDT, power labels and RDMA on `g` in both border modes.
fn check_pipeline(g: &Grid, ctx: &str) {
    let d3 = g.dims3();
    for border in [Border::Background, Border::Ignore] {
        let ctx = format!("{ctx}, border {border:?}");
        let fast = edt(g, border);
        if border == Border::Ignore && g.count() == g.len() {
            assert!(
                matches!(fast, Err(Error::NoBackground)),
                "{ctx}: full grid in ignore mode must be Err(NoBackground), got {fast:?}"
            );
            continue;
        }
        let dt = fast.unwrap_or_else(|e| panic!("{ctx}: edt failed: {e}"));
        let dtb = edt_brute(g, border);
        assert!(
            dt.iter().zip(&dtb).all(|(&a, &b)| a as i64 == b),
            "{ctx}: edt != edt_brute: {}",
            diffs(d3, &dt, &dtb, |&a, &b| a as i64 == b)
        );
        // Background voxels have DT 0, object voxels DT >= 1.
        for i in 0..g.len() {
            assert_eq!(dt[i] == 0, !g.get(i), "{ctx}: DT sign at {:?}", g.coords(i));
        }

        let (val, lab) = power_labels(d3, g.d(), &dt);
        let (valb, labb) = power_labels_brute(d3, &dt);
        assert!(
            val.iter().zip(&valb).all(|(&a, &b)| val64(a) == b),
            "{ctx}: power values != brute: {}",
            diffs(d3, &val, &valb, |&a, &b| val64(a) == b)
        );
        assert!(
            lab == labb,
            "{ctx}: power labels != brute (tie: largest linear index): {}",
            diffs(d3, &lab, &labb, |a, b| a == b)
        );

        let balls = rdma(&dt, &val, &lab);
        let expect = rdma_from_labels(&dt, &valb, &labb);
        assert!(
            balls == expect,
            "{ctx}: rdma != definition on brute labels: got {} balls, expected {}; \
             extra {:?}, missing {:?}",
            balls.len(),
            expect.len(),
            balls
                .iter()
                .filter(|b| !expect.contains(b))
                .take(5)
                .collect::<Vec<_>>(),
            expect
                .iter()
                .filter(|b| !balls.contains(b))
                .take(5)
                .collect::<Vec<_>>()
        );
        assert!(
            balls.windows(2).all(|w| w[0].index < w[1].index),
            "{ctx}: rdma not in increasing index order"
        );
        for b in &balls {
            assert!(
                g.get(b.index as usize) && b.r2 == dt[b.index as usize] && b.r2 >= 1,
                "{ctx}: rdma ball {b:?} not an object voxel with its DT²"
            );
        }
        // Reconstruction: the union of the open RDMA balls is the input, exactly.
        let list: Vec<(u32, i64)> = balls.iter().map(|b| (b.index, b.r2 as i64)).collect();
        let rec = reverse_edt_brute(g.dims(), &list);
        assert!(
            rec.data() == g.data(),
            "{ctx}: union of RDMA balls != input: {}",
            diffs(d3, rec.data(), g.data(), |a, b| a == b)
        );
        let rec_fast = reverse_edt(g.dims(), &list).unwrap();
        assert!(
            rec_fast.data() == g.data(),
            "{ctx}: reverse_edt of RDMA balls != input: {}",
            diffs(d3, rec_fast.data(), g.data(), |a, b| a == b)
        );
    }
}

#[test]
fn pipeline_random_small() {
    let (mut rng, tag) = rng_for("pipeline_random_small");
    for case in 0..400 {
        let (g, desc) = random_case(&mut rng, 1500);
        check_pipeline(&g, &format!("{tag} case {case}: {desc}"));
    }
}

#[test]
fn pipeline_random_large() {
    let (mut rng, tag) = rng_for("pipeline_random_large");
    for case in 0..10 {
        let dims: Vec<usize> = (0..3).map(|_| rng.gen_range(16..=24)).collect();
        let (g, desc) = random_shape(&mut rng, &dims);
        check_pipeline(&g, &format!("{tag} case {case}: dims {dims:?}, {desc}"));
    }
    for case in 0..10 {
        let dims: Vec<usize> = (0..2).map(|_| rng.gen_range(40..=90)).collect();
        let (g, desc) = random_shape(&mut rng, &dims);
        check_pipeline(&g, &format!("{tag} 2-D case {case}: dims {dims:?}, {desc}"));
    }
}

#[test]
fn pipeline_fixed_edge_cases() {
    let (_, tag) = rng_for("pipeline_fixed_edge_cases");
    let mut cases: Vec<(Vec<usize>, Grid)> = Vec::new();
    for dims in [
        vec![1],
        vec![1, 1],
        vec![1, 1, 1],
        vec![1, 23, 1],
        vec![23, 1, 1],
        vec![1, 1, 23],
        vec![2, 2, 2],
        vec![7, 1],
        vec![1, 13],
        vec![3, 5, 7],
    ] {
        for fill in [true, false] {
            cases.push((dims.clone(), Grid::from_fn(&dims, |_| fill).unwrap()));
        }
        // Single object voxel in the middle, single background voxel at a corner.
        let mid = dims3(&dims).map(|n| n / 2);
        cases.push((dims.clone(), Grid::from_fn(&dims, |p| p == mid).unwrap()));
        cases.push((
            dims.clone(),
            Grid::from_fn(&dims, |p| p != [0, 0, 0]).unwrap(),
        ));
    }
    for (dims, g) in &cases {
        check_pipeline(
            g,
            &format!("{tag}: dims {dims:?}, {} of {} inside", g.count(), g.len()),
        );
    }
}

#[test]
fn ignore_on_full_grid_is_an_error() {
    for dims in [
        vec![1],
        vec![5],
        vec![1, 1],
        vec![4, 3],
        vec![1, 1, 1],
        vec![3, 1, 2],
        vec![6, 5, 4],
    ] {
        let g = Grid::from_fn(&dims, |_| true).unwrap();
        let r = edt(&g, Border::Ignore);
        assert!(
            matches!(r, Err(Error::NoBackground)),
            "dims {dims:?}: got {r:?}"
        );
        // Background mode is fine on the same grid: DT² = squared distance to the outside.
        let dt = edt(&g, Border::Background).unwrap();
        let b = edt_brute(&g, Border::Background);
        assert!(
            dt.iter().zip(&b).all(|(&x, &y)| x as i64 == y),
            "dims {dims:?}"
        );
    }
}

/// Random balls (random centres, r² 1..=60, shared centres) for the reverse EDT.
fn random_balls(rng: &mut StdRng, len: usize) -> Vec<(u32, i64)> {
    let k = rng.gen_range(0..=12);
    let mut balls: Vec<(u32, i64)> = Vec::new();
    for _ in 0..k {
        let c = if !balls.is_empty() && rng.gen_bool(0.3) {
            balls[rng.gen_range(0..balls.len())].0
        } else {
            rng.gen_range(0..len) as u32
        };
        balls.push((c, rng.gen_range(1..=60)));
    }
    balls
}

#[test]
fn reverse_edt_arbitrary_balls() {
    let (mut rng, tag) = rng_for("reverse_edt_arbitrary_balls");
    for case in 0..600 {
        let d = rng.gen_range(1..=3);
        let dims = random_dims(&mut rng, d, 4000);
        let d3 = dims3(&dims);
        let len: usize = dims.iter().product();
        let balls = random_balls(&mut rng, len);
        let ctx = format!("{tag} case {case}: dims {dims:?}, balls {balls:?}");
        let fast = reverse_edt(&dims, &balls).unwrap_or_else(|e| panic!("{ctx}: {e}"));
        let brute = reverse_edt_brute(&dims, &balls);
        assert!(
            fast.data() == brute.data(),
            "{ctx}: reverse_edt != brute: {}",
            diffs(d3, fast.data(), brute.data(), |a, b| a == b)
        );
        // Exact power values, not only their sign.
        let sites: Vec<Site> = balls
            .iter()
            .map(|&(index, r2)| Site {
                index,
                weight: r2 as i32,
            })
            .collect();
        let val = reverse_values(d3, d3, d, Scale::UNIT, &sites);
        let expect: Vec<i64> = (0..len)
            .map(|q| {
                let cq = coords(d3, q);
                balls
                    .iter()
                    .map(|&(c, r2)| sq_dist(cq, coords(d3, c as usize)) - r2)
                    .min()
                    .unwrap_or(i64::MAX)
            })
            .collect();
        assert!(
            val.iter().zip(&expect).all(|(&a, &b)| val64(a) == b),
            "{ctx}: reverse_values (unit scale) != brute min power: {}",
            diffs(d3, &val, &expect, |&a, &b| val64(a) == b)
        );
    }
}

#[test]
fn reverse_edt_rejects_bad_weights() {
    for w in [0i64, -3, (1 << 28) + 1] {
        assert!(
            reverse_edt(&[4, 4], &[(0, w)]).is_err(),
            "weight {w} accepted"
        );
    }
    assert!(reverse_edt(&[4, 4], &[(0, 1 << 28)]).is_ok());
}

#[test]
fn reverse_values_resampled() {
    let (mut rng, tag) = rng_for("reverse_values_resampled");
    for case in 0..500 {
        let s = 1 + case % 4;
        let d = rng.gen_range(1..=3);
        let dq = random_dims(&mut rng, d, 3000);
        let dsite: Vec<usize> = dq.iter().map(|&n| n.div_ceil(s)).collect();
        let (q3, s3) = (dims3(&dq), dims3(&dsite));
        let nsite: usize = dsite.iter().product();
        let nq: usize = dq.iter().product();
        let k = rng.gen_range(0..=10);
        let mut sites: Vec<Site> = Vec::new();
        let wmax = (4 * s * s * 30) as i32;
        for _ in 0..k {
            let index = if !sites.is_empty() && rng.gen_bool(0.3) {
                sites[rng.gen_range(0..sites.len())].index
            } else {
                rng.gen_range(0..nsite) as u32
            };
            sites.push(Site {
                index,
                weight: rng.gen_range(1..=wmax),
            });
        }
        let si = s as i64;
        let sc = Scale {
            qs: 2,
            ps: 2 * s as i32,
            po: s as i32 - 1,
        };
        let ctx = format!("{tag} case {case}: s {s}, query dims {dq:?}, sites {sites:?}");
        let val = reverse_values(s3, q3, d, sc, &sites);
        assert_eq!(val.len(), nq, "{ctx}: output length");
        let expect: Vec<i64> = (0..nq)
            .map(|q| {
                let cq = coords(q3, q);
                sites
                    .iter()
                    .map(|st| {
                        let c = coords(s3, st.index as usize);
                        (0..d)
                            .map(|a| (2 * cq[a] as i64 - (2 * si * c[a] as i64 + si - 1)).pow(2))
                            .sum::<i64>()
                            - st.weight as i64
                    })
                    .min()
                    .unwrap_or(i64::MAX)
            })
            .collect();
        assert!(
            val.iter().zip(&expect).all(|(&a, &b)| val64(a) == b),
            "{ctx}: resampled reverse values != brute: {}",
            diffs(q3, &val, &expect, |&a, &b| val64(a) == b)
        );
        // Hamming counts of that union against a random object.
        let p = rng.gen_range(0.0..1.0);
        let object: Vec<u8> = (0..nq).map(|_| rng.gen_bool(p) as u8).collect();
        let (mut extra, mut missed) = (0u64, 0u64);
        for q in 0..nq {
            let inside = expect[q] < 0;
            extra += (inside && object[q] == 0) as u64;
            missed += (!inside && object[q] != 0) as u64;
        }
        assert_eq!(hamming(&val, &object), (extra, missed), "{ctx}: hamming");
    }
}

#[test]
fn hamming_counts() {
    let (mut rng, tag) = rng_for("hamming_counts");
    for case in 0..200 {
        let n = rng.gen_range(0..3000);
        let val: Vec<i32> = (0..n)
            .map(|_| match rng.gen_range(0..5) {
                0 => INF,
                1 => 0,
                2 => -1,
                3 => rng.gen_range(i32::MIN..0),
                _ => rng.gen_range(1..i32::MAX),
            })
            .collect();
        let p = rng.gen_range(0.0..1.0);
        let object: Vec<u8> = (0..n)
            .map(|_| {
                if rng.gen_bool(p) {
                    rng.gen_range(1..=255)
                } else {
                    0
                }
            })
            .collect();
        let mut extra = 0;
        let mut missed = 0;
        for i in 0..n {
            if val[i] < 0 && object[i] == 0 {
                extra += 1;
            }
            if val[i] >= 0 && object[i] != 0 {
                missed += 1;
            }
        }
        assert_eq!(
            hamming(&val, &object),
            (extra, missed),
            "{tag} case {case}: n {n}, p {p}"
        );
    }
}

#[test]
fn or_reduce_matches_brute() {
    let (mut rng, tag) = rng_for("or_reduce_matches_brute");
    for case in 0..300 {
        let f = 2 + case % 3;
        let d = rng.gen_range(1..=3);
        let dims = random_dims(&mut rng, d, 6000);
        let p = [0.0, 0.01, 0.05, 0.2, 0.6][rng.gen_range(0..5)];
        let mut g = Grid::new(&dims).unwrap();
        for i in 0..g.len() {
            g.set(i, rng.gen_bool(p));
        }
        let ctx = format!("{tag} case {case}: factor {f}, dims {dims:?}, density {p}");
        let coarse = or_reduce(&g, f).unwrap_or_else(|e| panic!("{ctx}: {e}"));
        let cd: Vec<usize> = dims.iter().map(|&n| (n + f - 1) / f).collect();
        assert_eq!(coarse.dims(), &cd[..], "{ctx}: coarse dims");
        assert_eq!(reduced_dims(&dims, f), cd, "{ctx}: reduced_dims");
        let c3 = dims3(&cd);
        let mut expect = vec![0u8; cd.iter().product()];
        for i in 0..g.len() {
            if g.get(i) {
                let v = g.coords(i);
                expect[hdma::volume::index(c3, [v[0] / f, v[1] / f, v[2] / f])] = 1;
            }
        }
        assert!(
            coarse.data() == &expect[..],
            "{ctx}: or_reduce != brute: {}",
            diffs(c3, coarse.data(), &expect, |a, b| a == b)
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Part 1: DGtal gold
// ---------------------------------------------------------------------------------------------

fn data_dir() -> PathBuf {
    PathBuf::from(std::env::var("HDMA_DATA").unwrap_or_else(|_| "/work/shared/data".into()))
}

/// A volume through the crate's reader, thresholded at 0 (the gold's convention).
fn load(path: &Path) -> Grid {
    hdma::io::read_image(path, &hdma::io::ReadOptions::default())
        .and_then(|im| im.threshold(0))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A minimal independent `.vol` reader (Version 2 raw bytes, Version 3 zlib), thresholded at 0,
/// to cross-check the input side of the gold tests.
fn read_vol_threshold0(path: &Path) -> Grid {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut pos = 0;
    let (mut x, mut y, mut z, mut version) = (0usize, 0usize, 0usize, 2u32);
    loop {
        let end = pos
            + bytes[pos..]
                .iter()
                .position(|&b| b == b'\n')
                .expect("header line");
        let line = std::str::from_utf8(&bytes[pos..end])
            .unwrap()
            .trim_end_matches('\r');
        pos = end + 1;
        if line == "." {
            break;
        }
        let (k, v) = line.split_once(':').expect("Key: value");
        let v = v.trim();
        match k.trim() {
            "X" => x = v.parse().unwrap(),
            "Y" => y = v.parse().unwrap(),
            "Z" => z = v.parse().unwrap(),
            "Version" => version = v.parse().unwrap(),
            _ => {}
        }
    }
    let raw = match version {
        2 => bytes[pos..].to_vec(),
        3 => {
            let mut out = Vec::new();
            flate2::read::ZlibDecoder::new(&bytes[pos..])
                .read_to_end(&mut out)
                .unwrap();
            out
        }
        v => panic!("{}: unsupported .vol version {v}", path.display()),
    };
    let n = x * y * z;
    assert!(
        raw.len() >= n,
        "{}: {} bytes for {n} voxels",
        path.display(),
        raw.len()
    );
    Grid::from_data(
        &[x, y, z],
        raw[..n].iter().map(|&v| (v > 0) as u8).collect(),
    )
    .unwrap()
}

fn gold_case(name: &str, vol: &str, count: usize) {
    let dir = data_dir().join("dgtal");
    let g = load(&dir.join(vol));
    assert!(
        g == read_vol_threshold0(&dir.join(vol)),
        "{vol}: hdma::io and the minimal reader differ"
    );
    let d3 = g.dims3();
    let dt = edt(&g, Border::Ignore).unwrap();

    let mut gz = Vec::new();
    let f = std::fs::File::open(dir.join("gold").join(format!("{name}.sedt.u32.gz"))).unwrap();
    flate2::read::GzDecoder::new(f)
        .read_to_end(&mut gz)
        .unwrap();
    let ours: Vec<u8> = dt.iter().flat_map(|&v| (v as u32).to_le_bytes()).collect();
    if ours != gz {
        let gold: Vec<u32> = gz
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(
            gold.len(),
            dt.len(),
            "{name}: gold DT² has {} values",
            gold.len()
        );
        panic!(
            "{name}: DT² differs from DGtal: {}",
            diffs(d3, &dt, &gold, |&a, &b| a as u32 == b)
        );
    }

    let (val, lab) = power_labels(d3, 3, &dt);
    let balls = rdma(&dt, &val, &lab);
    let ours: BTreeSet<[i64; 4]> = balls
        .iter()
        .map(|b| {
            let c = coords(d3, b.index as usize);
            [c[0] as i64, c[1] as i64, c[2] as i64, b.r2 as i64]
        })
        .collect();
    let text = std::fs::read_to_string(dir.join("gold").join(format!("{name}.rdma.txt"))).unwrap();
    let gold: BTreeSet<[i64; 4]> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<i64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            v.try_into()
                .unwrap_or_else(|v| panic!("{name}: bad gold line {v:?}"))
        })
        .collect();
    assert_eq!(gold.len(), count, "{name}: gold file ball count (README)");
    let extra: Vec<_> = ours.difference(&gold).take(8).collect();
    let missing: Vec<_> = gold.difference(&ours).take(8).collect();
    assert!(
        ours == gold,
        "{name}: RDMA differs from DGtal: {} balls vs {}; ours only {:?}; gold only {:?}",
        ours.len(),
        gold.len(),
        extra,
        missing
    );
    assert_eq!(balls.len(), count, "{name}: RDMA ball count");
}

#[test]
fn gold_al100() {
    gold_case("Al.100", "Al.100.vol", 5297);
}
#[test]
fn gold_cat10() {
    gold_case("cat10", "cat10.vol", 1419);
}
#[test]
fn gold_bunny32() {
    gold_case("bunny-32", "bunny-32.vol", 874);
}
#[test]
fn gold_bunny64() {
    gold_case("bunny-64", "bunny-64.vol", 3288);
}
#[test]
fn gold_bunny128() {
    gold_case("bunny-128", "bunny-128.vol", 13516);
}
#[test]
fn gold_lobster_croped() {
    gold_case("lobsterCroped", "lobsterCroped.vol", 5333);
}
#[test]
fn gold_synthetic_ball16() {
    gold_case("synthetic_ball16", "synthetic_ball16_r7.vol", 21);
}

/// The brute-force references themselves agree with DGtal on the small 3-D gold case.
#[test]
fn gold_synthetic_ball16_brute() {
    let dir = data_dir().join("dgtal");
    let g = load(&dir.join("synthetic_ball16_r7.vol"));
    // The file's definition: voxel inside iff |p − (8,8,8)|² < 49.
    let expect = Grid::from_fn(&[16, 16, 16], |p| sq_dist(p, [8, 8, 8]) < 49).unwrap();
    assert!(
        g == expect,
        "synthetic_ball16_r7.vol is not the ball |p - 8| < 7"
    );
    let dt = edt(&g, Border::Ignore).unwrap();
    let b = edt_brute(&g, Border::Ignore);
    assert!(dt.iter().zip(&b).all(|(&x, &y)| x as i64 == y));
    let (_, lab) = power_labels(g.dims3(), 3, &dt);
    let (_, labb) = power_labels_brute(g.dims3(), &dt);
    assert!(lab == labb);
}

/// One 2-D case of `gold2d.txt`.
struct Gold2d {
    title: String,
    dims: [usize; 2],
    input: Vec<u8>,
    dt: Vec<i64>,
    rdma: BTreeSet<(usize, usize, i64)>,
    count: usize,
}

/// Parses `gold2d.txt`: sections `## title ... domain (..) rows=y (top=lowest y), cols=x`, then
/// `# input` (rows of 0/1 characters), `# DT^2` (rows of integers), `# RDMA ...` (rows of `.`
/// or r² at the centre) and `# RDMA count N`.
fn parse_gold2d(text: &str) -> Vec<Gold2d> {
    let mut out: Vec<Gold2d> = Vec::new();
    let mut section = "";
    let mut rows_in: Vec<Vec<u8>> = Vec::new();
    let mut rows_dt: Vec<Vec<i64>> = Vec::new();
    let mut rows_rd: Vec<Vec<Option<i64>>> = Vec::new();
    let mut title = String::new();
    for line in text.lines().map(str::trim_end) {
        if let Some(t) = line.strip_prefix("## ") {
            title = t.to_string();
            rows_in.clear();
            rows_dt.clear();
            rows_rd.clear();
            section = "";
        } else if line == "# input" {
            section = "input";
        } else if line == "# DT^2" {
            section = "dt";
        } else if let Some(n) = line.strip_prefix("# RDMA count ") {
            let (w, h) = (rows_in[0].len(), rows_in.len());
            assert!(
                rows_in.iter().all(|r| r.len() == w),
                "{title}: ragged input"
            );
            assert_eq!(rows_dt.len(), h, "{title}: DT rows");
            assert_eq!(rows_rd.len(), h, "{title}: RDMA rows");
            let mut rdma = BTreeSet::new();
            for (y, r) in rows_rd.iter().enumerate() {
                assert_eq!(r.len(), w, "{title}: RDMA row {y}");
                for (x, v) in r.iter().enumerate() {
                    if let Some(r2) = v {
                        rdma.insert((x, y, *r2));
                    }
                }
            }
            out.push(Gold2d {
                title: title.clone(),
                dims: [w, h],
                input: rows_in.concat(),
                dt: rows_dt
                    .iter()
                    .inspect(|r| assert_eq!(r.len(), w))
                    .flatten()
                    .copied()
                    .collect(),
                rdma,
                count: n.trim().parse().unwrap(),
            });
        } else if line.starts_with("# RDMA") {
            section = "rdma";
        } else if line.is_empty() || line.starts_with('#') {
            continue;
        } else {
            match section {
                "input" => rows_in.push(
                    line.bytes()
                        .map(|b| match b {
                            b'0' => 0,
                            b'1' => 1,
                            _ => panic!("{title}: input character {b}"),
                        })
                        .collect(),
                ),
                "dt" => rows_dt.push(
                    line.split_whitespace()
                        .map(|t| t.parse().unwrap())
                        .collect(),
                ),
                "rdma" => rows_rd.push(
                    line.split_whitespace()
                        .map(|t| {
                            if t == "." {
                                None
                            } else {
                                Some(t.parse().unwrap())
                            }
                        })
                        .collect(),
                ),
                _ => panic!("{title}: data line outside a section: {line}"),
            }
        }
    }
    out
}

#[test]
fn gold_2d() {
    let text = std::fs::read_to_string(data_dir().join("dgtal/gold/gold2d.txt")).unwrap();
    let cases = parse_gold2d(&text);
    assert_eq!(cases.len(), 5, "gold2d.txt holds 5 cases");
    for c in &cases {
        let t = &c.title;
        let g = Grid::from_data(&c.dims, c.input.clone()).unwrap();
        let d3 = g.dims3();
        let dt = edt(&g, Border::Ignore).unwrap();
        assert!(
            dt.iter().zip(&c.dt).all(|(&a, &b)| a as i64 == b),
            "{t}: DT² != DGtal: {}",
            diffs(d3, &dt, &c.dt, |&a, &b| a as i64 == b)
        );
        let b = edt_brute(&g, Border::Ignore);
        assert!(b == c.dt, "{t}: edt_brute != DGtal");
        let (val, lab) = power_labels(d3, 2, &dt);
        let balls = rdma(&dt, &val, &lab);
        let ours: BTreeSet<(usize, usize, i64)> = balls
            .iter()
            .map(|b| {
                let p = coords(d3, b.index as usize);
                (p[0], p[1], b.r2 as i64)
            })
            .collect();
        assert_eq!(c.rdma.len(), c.count, "{t}: gold RDMA grid vs count line");
        assert!(
            ours == c.rdma,
            "{t}: RDMA != DGtal: ours only {:?}, gold only {:?}",
            ours.difference(&c.rdma).collect::<Vec<_>>(),
            c.rdma.difference(&ours).collect::<Vec<_>>()
        );
        let (_, labb) = power_labels_brute(d3, &dt);
        assert!(lab == labb, "{t}: power labels != brute");
    }
}
