//! The tight tree: the exact RDMA of the input as leaves (medial axis on the backend), every
//! object voxel in the leaf set of its power label, then the coarser levels top down by
//! splitting those sets (see `divide.rs`), sized 1, B, B², … (or up to an exact budget), and
//! shrunk where another chain of spheres holds a sphere's farthest voxels (see `shrink.rs`).
use super::divide::divide;
use super::fit::units;
use super::lattice::{radius_of, Q};
use super::objects::Objects;
use super::progress::{Phase, Reporter};
use super::shrink::shrink;
use super::{grid_coords, leaf_fball, leaf_sphere, link};
use super::{BuildOptions, BuildStats, Sphere, Work};
use crate::backend::Backend;
use crate::error::Result;
use crate::medial::Ball;
use crate::volume::Grid;
use rayon::prelude::*;
use std::time::Instant;

/// Level sizes: 1, B, B², … up to an eighth of the `n` leaf sets; with a budget `k`, those below `k`, then `k`.
pub fn targets(n: usize, branch: usize, budget: Option<usize>) -> Vec<usize> {
    let cap = budget.map_or(n / 8, |k| k.min(n).saturating_sub(1));
    let mut t = Vec::new();
    let mut k = 1usize;
    while k <= cap.max(1) && k < n {
        t.push(k);
        k = k.saturating_mul(branch.max(2));
    }
    if let Some(b) = budget {
        if b < n && t.last() != Some(&b) {
            t.push(b);
        }
    }
    t
}

/// The levels of a tight tree, finest first.
pub(super) fn levels<B: Backend>(
    backend: &mut B,
    grid: &Grid,
    finest: &B::Field,
    opts: &BuildOptions,
    st: &mut BuildStats,
    rep: &mut Reporter,
) -> Result<(Vec<Work>, Objects)> {
    let d = grid.d();
    let t = Instant::now();
    let (labels, balls) = backend.medial_axis(finest, opts.border)?;
    st.medial_axis += t.elapsed();
    let owned = Objects::from_grid(grid);
    let objects = &owned;
    let dims = grid.dims().to_vec();
    // Every object voxel starts in the leaf set of its power label.
    let t = Instant::now();
    let lab = backend.labels_at(&labels, &objects.linear_indices())?;
    drop(labels);
    let set: Vec<u32> = lab
        .par_iter()
        .map(|&l| link::ball_of(&balls, l))
        .collect::<Result<_>>()?;
    drop(lab);
    let rdma = balls.len();
    let (set, balls) = cut_big_sets(objects, &dims, set, balls);
    st.linking += t.elapsed();
    let grids: Vec<Vec<u32>> = balls.iter().map(|b| grid_coords(&dims, b.index)).collect();
    let leaf_balls: Vec<_> = grids
        .iter()
        .zip(&balls)
        .map(|(g, b)| leaf_fball(g, b.r2 as i64))
        .collect();
    let leaves: Vec<Sphere> = grids
        .into_iter()
        .zip(&balls)
        .map(|(g, b)| leaf_sphere(g, b.r2 as i64, d))
        .collect();
    let copies = leaves.len() - rdma;
    let msg = if copies == 0 {
        format!("leaves: {} spheres (the RDMA of {dims:?})", leaves.len())
    } else {
        format!(
            "leaves: {} spheres (the RDMA of {dims:?}: {rdma} balls, {copies} copies for the \
             orthants of its biggest leaf sets)",
            leaves.len()
        )
    };
    rep.say(Phase::Leaves, 0, leaves.len(), 0.2, msg)?;

    let t = Instant::now();
    let units = units(objects, &set, &leaf_balls);
    let sizes = targets(units.len(), opts.branch, opts.max_spheres);
    rep.check()?;
    let token = rep.token();
    let cancelled = move || token.as_ref().is_some_and(|t| t.is_cancelled());
    let levels_to_divide = sizes.len().max(1);
    let moves = !opts.nested;
    let budget = opts.max_spheres;
    let mut snaps = divide(
        objects,
        &units,
        &sizes,
        moves,
        budget,
        &cancelled,
        &mut |i, n| {
            let frac = 0.2 + 0.3 * (i + 1) as f64 / levels_to_divide as f64;
            // A cancellation shows through `cancelled` and the check below.
            let _ = rep.say(
                Phase::Note,
                0,
                n,
                frac,
                format!("divided: {n} sets ({} of {levels_to_divide} levels)", i + 1),
            );
        },
    );
    drop(units);
    rep.check()?;
    let keep_leaves = opts.max_spheres.is_none_or(|k| k >= leaves.len());
    if !opts.nested {
        // (Nested spheres must hold their children's spheres, not only voxels.)
        shrink(
            objects,
            &mut snaps,
            &set,
            keep_leaves.then_some(&leaf_balls[..]),
        );
    }
    drop(set);
    let (mut balls, mut leaves, mut leaf_balls) = (balls, leaves, leaf_balls);
    if keep_leaves {
        if let Some(last) = snaps.last_mut() {
            let kept = merge_copies(&mut last.units, &balls, rdma);
            balls = kept.iter().map(|&u| balls[u]).collect();
            leaves = kept.iter().map(|&u| leaves[u].clone()).collect();
            leaf_balls = kept.iter().map(|&u| leaf_balls[u]).collect();
        }
    }
    st.fitting += t.elapsed();
    let mut levels: Vec<Work> = Vec::new();
    if keep_leaves {
        if let Some(last) = snaps.last() {
            for (p, us) in last.units.iter().enumerate() {
                for &u in us {
                    leaves[u as usize].parent = Some(p as u32);
                }
            }
        }
        levels.push(Work {
            scale: 1,
            dims: dims.clone(),
            balls,
            spheres: leaves,
            fballs: leaf_balls,
            exact: true,
        });
    }
    for (j, s) in snaps.iter().enumerate().rev() {
        let spheres = s
            .balls
            .iter()
            .enumerate()
            .map(|(i, b)| Sphere {
                center: (0..d).map(|a| b.c[a] as f64 / Q as f64).collect(),
                // One voxel (r2 = 0): 0.5 holds the same lattice point.
                radius: if b.r2 == 0 { 0.5 } else { radius_of(b.r2) },
                parent: (j > 0).then(|| s.parent[i]),
                grid: (0..d)
                    .map(|a| {
                        (b.c[a] as f64 / Q as f64)
                            .round()
                            .clamp(0.0, dims[a] as f64 - 1.0) as u32
                    })
                    .collect(),
                r2: 0,
                dag_parents: None,
            })
            .collect();
        let from_finest = snaps.len() - 1 - j + keep_leaves as usize;
        let frac = 0.5 + 0.4 * (snaps.len() - j) as f64 / snaps.len() as f64;
        let msg = format!("level {j}: {} spheres (fitted)", s.balls.len());
        rep.say(Phase::Fitting, from_finest, s.balls.len(), frac, msg)?;
        levels.push(Work {
            scale: 1,
            dims: dims.clone(),
            balls: Vec::new(),
            spheres,
            fballs: s.balls.clone(),
            exact: false,
        });
    }
    if opts.nested {
        nest(&mut levels);
    }
    Ok((levels, owned))
}

/// Makes every parent hold each child sphere (G2), finest level first: each parent moves to
/// the better of its fitted centre and an approximate smallest sphere around its children's
/// spheres, with the radius that holds them all.
fn nest(levels: &mut [Work]) {
    for li in 0..levels.len().saturating_sub(1) {
        let (fine, coarse) = levels.split_at_mut(li + 1);
        let (fine, coarse) = (&fine[li], &mut coarse[0]);
        let mut kids: Vec<Vec<([f64; 3], f64)>> = vec![Vec::new(); coarse.spheres.len()];
        for (s, b) in fine.spheres.iter().zip(&fine.fballs) {
            if let Some(p) = s.parent {
                let c = std::array::from_fn(|a| b.c[a] as f64);
                kids[p as usize].push((c, s.radius * Q as f64));
            }
        }
        let d = fine.dims.len();
        coarse
            .fballs
            .par_iter_mut()
            .zip(kids.par_iter())
            .for_each(|(pb, ks)| {
                if ks.is_empty() {
                    return;
                }
                let reach = |c: [f64; 3]| -> f64 {
                    ks.iter()
                        .map(|(k, r)| (0..3).map(|a| (c[a] - k[a]).powi(2)).sum::<f64>().sqrt() + r)
                        .fold(0.0, f64::max)
                };
                let c0: [f64; 3] = std::array::from_fn(|a| pb.c[a] as f64);
                // Bădoiu–Clarkson on the children's spheres: step towards the farthest far side.
                let mut c = c0;
                for it in 1..=64 {
                    let (k, r) = ks
                        .iter()
                        .max_by(|x, y| {
                            let e = |z: &([f64; 3], f64)| {
                                (0..3).map(|a| (c[a] - z.0[a]).powi(2)).sum::<f64>().sqrt() + z.1
                            };
                            e(x).total_cmp(&e(y))
                        })
                        .expect("children");
                    let dist = (0..3).map(|a| (k[a] - c[a]).powi(2)).sum::<f64>().sqrt();
                    let far: [f64; 3] = if dist > 0.0 {
                        std::array::from_fn(|a| k[a] + (k[a] - c[a]) / dist * r)
                    } else {
                        *k
                    };
                    for a in 0..d {
                        c[a] += (far[a] - c[a]) / (it as f64 + 1.0);
                    }
                }
                let c1: [i64; 3] =
                    std::array::from_fn(|a| if a < d { c[a].round() as i64 } else { 0 });
                let c1f: [f64; 3] = std::array::from_fn(|a| c1[a] as f64);
                let (best, r) = if reach(c1f) < reach(c0) {
                    (c1, reach(c1f))
                } else {
                    (pb.c, reach(c0))
                };
                pb.c = best;
                pb.r2 = (r * r).ceil() as i64 + 2;
            });
        for (s, b) in coarse.spheres.iter_mut().zip(&coarse.fballs) {
            s.radius = radius_of(b.r2);
            for a in 0..d {
                s.center[a] = b.c[a] as f64 / Q as f64;
            }
        }
    }
}

/// The copies of a cut leaf set (ids from `rdma` on, [`cut_big_sets`]) that ended under the
/// same finest sphere as the set's original or another of its copies, merged into the first
/// of them (the same ball under the same chain: a leaf of one finest sphere stands for all of
/// them): `units` (each finest sphere's leaves) renumbered; returns the kept leaves' old ids, in
/// order. A ball-like object, whose central set is cut but whose orthants stay together, keeps
/// its leaves as they were.
fn merge_copies(units: &mut [Vec<u32>], balls: &[Ball], rdma: usize) -> Vec<usize> {
    if balls.len() == rdma {
        return (0..rdma).collect();
    }
    // Each copy's original: the ball it copies (copies follow their originals).
    let mut origin: Vec<u32> = (0..balls.len() as u32).collect();
    let copied: std::collections::HashSet<Ball> = balls[rdma..].iter().copied().collect();
    let first: std::collections::HashMap<Ball, u32> = balls[..rdma]
        .iter()
        .enumerate()
        .filter(|(_, b)| copied.contains(b))
        .map(|(i, &b)| (b, i as u32))
        .collect();
    for (u, b) in balls.iter().enumerate().skip(rdma) {
        origin[u] = first[b];
    }
    let mut drop = vec![false; balls.len()];
    for us in units.iter_mut() {
        us.sort_unstable();
        let mut seen: Vec<u32> = Vec::new();
        us.retain(|&u| {
            let o = origin[u as usize];
            if seen.contains(&o) {
                drop[u as usize] = true;
                false
            } else {
                seen.push(o);
                true
            }
        });
    }
    let kept: Vec<usize> = (0..balls.len()).filter(|&u| !drop[u]).collect();
    let mut new_id = vec![u32::MAX; balls.len()];
    for (i, &u) in kept.iter().enumerate() {
        new_id[u] = i as u32;
    }
    for us in units.iter_mut() {
        for u in us.iter_mut() {
            *u = new_id[*u as usize];
        }
    }
    kept
}

/// A leaf set holding at least this share of the object's voxels is cut in orthants
/// ([`cut_big_sets`]). Only box-like objects have such sets: a rounded cube's central ball
/// labels a fifth of it, cubesphere-128's two largest sets 22 % and 13 %; bunny-128's largest
/// holds 3.5 %, spot-128's 1.5 %, dragon-128's 0.9 %. rounded-cube-50's 8-sphere level
/// 39.2 → 32.0 % excess, rounded-cube-20's 38.0 → 30.5 %, for 7 leaves more each. Cutting
/// every leaf set of a radius at least half the largest instead: ×1.02 more excess at 64 and
/// 512 spheres on 34 shapes (Al.100, the 64³ and 128³ gallery) and 30–45 % more leaves.
const BIG_SET: f64 = 0.05;

/// The leaf sets holding at least [`BIG_SET`] of the object, cut in the orthants about their
/// leaf ball's centre (a voxel on a centre plane goes to the lower side), each orthant a leaf
/// set of its own with a copy of the ball (so the leaves still reconstruct the object
/// exactly, G3). Why: every ancestor of a leaf holds the leaf's whole set (G2p), so one big set
/// ties a whole chain of coarse spheres to it: a box's central ball forces a sphere about the
/// box's centre at 8 spheres, where its octants want eight spheres that share the centre.
fn cut_big_sets(
    obj: &Objects,
    dims: &[usize],
    mut set: Vec<u32>,
    mut balls: Vec<Ball>,
) -> (Vec<u32>, Vec<Ball>) {
    let mut count = vec![0u64; balls.len()];
    for &l in &set {
        count[l as usize] += 1;
    }
    let at_least = (set.len() as f64 * BIG_SET).max(2.0);
    let big: Vec<usize> = (0..balls.len())
        .filter(|&l| count[l] as f64 >= at_least)
        .collect();
    if big.is_empty() {
        return (set, balls);
    }
    // Each big set's orthant ids: the set's own for the lowest orthant, new ones for the rest
    // in order of first voxel (row order: the same ids on every run).
    let centre: Vec<(usize, Vec<u32>)> = big
        .iter()
        .map(|&l| (l, grid_coords(dims, balls[l].index)))
        .collect();
    let mut ids: Vec<[u32; 8]> = vec![[u32::MAX; 8]; big.len()];
    for r in 0..obj.rows() {
        let (y, z) = obj.row_yz(r);
        for i in obj.row(r) {
            let Some(k) = centre.iter().position(|c| c.0 == set[i] as usize) else {
                continue;
            };
            let (l, g) = (&centre[k].0, &centre[k].1);
            let v = [obj.xs[i] as i64, y, z];
            let o = (0..g.len()).fold(0, |o, a| o | ((v[a] > g[a] as i64) as usize) << a);
            if o == 0 {
                continue;
            }
            if ids[k][o] == u32::MAX {
                ids[k][o] = balls.len() as u32;
                balls.push(balls[*l]);
            }
            set[i] = ids[k][o];
        }
    }
    (set, balls)
}

#[cfg(test)]
mod tests {
    use super::{cut_big_sets, merge_copies, Ball, BIG_SET};
    use crate::tree::objects::Objects;
    use crate::volume::Grid;
    use rand::{Rng, SeedableRng};

    /// Random objects labelled with random sets (a few big, the rest small): the big sets'
    /// voxels go to one id per orthant of their ball's centre (the lowest keeps the set's own
    /// id), each new id's ball a copy of the set's; every other voxel keeps its set.
    #[test]
    fn big_sets_are_cut_in_the_orthants_of_their_centre() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        for case in 0..60 {
            let d = rng.gen_range(1..=3);
            let dims: Vec<usize> = (0..d).map(|_| rng.gen_range(1..14)).collect();
            let p = rng.gen_range(0.3..1.0);
            let cells: usize = dims.iter().product();
            let data = (0..cells).map(|_| rng.gen_bool(p) as u8).collect();
            let grid = Grid::from_data(&dims, data).unwrap();
            let obj = Objects::from_grid(&grid);
            let n = obj.len();
            if n == 0 {
                continue;
            }
            let sets = rng.gen_range(1..40u32);
            let skew: f64 = rng.gen_range(0.0..4.0);
            let set: Vec<u32> = (0..n)
                .map(|_| ((rng.gen_range(0.0f64..1.0).powf(skew + 1.0)) * sets as f64) as u32)
                .collect();
            let cells = grid.len() as u32;
            let balls: Vec<Ball> = (0..sets)
                .map(|_| Ball {
                    index: rng.gen_range(0..cells),
                    r2: rng.gen_range(1..50),
                })
                .collect();
            let (cut, out) = cut_big_sets(&obj, &dims, set.clone(), balls.clone());
            assert_eq!(
                out[..balls.len()],
                balls[..],
                "case {case}: the balls before stay"
            );
            let mut count = vec![0usize; balls.len()];
            for &l in &set {
                count[l as usize] += 1;
            }
            let big = |l: u32| count[l as usize] as f64 >= (n as f64 * BIG_SET).max(2.0);
            let idx = obj.linear_indices();
            // Each new id: its set and orthant, one of each.
            let mut seen: std::collections::HashMap<u32, (u32, usize)> = Default::default();
            for i in 0..n {
                let (l, k) = (set[i], cut[i]);
                if !big(l) {
                    assert_eq!(k, l, "case {case}: a small set is left whole");
                    continue;
                }
                let v = grid.coords(idx[i] as usize);
                let g = grid.coords(balls[l as usize].index as usize);
                let o = (0..d).filter(|&a| v[a] > g[a]).fold(0, |o, a| o | 1 << a);
                if o == 0 {
                    assert_eq!(k, l, "case {case}: the lowest orthant keeps the set's id");
                } else {
                    assert!(k as usize >= balls.len(), "case {case}: a new id");
                    assert_eq!(out[k as usize], balls[l as usize], "case {case}: a copy");
                    let e = *seen.entry(k).or_insert((l, o));
                    assert_eq!(e, (l, o), "case {case}: one id per set and orthant");
                }
            }
            assert_eq!(
                out.len(),
                balls.len() + seen.len(),
                "case {case}: no unused copy"
            );
            let mut pairs: Vec<_> = seen.values().collect();
            pairs.sort();
            pairs.dedup();
            assert_eq!(
                pairs.len(),
                seen.len(),
                "case {case}: one id per set and orthant"
            );
        }
    }

    /// Random leaves and copies shared out among finest spheres: a copy under a sphere that
    /// already has its ball (the original or an earlier copy) is merged, every other leaf
    /// stays, and the renumbered lists name the same balls as before, each once per sphere.
    #[test]
    fn copies_under_one_sphere_are_merged() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for case in 0..200 {
            let rdma = rng.gen_range(1..30usize);
            let mut balls: Vec<Ball> = (0..rdma)
                .map(|i| Ball {
                    index: i as u32,
                    r2: rng.gen_range(1..9),
                })
                .collect();
            for _ in 0..rng.gen_range(0..12) {
                let o = rng.gen_range(0..rdma);
                balls.push(balls[o]);
            }
            let spheres = rng.gen_range(1..6);
            let mut units: Vec<Vec<u32>> = vec![Vec::new(); spheres];
            for u in 0..balls.len() {
                units[rng.gen_range(0..spheres)].push(u as u32);
            }
            let before = units.clone();
            let kept = merge_copies(&mut units, &balls, rdma);
            assert!(
                kept.windows(2).all(|w| w[0] < w[1]),
                "case {case}: in order"
            );
            assert!(
                (0..rdma).all(|u| kept.contains(&u)),
                "case {case}: originals stay"
            );
            let mut seen = 0;
            for (t, (us, was)) in units.iter().zip(&before).enumerate() {
                let now: Vec<Ball> = us.iter().map(|&u| balls[kept[u as usize]]).collect();
                let mut want: Vec<Ball> = was.iter().map(|&u| balls[u as usize]).collect();
                want.sort_unstable();
                want.dedup();
                let mut got = now.clone();
                got.sort_unstable();
                assert_eq!(
                    got, want,
                    "case {case}, sphere {t}: the same balls, once each"
                );
                assert_eq!(
                    got.len(),
                    now.len(),
                    "case {case}, sphere {t}: no ball twice"
                );
                seen += us.len();
            }
            assert_eq!(
                seen,
                kept.len(),
                "case {case}: every kept leaf under one sphere"
            );
        }
    }
}
