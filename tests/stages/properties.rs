//! Properties of the guarantees on fresh random shapes. Every run draws new shapes; a failure
//! prints the seed, and `HDMA_SEED=<seed>` replays it.
//!
//! - G1–G3 hold on every level, for the tight tree (branch factors, `--nested`, budgets) and
//!   both paper algorithms (factors 2–4), both border modes; G2p holds for tight and extended
//!   trees, G2 for extended and nested ones; the error each level claims is the one the
//!   independent verifier counts over the whole lattice;
//! - the GPU builds the CPU's tree, bit for bit;
//! - a tree is the same on every run, on any number of threads;
//! - translating the object inside a larger grid translates the tree (border mode
//!   `background`, translations by a multiple of the coarsest scale so that the pyramid's
//!   blocks stay aligned). Reversible trees are invariant outright. Extended trees rebuild
//!   each coarser level from grown balls clipped to that level's grid, so they are invariant
//!   whenever no grown sphere reaches past the original grid, which is checked first.
use hdma::backend::CpuBackend;
use hdma::medial::Border;
use hdma::tree::{build, Algorithm, BuildOptions, SphereTree};
use hdma::verify::verify;
use hdma::volume::Grid;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::common;
use common::{gpu_or_skip, seed};

/// One random shape of a random family, named for the failure message.
fn random_shape(rng: &mut StdRng) -> (String, Grid) {
    let three = rng.gen_bool(0.75);
    let dims: Vec<usize> = if three {
        (0..3).map(|_| rng.gen_range(1..26)).collect()
    } else {
        (0..2).map(|_| rng.gen_range(1..48)).collect()
    };
    let d3 = hdma::volume::dims3(&dims);
    let family = rng.gen_range(0..5);
    let c = |rng: &mut StdRng| -> [f64; 3] {
        [
            rng.gen_range(-2.0..d3[0] as f64 + 2.0),
            rng.gen_range(-2.0..d3[1] as f64 + 2.0),
            rng.gen_range(-2.0..d3[2] as f64 + 2.0),
        ]
    };
    let dist2 = |p: [usize; 3], c: [f64; 3]| -> f64 {
        (0..dims.len()).map(|a| (p[a] as f64 - c[a]).powi(2)).sum()
    };
    let (name, grid) = match family {
        0 => {
            // Union of balls, some crossing the border.
            let balls: Vec<([f64; 3], f64)> = (0..rng.gen_range(1..6))
                .map(|_| (c(rng), rng.gen_range(0.8..9.0)))
                .collect();
            let g = Grid::from_fn(&dims, |p| balls.iter().any(|&(c, r)| dist2(p, c) < r * r));
            ("balls", g)
        }
        1 => {
            // Noise: every voxel on with probability p.
            let p = rng.gen_range(0.3..0.97);
            let n: usize = dims.iter().product();
            let data = (0..n).map(|_| rng.gen_bool(p) as u8).collect();
            ("noise", Grid::from_data(&dims, data))
        }
        2 => {
            // Hollow shell of a ball.
            let (cc, r) = (c(rng), rng.gen_range(2.0..12.0));
            let w = rng.gen_range(0.8..3.0);
            let g = Grid::from_fn(&dims, |p| {
                let d = dist2(p, cc).sqrt();
                d < r && d > r - w
            });
            ("shell", g)
        }
        3 => {
            // Thin structures: axis-aligned lines and one-voxel plates.
            let k = rng.gen_range(1..5);
            let cuts: Vec<(usize, usize)> = (0..k)
                .map(|_| {
                    let a = rng.gen_range(0..dims.len());
                    (a, rng.gen_range(0..dims[a]))
                })
                .collect();
            let g = Grid::from_fn(&dims, |p| cuts.iter().any(|&(a, v)| p[a] == v));
            ("plates", g)
        }
        _ => {
            // Boxes, often touching the border or filling the grid.
            let boxes: Vec<([usize; 3], [usize; 3])> = (0..rng.gen_range(1..4))
                .map(|_| {
                    let mut lo = [0; 3];
                    let mut hi = [0; 3];
                    for a in 0..3 {
                        let x = rng.gen_range(0..d3[a]);
                        let y = rng.gen_range(0..d3[a]);
                        lo[a] = x.min(y);
                        hi[a] = x.max(y);
                    }
                    (lo, hi)
                })
                .collect();
            let g = Grid::from_fn(&dims, |p| {
                boxes
                    .iter()
                    .any(|(lo, hi)| (0..3).all(|a| lo[a] <= p[a] && p[a] <= hi[a]))
            });
            ("boxes", g)
        }
    };
    (format!("{name} {dims:?}"), grid.unwrap())
}

fn shapes(seed: u64, n: usize) -> Vec<(String, Grid)> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut v = Vec::new();
    while v.len() < n {
        let (name, g) = random_shape(&mut rng);
        if g.count() > 0 {
            v.push((name, g));
        }
    }
    v
}

fn configs() -> Vec<BuildOptions> {
    let mut v = Vec::new();
    // The tight tree: branch factors, strict nesting, exact budgets, both borders.
    for (branch, nested, max_spheres) in [
        (8, false, None),
        (2, false, None),
        (3, true, None),
        (4, false, Some(5)),
        (8, false, Some(1)),
        (8, true, Some(40)),
    ] {
        for border in [Border::Background, Border::Ignore] {
            v.push(BuildOptions {
                algorithm: Algorithm::Tight,
                border,
                branch,
                nested,
                max_spheres,
                check_leaves: true,
                ..Default::default()
            });
        }
    }
    for algorithm in [Algorithm::Reversible, Algorithm::Extended] {
        // A budget cuts the paper's trees too (a reversible parent's voxels need not lie in
        // its own children: the cut must still cover every voxel).
        for max_spheres in [Some(7), Some(30)] {
            v.push(BuildOptions {
                algorithm,
                max_spheres,
                check_leaves: true,
                ..Default::default()
            });
        }
        for factor in [2, 3, 4] {
            for border in [Border::Background, Border::Ignore] {
                v.push(BuildOptions {
                    algorithm,
                    factor,
                    border,
                    dag: false,
                    check_leaves: true,
                    ..Default::default()
                });
            }
        }
    }
    v
}

fn cpu_tree(g: &Grid, opts: &BuildOptions) -> hdma::Result<SphereTree> {
    build(&mut CpuBackend, g, opts, &mut |_| {}).map(|(t, _)| t)
}

#[test]
fn guarantees_hold_on_every_level() {
    let seed = seed();
    let mut checked = 0;
    for (name, g) in shapes(seed, 60) {
        for opts in configs() {
            let tree = match cpu_tree(&g, &opts) {
                Ok(t) => t,
                Err(hdma::Error::NoBackground) if g.count() == g.len() => continue,
                Err(e) => panic!("seed {seed} {name} {opts:?}: {e}"),
            };
            let rep = verify(&tree, &g);
            let at = format!("seed {seed} {name} {opts:?}");
            assert!(rep.g1, "{at}: G1 fails: {rep:?}");
            match opts.max_spheres {
                None => assert_eq!(rep.leaves_exact, Some(true), "{at}: G3 fails: {rep:?}"),
                Some(k) => {
                    // The leaves when they fit the budget (then checked as leaves), else a cut.
                    let kept = hdma::verify::finest_is_leaves(&tree);
                    assert_eq!(rep.leaves_exact, kept.then_some(true), "{at}: {rep:?}");
                    assert!(
                        tree.levels.iter().all(|l| l.spheres.len() <= k),
                        "{at}: over budget"
                    );
                }
            }
            match opts.algorithm {
                Algorithm::Extended => assert_eq!(rep.g2, Some(true), "{at}: G2 fails: {rep:?}"),
                Algorithm::Tight if opts.nested => {
                    assert_eq!(rep.g2, Some(true), "{at}: G2 fails: {rep:?}")
                }
                _ => assert_eq!(rep.g2, None, "{at}"),
            }
            if opts.algorithm != Algorithm::Reversible {
                assert_eq!(rep.path_uncovered, 0, "{at}: G2p fails: {rep:?}");
            }
            assert!(rep.ok(), "{at}: {rep:?}");
            for (li, (l, r)) in tree.levels.iter().zip(&rep.levels).enumerate() {
                assert_eq!(
                    l.extra_voxels, r.extra,
                    "{at}: level {li} claims {} extra voxels, the verifier counts {}",
                    l.extra_voxels, r.extra
                );
            }
            // (A budget cut of a paper tree ends at the level it cut, of any scale.)
            if opts.algorithm == Algorithm::Tight || opts.max_spheres.is_none() {
                assert_eq!(tree.levels.last().unwrap().scale, 1, "{at}");
            }
            if opts.algorithm == Algorithm::Tight {
                // Levels of 1, B, B², … spheres (or the budget), then the leaves; a level no
                // tighter than a coarser one is left out, so the sizes need not be consecutive.
                assert_eq!(tree.levels[0].spheres.len(), 1, "{at}");
                let n = tree.levels.len() - usize::from(opts.max_spheres.is_none());
                let sizes: Vec<usize> = tree.levels[..n].iter().map(|l| l.spheres.len()).collect();
                assert!(
                    sizes.windows(2).all(|w| w[0] <= w[1]),
                    "{at}: sizes {sizes:?}"
                );
                let cap = opts.max_spheres.unwrap_or(usize::MAX);
                assert!(sizes.iter().all(|&k| k <= cap), "{at}: sizes {sizes:?}");
                // (Only the exact leaves a budget keeps may be reported: the verifier cannot
                // tell them from a fitted level.)
                assert!(
                    rep.loose_levels
                        .iter()
                        .all(|&i| opts.max_spheres.is_some() && i + 1 == tree.levels.len()),
                    "{at}: levels {:?} hold no less excess than a coarser level: {:?}",
                    rep.loose_levels,
                    tree.levels
                        .iter()
                        .map(|l| l.extra_voxels)
                        .collect::<Vec<_>>()
                );
                continue_checks_tight(&tree, &at);
            } else {
                // Scales grow by the factor from the leaves up; the leaves hold no background
                // voxel (border ignore: they may reach past the grid, which counts).
                if opts.border == Border::Background && opts.max_spheres.is_none() {
                    assert_eq!(tree.levels.last().unwrap().extra_voxels, 0, "{at}");
                }
                for w in tree.levels.windows(2) {
                    if opts.max_spheres.is_none() {
                        assert_eq!(w[0].scale, w[1].scale * opts.factor as u64, "{at}");
                    } else {
                        // (A budget drops the levels over it.)
                        assert!(
                            w[0].scale > w[1].scale && w[0].scale % w[1].scale == 0,
                            "{at}"
                        );
                    }
                }
            }
            // The file a user writes reads back as the same tree.
            let json = serde_json::to_vec(&tree).unwrap();
            let back = hdma::verify::parse_tree(std::path::Path::new("t.json"), &json).unwrap();
            assert!(back == tree, "{at}: JSON round trip changes the tree");
            checked += 1;
        }
    }
    assert!(checked >= 60 * 18, "only {checked} trees were checked");
}

/// Every non-root sphere of a tight tree has a parent in the level above, and every parent has
/// a child (no childless sphere is kept).
fn continue_checks_tight(tree: &SphereTree, at: &str) {
    for li in 1..tree.levels.len() {
        let above = tree.levels[li - 1].spheres.len();
        let mut has_child = vec![false; above];
        for s in &tree.levels[li].spheres {
            let p = s
                .parent
                .unwrap_or_else(|| panic!("{at}: level {li} sphere without parent"))
                as usize;
            assert!(p < above, "{at}");
            has_child[p] = true;
        }
        assert!(
            has_child.iter().all(|&c| c),
            "{at}: level {} has a childless sphere",
            li - 1
        );
    }
}

/// A ball is tighter as one sphere than as eight: the tight tree leaves out the levels that are
/// no tighter than a coarser one (they are the better choice at no budget), and the verifier
/// reports a level that is (here: a copy of the root, grown by a voxel, put under it).
#[test]
fn levels_no_tighter_than_a_coarser_one_are_left_out() {
    // (ball:20's root holds no excess at all: every finer fitted level is no tighter.)
    for (shape, nested) in [("ball:40", false), ("ball:40", true), ("ball:20", false)] {
        let g = hdma::shapes::parse_shape(shape).unwrap();
        let opts = BuildOptions {
            algorithm: Algorithm::Tight,
            nested,
            ..BuildOptions::default()
        };
        let mut tree = cpu_tree(&g, &opts).unwrap();
        let extra: Vec<u64> = tree.levels.iter().map(|l| l.extra_voxels).collect();
        assert!(
            extra.windows(2).all(|w| w[0] >= w[1]),
            "{shape} nested {nested}: {extra:?}"
        );
        if !nested {
            // (A nested root must hold its children's spheres: it is looser than they are.)
            assert_eq!(
                tree.levels.len(),
                2,
                "{shape}: the root, then the leaves: {extra:?}"
            );
        }
        let rep = verify(&tree, &g);
        assert!(rep.ok() && rep.loose_levels.is_empty(), "{rep:?}");
        // A copy of the root under it, no tighter even where the root holds no excess.
        let mut copy = tree.levels[0].clone();
        copy.spheres[0].parent = Some(0);
        let mut twice = tree.clone();
        twice.levels.insert(1, copy);
        assert_eq!(verify(&twice, &g).loose_levels, vec![1], "{shape}");
        // A looser level under the root: reported, and no guarantee broken.
        let mut grown = tree.levels[0].clone();
        grown.spheres[0].radius += 1.0;
        grown.spheres[0].parent = Some(0);
        tree.levels.insert(1, grown);
        let rep = verify(&tree, &g);
        assert_eq!(rep.loose_levels, vec![1], "{rep:?}");
        assert!(rep.g1 && rep.path_uncovered == 0, "{rep:?}");
    }
}

/// A budget at or above the paper trees' leaf count keeps the leaves, and still no level may
/// be over it: the paper's level sizes need not shrink towards the root (a small disk off the
/// grid's centre has 4 leaves under a level of 8 spheres).
#[test]
fn paper_trees_keep_the_budget_when_the_leaves_fit() {
    let mut checked = 0;
    for (dims, c, r2) in [
        (vec![40, 28], [23.5, 23.5, 0.0], 9.0),
        (vec![33, 30], [20.0, 17.5, 0.0], 12.0),
        (vec![24, 20, 18], [14.5, 11.0, 9.5], 10.0),
    ] {
        let g = Grid::from_fn(&dims, |p| {
            (0..dims.len())
                .map(|a| (p[a] as f64 - c[a]).powi(2))
                .sum::<f64>()
                <= r2
        })
        .unwrap();
        for algorithm in [Algorithm::Reversible, Algorithm::Extended] {
            let plain = BuildOptions {
                algorithm,
                ..Default::default()
            };
            let tree = cpu_tree(&g, &plain).unwrap();
            let leaves = tree.levels.last().unwrap().spheres.len();
            let widest = tree.levels.iter().map(|l| l.spheres.len()).max().unwrap();
            for k in leaves..widest {
                let opts = BuildOptions {
                    max_spheres: Some(k),
                    ..plain.clone()
                };
                let at = format!("{dims:?} {algorithm:?} k {k}");
                let cut = cpu_tree(&g, &opts).unwrap();
                let sizes: Vec<usize> = cut.levels.iter().map(|l| l.spheres.len()).collect();
                assert!(sizes.iter().all(|&n| n <= k), "{at}: levels {sizes:?}");
                let rep = verify(&cut, &g);
                assert!(rep.ok() && rep.g1, "{at}: {rep:?}");
                checked += 1;
            }
        }
    }
    // The shapes must reach the case (a level wider than the leaves).
    assert!(
        checked > 0,
        "no budget between the leaves and the widest level"
    );
}

/// The path-coverage check can fail: a tight tree whose links are rerouted to far spheres, or
/// whose middle sphere shrinks, is refused.
#[test]
fn path_coverage_check_catches_broken_chains() {
    let g = hdma::shapes::parse_shape("balls:40").unwrap();
    let tree = cpu_tree(&g, &BuildOptions::default()).unwrap();
    assert!(verify(&tree, &g).ok());
    let li = 2;
    assert!(tree.levels[li - 1].spheres.len() >= 2);
    // Shrink one sphere of level li to nothing: the chains through it break (G2p).
    let mut t = tree.clone();
    t.levels[li].spheres[0].radius = 0.0;
    let rep = verify(&t, &g);
    assert!(rep.path_uncovered > 0 && !rep.ok(), "{rep:?}");
    // Reroute every child of level li to the parent farthest from it: coverage per level holds
    // (G1), the chains do not.
    let mut t = tree.clone();
    let parents = t.levels[li - 1].spheres.clone();
    for s in t.levels[li].spheres.iter_mut() {
        let far = (0..parents.len())
            .max_by(|&a, &b| {
                let d = |p: usize| -> f64 {
                    parents[p]
                        .center
                        .iter()
                        .zip(&s.center)
                        .map(|(x, y)| (x - y).powi(2))
                        .sum()
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        s.parent = Some(far as u32);
    }
    let rep = verify(&t, &g);
    assert!(rep.g1, "{rep:?}");
    assert!(rep.path_uncovered > 0 && !rep.ok(), "{rep:?}");
}

#[test]
fn gpu_builds_the_cpu_tree() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let seed = seed();
    for (name, g) in shapes(seed ^ 0x9e37_79b9, 16) {
        for opts in configs() {
            let c = cpu_tree(&g, &opts);
            let q = build(&mut gpu, &g, &opts, &mut |_| {}).map(|(t, _)| t);
            match (c, q) {
                (Ok(c), Ok(q)) => assert!(c == q, "seed {seed} {name} {opts:?}: GPU tree differs"),
                (Err(c), Err(q)) => assert_eq!(c.to_string(), q.to_string()),
                (c, q) => panic!(
                    "seed {seed} {name} {opts:?}: cpu {:?}, gpu {:?}",
                    c.err(),
                    q.err()
                ),
            }
        }
    }
}

#[test]
fn builds_are_deterministic() {
    let seed = seed();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let mut gpu = gpu_or_skip();
    for (name, g) in shapes(seed ^ 0x5bd1_e995, 6) {
        for opts in configs() {
            let Ok(a) = cpu_tree(&g, &opts) else { continue };
            let b = one.install(|| cpu_tree(&g, &opts)).unwrap();
            let c = three.install(|| cpu_tree(&g, &opts)).unwrap();
            let bytes = |t: &SphereTree| serde_json::to_vec(t).unwrap();
            assert_eq!(
                bytes(&a),
                bytes(&b),
                "seed {seed} {name} {opts:?}: 1 thread differs"
            );
            assert_eq!(
                bytes(&a),
                bytes(&c),
                "seed {seed} {name} {opts:?}: 3 threads differ"
            );
            if let Some(gpu) = gpu.as_mut() {
                let x = build(gpu, &g, &opts, &mut |_| {}).unwrap().0;
                let y = build(gpu, &g, &opts, &mut |_| {}).unwrap().0;
                assert_eq!(
                    bytes(&x),
                    bytes(&y),
                    "seed {seed} {name} {opts:?}: GPU runs differ"
                );
            }
        }
    }
}

/// `g` placed at offset `t` in a grid of extents `dims`.
fn embed(g: &Grid, dims: &[usize], t: &[usize]) -> Grid {
    let src = g.dims3();
    let data = g.data();
    Grid::from_fn(dims, |p| {
        let q: Vec<usize> = (0..3)
            .map(|a| {
                if a < t.len() {
                    p[a].wrapping_sub(t[a])
                } else {
                    p[a]
                }
            })
            .collect();
        (0..3).all(|a| q[a] < src[a]) && data[q[0] + src[0] * (q[1] + src[1] * q[2])] != 0
    })
    .unwrap()
}

/// Whether every sphere of `tree` lies inside the box of the voxel centres of `dims`: then no
/// grown ball was clipped by a level's grid.
fn inside_grid(tree: &SphereTree, dims: &[usize]) -> bool {
    tree.levels.iter().all(|l| {
        l.spheres.iter().all(|s| {
            (0..dims.len()).all(|a| {
                s.center[a] - s.radius >= 0.0 && s.center[a] + s.radius <= (dims[a] - 1) as f64
            })
        })
    })
}

/// Checks that `big` is `small` translated by `t` (sphere for sphere, parents included).
fn assert_translated(small: &SphereTree, big: &SphereTree, t: &[usize], at: &str) {
    assert_eq!(
        small.levels.len(),
        big.levels.len(),
        "{at}: number of levels"
    );
    for (li, (a, b)) in small.levels.iter().zip(&big.levels).enumerate() {
        assert_eq!(a.scale, b.scale, "{at}: level {li} scale");
        assert_eq!(
            a.spheres.len(),
            b.spheres.len(),
            "{at}: level {li} sphere count"
        );
        for (si, (x, y)) in a.spheres.iter().zip(&b.spheres).enumerate() {
            let here = format!("{at}: level {li} sphere {si}");
            assert_eq!(x.parent, y.parent, "{here}: parent");
            assert_eq!(x.r2, y.r2, "{here}: r2");
            assert!(
                (x.radius - y.radius).abs() <= 1e-9 * (1.0 + x.radius),
                "{here}: radius {} vs {}",
                x.radius,
                y.radius
            );
            for ax in 0..t.len() {
                assert_eq!(x.center[ax] + t[ax] as f64, y.center[ax], "{here}: centre");
                assert_eq!(
                    x.grid[ax] as u64 + t[ax] as u64 / a.scale,
                    y.grid[ax] as u64,
                    "{here}: grid"
                );
            }
        }
    }
}

#[test]
fn translating_the_object_translates_the_tree() {
    let seed = seed();
    let mut rng = StdRng::seed_from_u64(seed ^ 0x27d4_eb2f);
    let mut cases: Vec<(String, Grid)> = shapes(seed ^ 0x27d4_eb2f, 16);
    // The same kind of shapes with a margin, where extended trees are less often clipped.
    for (name, g) in shapes(seed ^ 0x1656_67b1, 8) {
        let m = g.dims().iter().max().unwrap() / 2;
        let dims: Vec<usize> = g.dims().iter().map(|&n| n + 2 * m).collect();
        let off = vec![m; dims.len()];
        cases.push((format!("{name} with margin {m}"), embed(&g, &dims, &off)));
    }
    // An object well inside its grid, so that the extended case is exercised every run.
    cases.push((
        "centred ball".into(),
        hdma::shapes::parse_shape("ball:9")
            .map(|g| embed(&g, &[40, 40, 40], &[15, 15, 15]))
            .unwrap(),
    ));
    let mut extended_compared = 0;
    let mut centred_compared = false;
    for (name, g) in &cases {
        for factor in [2, 3, 4] {
            for algorithm in [Algorithm::Reversible, Algorithm::Extended] {
                let opts = BuildOptions {
                    algorithm,
                    factor,
                    border: Border::Background,
                    dag: false,
                    check_leaves: false,
                    ..Default::default()
                };
                let small = cpu_tree(g, &opts).unwrap();
                if algorithm == Algorithm::Extended && !inside_grid(&small, g.dims()) {
                    continue;
                }
                // Translations by multiples of the coarsest scale keep the blocks aligned; the
                // far side gets any padding. Grids stay below ~4M voxels.
                let top = small.levels[0].scale as usize;
                let most = if top >= 32 { 1 } else { 2 };
                let mut t: Vec<usize> = g
                    .dims()
                    .iter()
                    .map(|_| top * rng.gen_range(0..=most))
                    .collect();
                let mut dims: Vec<usize> = g
                    .dims()
                    .iter()
                    .zip(&t)
                    .map(|(&n, &ti)| n + ti + rng.gen_range(0..=top.min(9)))
                    .collect();
                for a in 0..t.len() {
                    if dims.iter().product::<usize>() > 4 << 20 {
                        dims[a] -= t[a];
                        t[a] = 0;
                    }
                }
                let big = cpu_tree(&embed(g, &dims, &t), &opts).unwrap();
                let at = format!("seed {seed} {name} {opts:?} translated by {t:?} into {dims:?}");
                assert_translated(&small, &big, &t, &at);
                if algorithm == Algorithm::Extended {
                    extended_compared += 1;
                    centred_compared |= name == "centred ball";
                }
            }
        }
    }
    assert!(
        centred_compared,
        "the centred ball's extended tree reaches past its grid: the test compares no extended tree"
    );
    eprintln!("extended trees compared: {extended_compared}");
}

/// `r² ≥ t` in exact arithmetic for doubles `r, t ≥ 0` (`x = m·2^k`, compared in u128).
fn square_holds(r: f64, t: f64) -> bool {
    fn parts(x: f64) -> (u128, i32) {
        let bits = x.to_bits();
        let exp = ((bits >> 52) & 0x7ff) as i32;
        let frac = (bits & ((1 << 52) - 1)) as u128;
        if exp == 0 {
            (frac, -1074)
        } else {
            (frac | (1 << 52), exp - 1075)
        }
    }
    // Far apart, the rounded product decides; close, the exponents are close and the shifts
    // below stay under 64 bits.
    let p = r * r;
    if t == 0.0 || p > 2.0 * t {
        return true;
    }
    if p < 0.5 * t {
        return false;
    }
    let ((mr, kr), (mt, kt)) = (parts(r), parts(t));
    let (a, ka) = (mr * mr, 2 * kr);
    let k = ka.min(kt);
    assert!(ka - k < 64 && kt - k < 64, "exponents {ka} {kt}");
    (a << (ka - k)) >= (mt << (kt - k))
}

/// The first object voxel outside every sphere of a level, with `|q − c|² ≤ r²` decided exactly
/// for the doubles the file holds (what a consumer tests: no tolerance).
fn uncovered_in_doubles(tree: &SphereTree, g: &Grid) -> Option<String> {
    let d3 = g.dims3();
    for (li, l) in tree.levels.iter().enumerate() {
        let mut mark = vec![false; g.len()];
        for s in &l.spheres {
            let mut c = [0.0f64; 3];
            c[..s.center.len()].copy_from_slice(&s.center);
            let lo: Vec<usize> = (0..3)
                .map(|a| (c[a] - s.radius).floor().max(0.0) as usize)
                .collect();
            let hi: Vec<usize> = (0..3)
                .map(|a| ((c[a] + s.radius).ceil().max(0.0) as usize).min(d3[a] - 1))
                .collect();
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let q = [x as f64, y as f64, z as f64];
                        // Exact: centres are multiples of 1/8 and the grid is small.
                        let d2: f64 = (0..3).map(|a| (q[a] - c[a]) * (q[a] - c[a])).sum();
                        if square_holds(s.radius, d2) {
                            mark[x + d3[0] * (y + d3[1] * z)] = true;
                        }
                    }
                }
            }
        }
        for i in 0..g.len() {
            if g.get(i) && !mark[i] {
                return Some(format!("level {li}: voxel {i} is outside every sphere"));
            }
        }
    }
    None
}

#[test]
fn every_voxel_is_inside_its_spheres_in_doubles() {
    let seed = seed();
    assert!(square_holds(3f64.sqrt().next_up(), 3.0) && !square_holds(3f64.sqrt(), 3.0));
    for (name, g) in shapes(seed ^ 0x5eed, 16) {
        for opts in configs()
            .into_iter()
            .filter(|o| o.algorithm != Algorithm::Extended)
        {
            let tree = match cpu_tree(&g, &opts) {
                Ok(t) => t,
                Err(hdma::Error::NoBackground) => continue,
                Err(e) => panic!("seed {seed} {name} {opts:?}: {e}"),
            };
            if let Some(miss) = uncovered_in_doubles(&tree, &g) {
                panic!("seed {seed} {name} {opts:?}: {miss}");
            }
        }
    }
}

/// A budget at or above the leaf count keeps the exact leaves: verify checks them (G3, and each
/// leaf's radius against its r2) as it does without a budget, so naming a budget in the file
/// does not skip the leaf checks; a budget's fitted level is not taken for leaves.
#[test]
fn leaves_kept_under_a_budget_are_checked_as_leaves() {
    let g = hdma::shapes::parse_shape("box:30").unwrap();
    for algorithm in [Algorithm::Tight, Algorithm::Extended] {
        let opts = BuildOptions {
            algorithm,
            max_spheres: Some(100_000),
            ..BuildOptions::default()
        };
        let tree = cpu_tree(&g, &opts).unwrap();
        assert!(hdma::verify::finest_is_leaves(&tree), "{algorithm:?}");
        let rep = verify(&tree, &g);
        assert!(
            rep.ok() && rep.leaves_exact == Some(true),
            "{algorithm:?}: {rep:?}"
        );
        // The biggest leaf's r2 made smaller than its radius needs.
        let mut bad = tree.clone();
        let leaves = &mut bad.levels.last_mut().unwrap().spheres;
        let big = (0..leaves.len()).max_by_key(|&i| leaves[i].r2).unwrap();
        assert!(leaves[big].r2 > 1);
        leaves[big].r2 = 1;
        let rep = verify(&bad, &g);
        assert!(
            !rep.ok(),
            "{algorithm:?}: a leaf's r2 tampered with passed: {rep:?}"
        );
        // One leaf made to look fitted (r2 0) and grown: the others still claim the level.
        if algorithm == Algorithm::Tight {
            let mut bad = tree.clone();
            let leaves = &mut bad.levels.last_mut().unwrap().spheres;
            leaves[0].r2 = 0;
            leaves[0].radius += 2.0;
            let rep = verify(&bad, &g);
            assert!(!rep.ok(), "a leaf turned fitted passed: {rep:?}");
        }
        // A budget the file's levels do not keep.
        let mut over = tree.clone();
        over.max_spheres = Some(5);
        let rep = verify(&over, &g);
        assert!(
            !rep.ok()
                && rep
                    .problems
                    .iter()
                    .any(|p| p.contains("over the file's max_spheres")),
            "{algorithm:?}: {rep:?}"
        );
        // A budget below the leaf count: the finest level is a cut, not leaves.
        let opts = BuildOptions {
            algorithm,
            max_spheres: Some(64),
            ..BuildOptions::default()
        };
        let cut = cpu_tree(&g, &opts).unwrap();
        assert!(!hdma::verify::finest_is_leaves(&cut), "{algorithm:?}");
        let rep = verify(&cut, &g);
        assert!(
            rep.ok() && rep.leaves_exact.is_none(),
            "{algorithm:?}: {rep:?}"
        );
    }
}

/// A budget just above the level of 8 (which is moved once more as unions of the level below
/// it) never holds more excess than a budget of 8: balls:48 `--max-spheres 9` had 102.3 %
/// where 8 spheres held 92.2 %.
#[test]
fn a_budget_just_above_eight_is_no_looser_than_eight() {
    for shape in ["balls:48", "torus:40x40x20", "ellipsoid:40x30x20"] {
        let g = hdma::shapes::parse_shape(shape).unwrap();
        let finest = |k: usize| {
            let opts = BuildOptions {
                max_spheres: Some(k),
                ..BuildOptions::default()
            };
            let tree = cpu_tree(&g, &opts).unwrap();
            let l = tree.levels.last().unwrap();
            assert!(l.spheres.len() <= k, "{shape} {k}");
            l.extra_voxels
        };
        let eight = finest(8);
        for k in 9..16 {
            let e = finest(k);
            assert!(
                e <= eight,
                "{shape}: {k} spheres hold {e} extra voxels, 8 hold {eight}"
            );
        }
    }
}
