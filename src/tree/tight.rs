//! The tight tree: the exact RDMA of the input as leaves (medial axis on the backend), every
//! object voxel in the leaf set of its power label, then the coarser levels top down by
//! splitting those sets (see `divide.rs`), sized 1, B, B², … (or up to an exact budget), and
//! shrunk where another chain of spheres holds a sphere's farthest voxels (see `shrink.rs`).
use super::divide::{divide, Snapshot, REGROUP};
use super::fit::units;
use super::lattice::{radius_of, union_counts, Q};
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
    let (set, balls) = if opts.nested {
        // (A nested parent holds each child's whole ball: a copy under each of several
        // parents only spreads the ball over more of them.)
        (set, balls)
    } else {
        cut_big_sets(objects, &dims, set, balls, opts.max_spheres)
    };
    st.linking += t.elapsed();
    let grids: Vec<Vec<u32>> = balls.iter().map(|b| grid_coords(&dims, b.index)).collect();
    let leaf_balls: Vec<_> = grids
        .iter()
        .zip(&balls)
        .map(|(g, b)| leaf_fball(g, b.r2 as i64))
        .collect();
    let mut leaves: Vec<Sphere> = grids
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
    let keep_leaves = opts.max_spheres.is_none_or(|k| k >= leaves.len());
    let fitted = |sizes: &[usize], after: &mut dyn FnMut(usize, usize)| {
        let mut snaps = divide(objects, &units, sizes, moves, budget, &cancelled, after);
        if !opts.nested {
            // (Nested spheres must hold their children's spheres, not only voxels.)
            shrink(
                objects,
                &mut snaps,
                &set,
                keep_leaves.then_some(&leaf_balls[..]),
            );
        }
        snaps
    };
    let mut snaps = fitted(&sizes, &mut |i, n| {
        let frac = 0.2 + 0.3 * (i + 1) as f64 / levels_to_divide as f64;
        // A cancellation shows through `cancelled` and the check below.
        let _ = rep.say(
            Phase::Note,
            0,
            n,
            frac,
            format!("divided: {n} sets ({} of {levels_to_divide} levels)", i + 1),
        );
    });
    rep.check()?;
    // A budget just above a level that is moved once more as unions of the level below it
    // (`REGROUP`: 9 to 15 spheres after a level of 8) leaves that level few unions to move:
    // balls:48 `--max-spheres 9` had its 8 spheres at 108.6 % and its 9 at 102.3 %, where a
    // budget of 8 gets 92.2 %. The tree of the level below alone is made too, and kept when
    // its finest level holds no more excess, so a budget there never does worse than it.
    if let [.., p, t] = sizes[..] {
        if moves && !keep_leaves && (2..=REGROUP).contains(&p) && t < 2 * p && budget == Some(t) {
            let alt = fitted(&sizes[..sizes.len() - 1], &mut |_, _| {});
            rep.check()?;
            let excess = |s: &[Snapshot]| {
                s.last().map_or(u64::MAX, |l| {
                    let (lat, inobj) = union_counts(objects, &l.balls);
                    lat - inobj
                })
            };
            let (ea, es) = (excess(&alt), excess(&snaps));
            if ea <= es {
                let pc = |e: u64| 100.0 * e as f64 / objects.len().max(1) as f64;
                rep.note(format!(
                    "level of {t} spheres left out: {:.3} % excess, no less than the {:.3} % of \
                     the level of {p} of a tree built without it",
                    pc(es),
                    pc(ea)
                ))?;
                snaps = alt;
            }
        }
    }
    drop(units);
    drop(set);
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

/// A leaf set holding at least this share of the object's voxels is cut in orthants
/// ([`cut_big_sets`]). Only box-like objects have such sets: a rounded cube's central ball
/// labels a fifth of it, cubesphere-128's two largest sets 22 % and 13 %; bunny-128's largest
/// holds 3.5 %, spot-128's 1.5 %, dragon-128's 0.9 %. rounded-cube-50's 8-sphere level
/// 39.2 → 32.0 % excess, rounded-cube-20's 38.0 → 30.5 %, for 7 leaves more each. Cutting
/// every leaf set of a radius at least half the largest instead: ×1.02 more excess at 64 and
/// 512 spheres on 34 shapes (Al.100, the 64³ and 128³ gallery) and 30–45 % more leaves.
const BIG_SET: f64 = 0.05;

/// Leaf sets of fewer voxels are never cut (on a small object every set would be).
const BIG_SET_MIN: u64 = 1024;

/// The leaf sets holding at least [`BIG_SET`] of the object (and [`BIG_SET_MIN`] voxels), cut
/// in the orthants about their leaf ball's centre (a voxel on a centre plane goes to the lower
/// side), each orthant a leaf set of its own with a copy of the ball (so the leaves still
/// reconstruct the object exactly, G3): the lowest orthant that holds voxels keeps the set's
/// id, the others take new ones, set by set and orthant by orthant (the same ids on every
/// run). Why: every
/// ancestor of a leaf holds the leaf's whole set (G2p), so one big set ties a whole chain of
/// coarse spheres to it: a box's central ball forces a sphere about the box's centre at 8
/// spheres, where its octants want eight spheres that share the centre. Copies that end under
/// one parent are merged again ([`super::budget::merge_twins`]). Nothing is cut when a budget
/// `k` could then no longer keep the exact leaves (at least as many as the balls, fewer than
/// the balls and the most copies).
fn cut_big_sets(
    obj: &Objects,
    dims: &[usize],
    mut set: Vec<u32>,
    mut balls: Vec<Ball>,
    budget: Option<usize>,
) -> (Vec<u32>, Vec<Ball>) {
    let mut count = vec![0u64; balls.len()];
    for &l in &set {
        count[l as usize] += 1;
    }
    let at_least = ((set.len() as f64 * BIG_SET).ceil() as u64).max(BIG_SET_MIN);
    let big: Vec<usize> = (0..balls.len()).filter(|&l| count[l] >= at_least).collect();
    let orthants = 1usize << dims.len();
    let most = balls.len() + big.len() * (orthants - 1);
    if big.is_empty() || budget.is_some_and(|k| k >= balls.len() && k < most) {
        return (set, balls);
    }
    // Each big set's position in `big`, and each voxel's orthant about that set's centre.
    let mut slot = vec![u32::MAX; balls.len()];
    for (k, &l) in big.iter().enumerate() {
        slot[l] = k as u32;
    }
    let centres: Vec<Vec<u32>> = big
        .iter()
        .map(|&l| grid_coords(dims, balls[l].index))
        .collect();
    let mut orthant: Vec<u8> = vec![0; set.len()];
    let mut held = vec![[0u64; 8]; big.len()];
    for r in 0..obj.rows() {
        let (y, z) = obj.row_yz(r);
        for i in obj.row(r) {
            let k = slot[set[i] as usize];
            if k == u32::MAX {
                continue;
            }
            let g = &centres[k as usize];
            let v = [obj.xs[i] as i64, y, z];
            let o = (0..g.len()).fold(0, |o, a| o | ((v[a] > g[a] as i64) as usize) << a);
            orthant[i] = o as u8;
            held[k as usize][o] += 1;
        }
    }
    // The ids: the set's own for its lowest orthant that holds voxels, new ones for the rest.
    let mut ids = vec![[u32::MAX; 8]; big.len()];
    for (k, &l) in big.iter().enumerate() {
        let mut own = true;
        for o in 0..orthants {
            if held[k][o] == 0 {
                continue;
            }
            ids[k][o] = if own {
                l as u32
            } else {
                balls.push(balls[l]);
                (balls.len() - 1) as u32
            };
            own = false;
        }
    }
    for (i, l) in set.iter_mut().enumerate() {
        let k = slot[*l as usize];
        if k != u32::MAX {
            *l = ids[k as usize][orthant[i] as usize];
        }
    }
    (set, balls)
}

#[cfg(test)]
mod tests {
    use super::{cut_big_sets, Ball, BIG_SET, BIG_SET_MIN};
    use crate::tree::objects::Objects;
    use crate::volume::Grid;
    use rand::{Rng, SeedableRng};

    /// Random objects labelled with random sets (a few big, the rest small): the big sets'
    /// voxels go to one id per orthant of their ball's centre (the lowest orthant that holds
    /// voxels keeps the set's id), each new id's ball a copy of the set's; every other voxel
    /// keeps its set; a budget that the copies could push past the leaves cuts nothing.
    #[test]
    fn big_sets_are_cut_in_the_orthants_of_their_centre() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        let mut cut_some = 0;
        for case in 0..80 {
            let d = rng.gen_range(1..=3);
            let side = [0, 4096, 400, 64][d];
            let dims: Vec<usize> = (0..d).map(|_| rng.gen_range(1..side)).collect();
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
            let balls: Vec<Ball> = (0..sets)
                .map(|_| Ball {
                    index: rng.gen_range(0..cells as u32),
                    r2: rng.gen_range(1..50),
                })
                .collect();
            let mut count = vec![0u64; balls.len()];
            for &l in &set {
                count[l as usize] += 1;
            }
            let at_least = ((n as f64 * BIG_SET).ceil() as u64).max(BIG_SET_MIN);
            let big = |l: u32| count[l as usize] >= at_least;
            let nbig = (0..sets).filter(|&l| big(l)).count();
            let most = balls.len() + nbig * ((1 << d) - 1);
            // A budget between the balls and the most leaves the copies could make: no cut.
            if nbig > 0 {
                let k = rng.gen_range(balls.len()..most);
                let (same, out) = cut_big_sets(&obj, &dims, set.clone(), balls.clone(), Some(k));
                assert!(
                    same == set && out == balls,
                    "case {case}: cut under budget {k}"
                );
            }
            let budget = [None, Some(most), Some(balls.len() - 1)][rng.gen_range(0..3)];
            let (cut, out) = cut_big_sets(&obj, &dims, set.clone(), balls.clone(), budget);
            assert_eq!(
                out[..balls.len()],
                balls[..],
                "case {case}: the balls before stay"
            );
            cut_some += (out.len() > balls.len()) as usize;
            let idx = obj.linear_indices();
            let orthant = |i: usize, l: u32| {
                let v = grid.coords(idx[i] as usize);
                let g = grid.coords(balls[l as usize].index as usize);
                (0..d).filter(|&a| v[a] > g[a]).fold(0, |o, a| o | 1 << a)
            };
            // The lowest orthant holding voxels of each big set.
            let mut lowest = vec![usize::MAX; balls.len()];
            for i in 0..n {
                if big(set[i]) {
                    let l = set[i] as usize;
                    lowest[l] = lowest[l].min(orthant(i, set[i]));
                }
            }
            let mut seen: std::collections::HashMap<u32, (u32, usize)> = Default::default();
            for i in 0..n {
                let (l, k) = (set[i], cut[i]);
                if !big(l) {
                    assert_eq!(k, l, "case {case}: a small set is left whole");
                    continue;
                }
                let o = orthant(i, l);
                if o == lowest[l as usize] {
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
        assert!(cut_some > 10, "only {cut_some} cases cut a set");
    }
}
