//! Moves out of the Lloyd minimum: the Lloyd rounds that end each cut stop in a local minimum
//! (a knotted tube held by spheres that straddle its turns, two lobes in one sphere). A move
//! drops one sibling (its sets go to the siblings that need to grow least to hold them), splits
//! the worst remaining one in two and runs the siblings' Lloyd rounds again; of the moves from
//! each sibling the best is kept, again and again, while the siblings' union excess falls
//! ([`relocate`]). Once every level is cut, the coarsest levels are moved once more with the
//! finished level below as their smallest pieces, so that it stays nested in them ([`regroup`]).
use super::{make, refine, split, union_excess, Node, Snapshot, Units};
use crate::tree::fit::{max_dist2, Counts, Unit};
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
            let Some(moved) = relocate(obj, &atoms, nodes, super::MOVES) else {
                continue;
            };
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

/// The siblings after the best moves, or `None` when no move lowers their union excess.
pub(super) fn relocate(
    obj: &Objects,
    atoms: &Units,
    start: Vec<Node>,
    moves: usize,
) -> Option<Vec<Node>> {
    let balls = |g: &[Node]| g.iter().map(|n| n.ball).collect::<Vec<FBall>>();
    let mut best = union_excess(obj, &balls(&start));
    let mut cur = start;
    let mut changed = false;
    for _ in 0..moves {
        let tries: Vec<(u64, Vec<Node>)> = (0..cur.len())
            .into_par_iter()
            .filter_map(|i| {
                let g = drop_and_split(obj, atoms, &cur, i)?;
                Some((union_excess(obj, &balls(&g)), g))
            })
            .collect();
        // The first try of the least excess, as in a sequential scan.
        let Some((e, g)) = tries.into_iter().min_by_key(|t| t.0) else {
            break;
        };
        if e >= best {
            break;
        }
        best = e;
        cur = g;
        changed = true;
    }
    changed.then_some(cur)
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
        let p = &atoms[a as usize].pts;
        let cost = |n: &Node| max_dist2(p, n.ball.c) - n.ball.r2;
        let mut to = (cost(others[0]), 0);
        for (h, n) in others.iter().enumerate().skip(1) {
            let c = cost(n);
            if c < to.0 {
                to = (c, h);
            }
        }
        sets[to.1].push(a);
    }
    let mut g: Vec<Node> = sets
        .into_par_iter()
        .zip(others.par_iter())
        .map(|(mut s, n)| {
            s.sort_unstable();
            if s == n.units {
                Node {
                    split: None,
                    tried: false,
                    ..(*n).clone()
                }
            } else {
                make(obj, atoms, s, n.anc, true)
            }
        })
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
