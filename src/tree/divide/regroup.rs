//! Moves out of the Lloyd minimum: the Lloyd rounds that end each cut stop in a local minimum
//! (a knotted tube held by spheres that straddle its turns, two lobes in one sphere). A move
//! drops one sibling (its sets go to the siblings that need to grow least to hold them), splits
//! the worst remaining one in two and runs the siblings' Lloyd rounds again; of the moves from
//! each sibling the best is kept, again and again, while the siblings' union excess falls
//! ([`relocate`]; the moves are chosen by the excess on sampled rows for big unions, and kept
//! only when the exact excess falls). Once every level is cut, the coarsest levels are moved
//! once more with the finished level below as their smallest pieces, so that each of its sets
//! stays inside one of theirs ([`regroup`]).
use super::{least_growth, refine, refit, split, stride, union_excess, Node, Snapshot, Units};
use crate::tree::fit::{Counts, Unit};
use crate::tree::lattice::FBall;
use crate::tree::objects::Objects;
use rayon::prelude::*;
use std::sync::Mutex;

/// Regroups every level of 2 to `max_k` spheres that has a finer level, finest first (a
/// coarser level is then regrouped from the sets just moved).
pub(super) fn regroup(
    obj: &Objects,
    units: &[Unit],
    snaps: &mut [Snapshot],
    max_k: usize,
    cancelled: &(dyn Fn() -> bool + Sync),
) {
    for l in (0..snaps.len().saturating_sub(1)).rev() {
        let k = snaps[l].balls.len();
        if !(2..=max_k).contains(&k) || cancelled() {
            continue;
        }
        let (coarse, fine) = snaps.split_at_mut(l + 1);
        let (coarse, fine) = (&mut coarse[l], &mut fine[0]);
        let atoms: Vec<Unit> = fine
            .units
            .par_iter()
            .zip(&fine.balls)
            .map(|(ids, &b)| Unit::union_of(units, ids, b))
            .collect();
        let atoms = Units {
            list: &atoms,
            counts: Counts::default(),
            fits: Mutex::default(),
        };
        // Each coarse set as the finer sets it is made of.
        let mut made_of: Vec<Vec<u32>> = vec![Vec::new(); k];
        for (a, &p) in fine.parent.iter().enumerate() {
            made_of[p as usize].push(a as u32);
        }
        // Siblings: the sets of one parent (all of them under a single root).
        let parent = |i: usize| coarse.parent.get(i).copied().unwrap_or(0);
        let mut groups: Vec<(u32, Vec<usize>)> = Vec::new();
        for i in 0..k {
            match groups.iter_mut().find(|g| g.0 == parent(i)) {
                Some(g) => g.1.push(i),
                None => groups.push((parent(i), vec![i])),
            }
        }
        for (anc, slots) in groups {
            // (Two siblings too: their union split from whole finer sets is not the cut the
            // division made from leaf sets.)
            if slots.len() < 2 || cancelled() {
                continue;
            }
            let nodes: Vec<Node> = slots
                .iter()
                .map(|&i| Node {
                    units: std::mem::take(&mut made_of[i]),
                    ball: coarse.balls[i],
                    own: coarse.balls[i].excess(obj),
                    anc,
                    split: None,
                    tried: false,
                    searched: true,
                })
                .collect();
            let (moved, changed) = relocate(obj, &atoms, nodes, super::MOVES, usize::MAX);
            if !changed {
                continue;
            }
            for (&i, n) in slots.iter().zip(moved) {
                coarse.balls[i] = n.ball;
                let mut leaf: Vec<u32> = n
                    .units
                    .iter()
                    .flat_map(|&a| fine.units[a as usize].iter().copied())
                    .collect();
                leaf.sort_unstable();
                coarse.units[i] = leaf;
                for &a in &n.units {
                    fine.parent[a as usize] = i as u32;
                }
            }
        }
    }
}

/// The siblings after the best of the moves from up to `tries` of them, `moves` times at most,
/// and whether any move was kept (only one that lowers their exact union excess is; the best
/// move is chosen by the excess on sampled rows for big unions).
pub(super) fn relocate(
    obj: &Objects,
    atoms: &Units,
    start: Vec<Node>,
    moves: usize,
    tries: usize,
) -> (Vec<Node>, bool) {
    let balls = |g: &[Node]| g.iter().map(|n| n.ball).collect::<Vec<FBall>>();
    let st = stride(obj, &balls(&start));
    let mut best = union_excess(obj, &balls(&start), st);
    // The exact excess of `cur`, once a sampled choice needs checking.
    let mut exact: Option<u64> = None;
    let mut cur = start;
    let mut changed = false;
    for _ in 0..moves {
        let pick: Vec<usize> = if tries >= cur.len() {
            (0..cur.len()).collect()
        } else {
            // The siblings whose sets the others need to grow least to hold.
            let mut order: Vec<(i64, usize)> = (0..cur.len())
                .into_par_iter()
                .map(|i| (growth(atoms, &cur, i), i))
                .collect();
            order.sort_unstable();
            let mut pick: Vec<usize> = order[..tries].iter().map(|t| t.1).collect();
            pick.sort_unstable();
            pick
        };
        let made: Vec<(u64, Vec<Node>)> = pick
            .into_par_iter()
            .filter_map(|i| {
                let g = drop_and_split(obj, atoms, &cur, i)?;
                Some((union_excess(obj, &balls(&g), st), g))
            })
            .collect();
        // The first try of the least excess, as in a sequential scan.
        let Some((e, g)) = made.into_iter().min_by_key(|t| t.0) else {
            break;
        };
        if e >= best {
            break;
        }
        // Sampled rows chose it; it is kept only if it lowers the exact excess too.
        if st > 1 {
            let now = *exact.get_or_insert_with(|| union_excess(obj, &balls(&cur), 1));
            let then = union_excess(obj, &balls(&g), 1);
            if then >= now {
                break;
            }
            exact = Some(then);
        }
        best = e;
        cur = g;
        changed = true;
    }
    (cur, changed)
}

/// How much (squared radius, 1/Q² units) some other sibling must grow to hold the worst-held
/// of sibling `i`'s sets.
fn growth(atoms: &Units, cur: &[Node], i: usize) -> i64 {
    cur[i]
        .units
        .iter()
        .map(|&a| {
            let p = &atoms[a as usize].pts;
            // (As in `least_growth`: a sibling that cannot beat the least so far is skipped.)
            cur.iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .fold(i64::MAX, |m, (_, n)| {
                    if p.first_d2(n.ball.c) - n.ball.r2 >= m {
                        m
                    } else {
                        m.min(n.growth(p))
                    }
                })
        })
        .max()
        .unwrap_or(0)
}

/// Sibling `i` dropped (its sets to the siblings that need to grow least to hold them), the
/// worst of the others split in two, and the Lloyd rounds.
fn drop_and_split(obj: &Objects, atoms: &Units, cur: &[Node], i: usize) -> Option<Vec<Node>> {
    let others: Vec<&Node> = cur
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, n)| n)
        .collect();
    let mut sets: Vec<Vec<u32>> = others.iter().map(|n| n.units.clone()).collect();
    for &a in &cur[i].units {
        let to = least_growth(&atoms[a as usize].pts, others.iter().copied().enumerate());
        sets[to].push(a);
    }
    let mut g: Vec<Node> = sets
        .into_par_iter()
        .zip(others.par_iter())
        .map(|(s, n)| refit(obj, atoms, s, n, cur.len()))
        .collect();
    let w = (0..g.len())
        .filter(|&j| g[j].units.len() > 1)
        .max_by_key(|&j| (g[j].own, std::cmp::Reverse(j)))?;
    let (mut a, mut b, _) = *split(obj, atoms, &g[w], true)?;
    a.anc = g[w].anc;
    b.anc = g[w].anc;
    g.swap_remove(w);
    g.push(a);
    g.push(b);
    g.sort_by_key(|n| n.units[0]);
    refine(obj, atoms, &mut g);
    g.sort_by_key(|n| n.units[0]);
    Some(g)
}

#[cfg(test)]
mod tests {
    use super::super::grain::{Grain, Rule};
    use super::super::{divide, divide_in, Snapshot};
    use super::relocate;
    use crate::tree::fit::units;
    use crate::tree::lattice::{dist2, union_counts, FBall, Q};
    use crate::tree::objects::Objects;
    use crate::volume::Grid;
    use std::sync::Mutex;

    /// A shape of a few random balls in a 28³ grid, its voxels in leaf sets of 4³ blocks (each
    /// held by a ball around its block), and the leaf set of each voxel in object order.
    fn shape(seed: u64) -> (Objects, Vec<u32>, Vec<FBall>) {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut next = |m: u64| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s % m
        };
        let balls: Vec<([i64; 3], i64)> = (0..3 + next(4))
            .map(|_| {
                let c = [0; 3].map(|_: i64| 6 + next(16) as i64);
                (c, (2 + next(5) as i64).pow(2))
            })
            .collect();
        let grid = Grid::from_fn(&[28, 28, 28], |v| {
            let v = v.map(|x| x as i64);
            balls
                .iter()
                .any(|&(c, r2)| (0..3).map(|a| (v[a] - c[a]).pow(2)).sum::<i64>() <= r2)
        })
        .unwrap();
        let obj = Objects::from_grid(&grid);
        let block = |x: i64, y: i64, z: i64| (x / 4 + 7 * (y / 4) + 49 * (z / 4)) as u32;
        let mut leaf_of = Vec::new();
        for r in 0..obj.rows() {
            let (y, z) = obj.row_yz(r);
            for i in obj.row(r) {
                leaf_of.push(block(obj.xs[i] as i64, y, z));
            }
        }
        // Block centres (1/Q voxel) and the squared reach of their corners.
        let leaf_balls: Vec<FBall> = (0..343u32)
            .map(|b| {
                let (x, y, z) = (b % 7, b / 7 % 7, b / 49);
                FBall {
                    c: [x, y, z].map(|a| (4 * a as i64) * Q + 3 * Q / 2),
                    r2: 3 * (3 * Q / 2).pow(2),
                }
            })
            .collect();
        // Leaf sets numbered by first appearance, without the empty blocks.
        let mut id = vec![u32::MAX; 343];
        let mut used = Vec::new();
        for l in &mut leaf_of {
            if id[*l as usize] == u32::MAX {
                id[*l as usize] = used.len() as u32;
                used.push(leaf_balls[*l as usize]);
            }
            *l = id[*l as usize];
        }
        (obj, leaf_of, used)
    }

    /// Every level a partition of the leaf sets into non-empty sets, each set the union of its
    /// children's (the finer level's sets whose parent it is), every voxel in its set's sphere.
    fn check_levels(obj: &Objects, leaf_of: &[u32], n: usize, snaps: &[Snapshot], what: &str) {
        for (l, s) in snaps.iter().enumerate() {
            assert_eq!(s.units.len(), s.balls.len(), "{what} level {l}");
            let mut seen = vec![false; n];
            let mut set_of = vec![0usize; n];
            for (i, set) in s.units.iter().enumerate() {
                assert!(!set.is_empty(), "{what} level {l}: an empty set");
                for &u in set {
                    assert!(!seen[u as usize], "{what} level {l}: leaf set twice");
                    seen[u as usize] = true;
                    set_of[u as usize] = i;
                }
            }
            assert!(seen.iter().all(|&b| b), "{what} level {l}: leaf set lost");
            if let Some(f) = snaps.get(l + 1) {
                assert_eq!(f.parent.len(), f.units.len(), "{what} level {}", l + 1);
                let mut union: Vec<Vec<u32>> = vec![Vec::new(); s.units.len()];
                for (j, set) in f.units.iter().enumerate() {
                    union[f.parent[j] as usize].extend(set);
                }
                for (i, mut u) in union.into_iter().enumerate() {
                    u.sort_unstable();
                    let mut own = s.units[i].clone();
                    own.sort_unstable();
                    assert_eq!(u, own, "{what} level {l} set {i}: not its children's union");
                }
            }
            let mut k = 0;
            for r in 0..obj.rows() {
                let (y, z) = obj.row_yz(r);
                for i in obj.row(r) {
                    let b = s.balls[set_of[leaf_of[k] as usize]];
                    let v = [obj.xs[i] as i64, y, z];
                    assert!(dist2(v, b.c) <= b.r2, "{what} level {l}: voxel outside");
                    k += 1;
                }
            }
        }
    }

    fn excess(obj: &Objects, balls: &[FBall]) -> u64 {
        let (lat, inobj) = union_counts(obj, balls);
        lat - inobj
    }

    #[test]
    fn moves_keep_the_levels_refining_and_covering_and_never_loosen_the_roots_children() {
        let mut better = 0;
        for seed in 1..=12 {
            let (obj, leaf_of, leaf_balls) = shape(seed);
            let us = units(&obj, &leaf_of, &leaf_balls);
            let n = us.len();
            let run =
                |t: &[usize], moves| divide(&obj, &us, t, moves, None, &|| false, &mut |_, _| {});
            let (with, without) = (run(&[1, 8, 64], true), run(&[1, 8, 64], false));
            check_levels(&obj, &leaf_of, n, &with, &format!("seed {seed}"));
            check_levels(
                &obj,
                &leaf_of,
                n,
                &without,
                &format!("seed {seed} no moves"),
            );
            // The root's children are cut the same way with and without the moves, which are
            // kept only when they lower their union excess.
            if with.len() > 1 && without.len() > 1 {
                let (a, b) = (
                    excess(&obj, &with[1].balls),
                    excess(&obj, &without[1].balls),
                );
                assert!(
                    a <= b,
                    "seed {seed}: 8 spheres {a} with the moves, {b} without"
                );
                better += usize::from(a < b);
                // A budget of 8 gets the same level (regrouped from a finer level cut for it).
                let budget = run(&[1, 8], true);
                assert_eq!(budget.len(), 2, "seed {seed}: the finer level is dropped");
                assert_eq!(budget[1].balls, with[1].balls, "seed {seed}: budget of 8");
                assert_eq!(budget[1].units, with[1].units, "seed {seed}: budget of 8");
            }
        }
        assert!(better > 0, "the moves never lowered the excess");
    }

    /// Levels divided in groups of leaf sets (rules that group these small shapes' leaf sets,
    /// on one grid or on two) still partition the leaf sets, refine each other, cover every
    /// voxel and have the sizes asked for (the regroup's hidden finer level too); the groups
    /// nest from grid to grid, each group's ball holds its voxels and its seed is its largest
    /// leaf ball.
    #[test]
    fn grouped_leaf_sets_keep_the_levels_refining_and_covering() {
        let rules = [(2, 8), (2, 2)].map(|(per_sphere, min_pieces)| Rule {
            per_sphere,
            min_pieces,
        });
        let (mut grouped, mut regridded) = (0, 0);
        for seed in 1..=12 {
            let (obj, leaf_of, mut leaf_balls) = shape(seed);
            // Leaf balls of several sizes (each still holds its block), so that a group's
            // largest one is a choice.
            for (l, b) in leaf_balls.iter_mut().enumerate() {
                b.r2 += (l as i64 * 7 % 5) * Q * Q;
            }
            let us = units(&obj, &leaf_of, &leaf_balls);
            let n = us.len();
            let targets = [1, 4, 16];
            for rule in rules {
                let grains: Vec<Grain> = targets
                    .iter()
                    .map(|&k| Grain::for_level(&us, k, rule))
                    .collect();
                grouped += grains.iter().filter(|g| g.groups().is_some()).count();
                regridded += grains
                    .windows(2)
                    .filter(|w| w[0].grid().is_some() && w[1].grid().is_some())
                    .filter(|w| w[0].grid() != w[1].grid())
                    .count();
                for (g, &k) in grains.iter().zip(&targets) {
                    let Some(m) = g.groups() else { continue };
                    let need = (k * rule.per_sphere).max(rule.min_pieces);
                    assert!(m >= need && m < n, "seed {seed}: {m} groups for {k}");
                    // Each group's leaf sets, its ball holding every voxel of them, its seed.
                    let mut seen = vec![false; n];
                    for p in 0..m as u32 {
                        let leaf = g.leaves_of(&[p]);
                        assert_eq!(g.pieces_of(&leaf), vec![p], "seed {seed}: group {p}");
                        for &l in &leaf {
                            assert!(!seen[l as usize], "seed {seed}: leaf set {l} twice");
                            seen[l as usize] = true;
                        }
                        let u = &g.units(&us)[p as usize];
                        let top = leaf.iter().map(|&l| us[l as usize].ball.r2).max().unwrap();
                        let first = leaf.iter().find(|&&l| us[l as usize].ball.r2 == top);
                        let want = us[*first.unwrap() as usize].ball;
                        assert_eq!(u.seed, want, "seed {seed}: group {p}'s seed");
                        let mut k = 0;
                        for r in 0..obj.rows() {
                            let (y, z) = obj.row_yz(r);
                            for i in obj.row(r) {
                                if leaf.contains(&leaf_of[k]) {
                                    let v = [obj.xs[i] as i64, y, z];
                                    let b = u.ball;
                                    assert!(dist2(v, b.c) <= b.r2, "seed {seed}: {v:?}");
                                }
                                k += 1;
                            }
                        }
                    }
                    assert!(
                        seen.iter().all(|&b| b),
                        "seed {seed}: a leaf set in no group"
                    );
                }
                // A coarser level's groups are whole groups of every finer level.
                for w in grains.windows(2) {
                    for p in 0..w[0].groups().unwrap_or(n) as u32 {
                        let leaf = w[0].leaves_of(&[p]);
                        assert_eq!(w[1].leaves_of(&w[1].pieces_of(&leaf)), leaf, "seed {seed}");
                    }
                }
                let run = |t: &[usize], moves| {
                    divide_in(&obj, &us, t, moves, None, rule, &|| false, &mut |_, _| {})
                };
                for moves in [true, false] {
                    let snaps = run(&targets, moves);
                    let sizes: Vec<usize> = snaps.iter().map(|s| s.balls.len()).collect();
                    assert_eq!(sizes, targets, "seed {seed} moves {moves}");
                    check_levels(&obj, &leaf_of, n, &snaps, &format!("seed {seed} grouped"));
                }
                // A budget of 4 cuts a finer level for the regroup and drops it.
                let snaps = run(&[1, 4], true);
                let sizes: Vec<usize> = snaps.iter().map(|s| s.balls.len()).collect();
                assert_eq!(sizes, [1, 4], "seed {seed}: budget of 4");
                check_levels(&obj, &leaf_of, n, &snaps, &format!("seed {seed} budget"));
            }
        }
        assert!(
            grouped > 24,
            "{grouped} levels grouped: the test decides nothing"
        );
        assert!(regridded > 0, "no level changed from one grid to another");
    }

    #[test]
    fn a_move_is_kept_only_when_it_lowers_the_union_excess() {
        use super::super::{Node, Units};
        use crate::tree::fit::Counts;
        let (mut kept, mut tried) = (0, 0);
        for seed in 1..=12 {
            let (obj, leaf_of, leaf_balls) = shape(seed);
            let us = units(&obj, &leaf_of, &leaf_balls);
            let snaps = divide(&obj, &us, &[1, 8], false, None, &|| false, &mut |_, _| {});
            let Some(level) = snaps.get(1).filter(|s| s.balls.len() >= 3) else {
                continue;
            };
            let units = Units {
                list: &us,
                counts: Counts::default(),
                fits: Mutex::default(),
            };
            let start: Vec<Node> = level
                .units
                .iter()
                .zip(&level.balls)
                .map(|(set, &ball)| Node {
                    units: set.clone(),
                    ball,
                    own: ball.excess(&obj),
                    anc: 0,
                    split: None,
                    tried: false,
                    searched: true,
                })
                .collect();
            let before = excess(&obj, &level.balls);
            for tries in [usize::MAX, 2] {
                let (g, changed) = relocate(&obj, &units, start.clone(), 3, tries);
                let after = excess(&obj, &g.iter().map(|n| n.ball).collect::<Vec<_>>());
                tried += 1;
                if changed {
                    kept += 1;
                    assert!(
                        after < before,
                        "seed {seed}: kept a move to {after} from {before}"
                    );
                    assert_eq!(g.len(), start.len(), "seed {seed}: as many spheres");
                } else {
                    let same = g.iter().zip(&start).all(|(a, b)| a.units == b.units);
                    assert!(
                        same && g.len() == start.len(),
                        "seed {seed}: changed, not said"
                    );
                }
            }
        }
        assert!(
            kept > 0 && kept < tried,
            "kept {kept} of {tried}: the test decides nothing"
        );
    }
}
