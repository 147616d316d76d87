//! Shrinking the fitted levels after the division. A sphere must hold only the object voxels
//! whose chain of spheres (G2p) passes through it; a voxel that another chain also holds can be
//! handed to that chain, and the sphere shrinks to the farthest voxel it keeps. Each voxel
//! keeps one chain that holds it, so every level still covers every voxel (G1) and every voxel
//! has a chain (G2p); centres stay and radii only go down.
use super::divide::Snapshot;
use super::lattice::{dist2, isqrt, FBall, Q};
use super::objects::Objects;
use rayon::prelude::*;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// The levels of `snaps` (coarsest first) shrunk, finest fitted level first (the root holds
/// every voxel and stays). Object voxel `v` (in `obj` order) is in leaf set `leaf_of[v]`, whose
/// leaf ball holds it. With `leaves` (the leaf balls, when the tree keeps them) a chain ends in
/// a leaf that holds the voxel, a child of the chain's finest fitted sphere; without, at the
/// finest fitted level. Returns each voxel's chain, by its finest fitted sphere.
pub(super) fn shrink(
    obj: &Objects,
    snaps: &mut [Snapshot],
    leaf_of: &[u32],
    leaves: Option<&[FBall]>,
) -> Vec<u32> {
    let fine = match snaps.len() {
        0 => return Vec::new(),
        n => n - 1,
    };
    let nf = snaps[fine].balls.len();
    // anc[l][t]: the sphere of level l above finest sphere t.
    let mut anc: Vec<Vec<u32>> = vec![Vec::new(); fine + 1];
    anc[fine] = (0..nf as u32).collect();
    for l in (0..fine).rev() {
        anc[l] = anc[l + 1]
            .iter()
            .map(|&t| snaps[l + 1].parent[t as usize])
            .collect();
    }
    let units = leaf_of.iter().max().map_or(0, |&m| m as usize + 1);
    let mut owner = vec![0u32; units];
    for (t, us) in snaps[fine].units.iter().enumerate() {
        for &u in us {
            owner[u as usize] = t as u32;
        }
    }
    // The voxels' coordinates (grid extents fit in 16 bits).
    let mut xyz: Vec<[u16; 3]> = Vec::with_capacity(obj.len());
    for r in 0..obj.rows() {
        let (y, z) = obj.row_yz(r);
        xyz.extend(obj.xs[obj.row(r)].iter().map(|&x| [x, y as u16, z as u16]));
    }
    let at = |v: u32| xyz[v as usize].map(i64::from);
    // Each voxel's chain, by its finest fitted sphere: first the one of its leaf set.
    let mut chain: Vec<u32> = leaf_of.iter().map(|&u| owner[u as usize]).collect();
    // Cells of a third of the mean radius: few spheres per voxel's query.
    let index = Index::new(&snaps[fine].balls, obj.d, obj.len(), 1.0 / 3.0);
    for l in (1..=fine).rev() {
        let n = snaps[l].balls.len();
        let mut held = by_sphere(&chain, &anc[l], n);
        // Spheres that share no lattice point cannot hand voxels to each other: a round of
        // them runs side by side with the same result as one after another. Rounds by
        // greedy colouring, largest spheres first.
        for round in rounds(&snaps[l].balls, obj.d, obj.len()) {
            let state = Chains {
                snaps,
                anc: &anc,
                leaves,
                index: &index,
            };
            let plans: Vec<(Option<i64>, Vec<(u32, u32)>)> = round
                .par_iter()
                .map(|&s| {
                    let c = state.snaps[l].balls[s as usize].c;
                    let held = &held[s as usize];
                    let other = |v| state.other(at(v), l, s);
                    if held.len() >= SPREAD {
                        spread(held, c, &at, other)
                    } else {
                        hand_on(held, c, &at, other)
                    }
                })
                .collect();
            for (&s, (r2, moves)) in round.iter().zip(plans) {
                if let Some(r2) = r2 {
                    let b = &mut snaps[l].balls[s as usize];
                    debug_assert!(r2 <= b.r2);
                    b.r2 = b.r2.min(r2);
                }
                for (v, t) in moves {
                    chain[v as usize] = t;
                    // Its sphere of this level keeps it (or, visited already, holds it).
                    held[anc[l][t as usize] as usize].push(v);
                }
            }
        }
    }
    chain
}

/// What one sphere at `c` holding the voxels `held` does: its voxels farthest first (ties by
/// voxel order: a heap, as only the voxels beyond the new radius are visited) go to the chain
/// `other` gives them, until one has none; that one and the nearer ones stay (the nearest
/// always does: the sphere keeps one). Returns the new squared radius (none when it holds
/// nothing) and the moves (voxel, finest sphere of its new chain).
fn hand_on(
    held: &[u32],
    c: [i64; 3],
    at: &impl Fn(u32) -> [i64; 3],
    other: impl Fn(u32) -> Option<u32>,
) -> (Option<i64>, Vec<(u32, u32)>) {
    let mut heap: BinaryHeap<(i64, Reverse<u32>)> = held
        .iter()
        .map(|&v| (dist2(at(v), c), Reverse(v)))
        .collect();
    let mut moves = Vec::new();
    while let Some((d, Reverse(v))) = heap.pop() {
        if heap.is_empty() {
            return (Some(d), moves);
        }
        match other(v) {
            Some(t) => moves.push((v, t)),
            None => return (Some(d), moves),
        }
    }
    (None, moves)
}

/// A sphere holding at least this many voxels hands them on in parallel ([`spread`]): voxels
/// handed on pile up in a few spheres (bunny-256's 4096-sphere level: up to 72 000 in one, most
/// of them handed on again), which would otherwise run alone at the end of their round.
const SPREAD: usize = 4096;

/// Voxels handed on per parallel batch in [`spread`] (the work past the first voxel kept is
/// thrown away: at most one batch).
const BATCH: usize = 2048;

/// [`hand_on`], the same answer, with `other` asked for a batch of voxels at a time in
/// parallel: it depends only on the other spheres, which this sphere's moves do not change
/// (they are applied after its round). `held` has distinct voxels (the sort leaves no ties).
fn spread(
    held: &[u32],
    c: [i64; 3],
    at: &(impl Fn(u32) -> [i64; 3] + Sync),
    other: impl Fn(u32) -> Option<u32> + Sync,
) -> (Option<i64>, Vec<(u32, u32)>) {
    let mut order: Vec<(Reverse<i64>, u32)> = held
        .par_iter()
        .map(|&v| (Reverse(dist2(at(v), c)), v))
        .collect();
    // Farthest first, ties by voxel order: the nearest voxel, the last, always stays.
    let Some(nearest) = order.iter().copied().max() else {
        return (None, Vec::new());
    };
    let mut moves = Vec::new();
    let mut rest = &mut order[..];
    loop {
        // The next batch in order, found without sorting the rest (most spheres stop early).
        if rest.len() > BATCH {
            rest.select_nth_unstable(BATCH);
        }
        let (batch, after) = rest.split_at_mut(BATCH.min(rest.len()));
        batch.sort_unstable();
        let found: Vec<Option<u32>> = batch
            .par_iter()
            .map(|&(_, v)| if v == nearest.1 { None } else { other(v) })
            .collect();
        for (&(Reverse(d), v), t) in batch.iter().zip(found) {
            match t {
                Some(t) => moves.push((v, t)),
                None => return (Some(d), moves),
            }
        }
        rest = after;
    }
}

/// The spheres of a level in rounds of spheres that pairwise share no lattice point, by
/// greedy colouring in decreasing radius.
fn rounds(balls: &[FBall], d: usize, voxels: usize) -> Vec<Vec<u32>> {
    // Cells of twice the mean radius: few cells per sphere's query.
    let index = Index::new(balls, d, voxels, 2.0);
    let mut order: Vec<u32> = (0..balls.len() as u32).collect();
    order.sort_by_key(|&s| (Reverse(balls[s as usize].r2), s));
    let mut colour = vec![u32::MAX; balls.len()];
    let mut out: Vec<Vec<u32>> = Vec::new();
    let mut used: Vec<bool> = Vec::new();
    // For each sphere, the last sphere whose query met it: one listed in several of the cells
    // a query meets is tested once.
    let mut seen = vec![u32::MAX; balls.len()];
    for s in order {
        let b = balls[s as usize];
        used.clear();
        index.meeting(&b, |t| {
            let c = colour[t as usize];
            if c == u32::MAX || std::mem::replace(&mut seen[t as usize], s) == s {
                return;
            }
            if t != s && overlap(b, balls[t as usize]) {
                if used.len() <= c as usize {
                    used.resize(c as usize + 1, false);
                }
                used[c as usize] = true;
            }
        });
        let c = used.iter().position(|&u| !u).unwrap_or(used.len());
        colour[s as usize] = c as u32;
        if out.len() <= c {
            out.resize(c + 1, Vec::new());
        }
        out[c].push(s);
    }
    out
}

/// Whether two balls may share a lattice point (a margin for the square roots).
fn overlap(a: FBall, b: FBall) -> bool {
    let r = (a.r2.max(0) as f64).sqrt() + (b.r2.max(0) as f64).sqrt() + 1.0;
    (dist2_c(a.c, b.c) as f64) <= r * r
}

fn dist2_c(a: [i64; 3], b: [i64; 3]) -> i64 {
    (0..3).map(|k| (a[k] - b[k]).pow(2)).sum()
}

/// The voxels of each sphere of a level (`anc`: the sphere above each finest sphere).
fn by_sphere(chain: &[u32], anc: &[u32], n: usize) -> Vec<Vec<u32>> {
    // Counted first, so that each list is allocated once (3.3 M voxels at bunny-256).
    let mut count = vec![0usize; n];
    for &t in chain {
        count[anc[t as usize] as usize] += 1;
    }
    let mut held: Vec<Vec<u32>> = count.into_iter().map(Vec::with_capacity).collect();
    for (v, &t) in chain.iter().enumerate() {
        held[anc[t as usize] as usize].push(v as u32);
    }
    held
}

/// The chains as they stand: the levels, each finest sphere's ancestors, the leaves.
struct Chains<'a> {
    snaps: &'a [Snapshot],
    anc: &'a [Vec<u32>],
    leaves: Option<&'a [FBall]>,
    index: &'a Index,
}

impl Chains<'_> {
    /// Whether the rest of the chain of finest sphere `t` holds voxel `v`, `t`'s own ball
    /// holding it (tested first, in [`other`](Self::other)): its ancestors (finest first), then
    /// a leaf under it.
    fn rest_holds(&self, t: u32, v: [i64; 3]) -> bool {
        let fine = self.snaps.len() - 1;
        let inside = |b: FBall| dist2(v, b.c) <= b.r2;
        (0..fine)
            .rev()
            .all(|k| inside(self.snaps[k].balls[self.anc[k][t as usize] as usize]))
            && self.leaves.is_none_or(|lb| {
                self.snaps[fine].units[t as usize]
                    .iter()
                    .any(|&u| inside(lb[u as usize]))
            })
    }

    /// The first finest sphere (in index order) whose chain holds `v` and does not pass
    /// through sphere `s` of level `l`.
    fn other(&self, v: [i64; 3], l: usize, s: u32) -> Option<u32> {
        let fine = &self.snaps[self.snaps.len() - 1].balls[..];
        let anc = &self.anc[l][..];
        // The finest sphere's own ball first: it fails for most of the spheres listed (the
        // rest of the chain is tested only for those it passes).
        self.index.near(v).iter().copied().find(|&t| {
            let b = fine[t as usize];
            dist2(v, b.c) <= b.r2 && anc[t as usize] != s && self.rest_holds(t, v)
        })
    }
}

/// The cells (inclusive, in cells of `cell` voxels) of the box of ball `b`, radius rounded up.
fn cell_span(b: &FBall, cell: i64, d: usize) -> ([i64; 3], [i64; 3]) {
    let r = isqrt(b.r2.max(0)) / Q + 1;
    let end = |a: usize, off: i64| {
        if a < d {
            (b.c[a].div_euclid(Q) + off).div_euclid(cell)
        } else {
            0
        }
    };
    (
        std::array::from_fn(|a| end(a, -r)),
        std::array::from_fn(|a| end(a, r + 1)),
    )
}

/// The finest spheres by cells of the lattice: each sphere is listed in every cell its box
/// meets, so a cell lists every sphere that may hold its voxels (radii only shrink after).
struct Index {
    cell: i64,
    d: usize,
    lo: [i64; 3],
    n: [i64; 3],
    start: Vec<u32>,
    list: Vec<u32>,
}

impl Index {
    /// The index of `balls` in `d` dimensions in cells of about `size` times their mean
    /// radius, of at most about `2 · voxels` entries and cells (or a few million).
    fn new(balls: &[FBall], d: usize, voxels: usize, size: f64) -> Index {
        let radius = |b: &FBall| isqrt(b.r2.max(0)) / Q + 1;
        let mean = balls.iter().map(radius).sum::<i64>() / balls.len().max(1) as i64;
        // `size` times the mean radius, coarser where that would make too many entries (a few
        // large spheres among many small ones).
        let limit = (2 * voxels).max(1 << 22) as f64;
        let entries = |cell: i64| -> f64 {
            balls
                .iter()
                .map(|b| ((2 * radius(b)) as f64 / cell as f64 + 2.0).powi(d as i32))
                .sum()
        };
        // The cells of the spheres' box count too.
        let (mut vlo, mut vhi) = ([0i64; 3], [0i64; 3]);
        for (k, b) in balls.iter().enumerate() {
            for a in 0..d {
                let (x0, x1) = (
                    b.c[a].div_euclid(Q) - radius(b),
                    b.c[a].div_euclid(Q) + radius(b) + 1,
                );
                vlo[a] = if k == 0 { x0 } else { vlo[a].min(x0) };
                vhi[a] = if k == 0 { x1 } else { vhi[a].max(x1) };
            }
        }
        let boxes = |cell: i64| -> f64 {
            (0..d)
                .map(|a| ((vhi[a] - vlo[a]) / cell + 2) as f64)
                .product()
        };
        let mut cell = ((mean as f64 * size) as i64).max(2);
        while entries(cell) > limit || boxes(cell) > limit {
            cell *= 2;
        }
        let cells_of = |b: &FBall| cell_span(b, cell, d);
        let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
        for b in balls {
            let (a, z) = cells_of(b);
            for k in 0..3 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(z[k]);
            }
        }
        let n: [i64; 3] = std::array::from_fn(|k| (hi[k] - lo[k] + 1).max(0));
        let total = (n[0] * n[1] * n[2]) as usize;
        let mut start = vec![0u32; total + 1];
        let each = |b: &FBall, f: &mut dyn FnMut(usize)| {
            let (a, z) = cells_of(b);
            for cz in a[2]..=z[2] {
                for cy in a[1]..=z[1] {
                    for cx in a[0]..=z[0] {
                        f((((cz - lo[2]) * n[1] + cy - lo[1]) * n[0] + cx - lo[0]) as usize);
                    }
                }
            }
        };
        for b in balls {
            each(b, &mut |i| start[i + 1] += 1);
        }
        for i in 0..total {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut list = vec![0u32; start[total] as usize];
        for (k, b) in balls.iter().enumerate() {
            each(b, &mut |i| {
                list[fill[i] as usize] = k as u32;
                fill[i] += 1;
            });
        }
        Index {
            cell,
            d,
            lo,
            n,
            start,
            list,
        }
    }

    /// Calls `f` for each sphere listed in a cell that ball `b` meets (some more than once).
    fn meeting(&self, b: &FBall, mut f: impl FnMut(u32)) {
        let (a, z) = cell_span(b, self.cell, self.d);
        for cz in a[2].max(self.lo[2])..=z[2].min(self.lo[2] + self.n[2] - 1) {
            for cy in a[1].max(self.lo[1])..=z[1].min(self.lo[1] + self.n[1] - 1) {
                for cx in a[0].max(self.lo[0])..=z[0].min(self.lo[0] + self.n[0] - 1) {
                    let i = (((cz - self.lo[2]) * self.n[1] + cy - self.lo[1]) * self.n[0] + cx
                        - self.lo[0]) as usize;
                    for &t in &self.list[self.start[i] as usize..self.start[i + 1] as usize] {
                        f(t);
                    }
                }
            }
        }
    }

    /// The spheres that may hold voxel `v`, in index order.
    fn near(&self, v: [i64; 3]) -> &[u32] {
        let c: [i64; 3] = std::array::from_fn(|a| v[a].div_euclid(self.cell) - self.lo[a]);
        if (0..3).any(|a| c[a] < 0 || c[a] >= self.n[a]) {
            return &[];
        }
        let i = ((c[2] * self.n[1] + c[1]) * self.n[0] + c[0]) as usize;
        &self.list[self.start[i] as usize..self.start[i + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Grid;

    /// A row of 11 voxels: leaf sets 0..=5 and 6..=10, a root, and two overlapping spheres A
    /// (centre 2.5, reaching −1..=6) and B (centre 8.25, reaching 5..=12).
    fn row() -> (Objects, Vec<Snapshot>, Vec<u32>, Vec<FBall>) {
        let obj = Objects::from_grid(&Grid::from_fn(&[11], |_| true).unwrap());
        let ball = |c: i64, r2: i64| FBall { c: [c, 0, 0], r2 };
        let snaps = vec![
            Snapshot {
                balls: vec![ball(40, 1600)],
                parent: Vec::new(),
                units: vec![vec![0, 1]],
            },
            Snapshot {
                balls: vec![ball(20, 784), ball(66, 1024)],
                parent: vec![0, 0],
                units: vec![vec![0], vec![1]],
            },
        ];
        let leaf_of = (0..11).map(|x| u32::from(x >= 6)).collect();
        (obj, snaps, leaf_of, vec![ball(20, 400), ball(64, 256)])
    }

    /// Every voxel's chain holds it, at every level and (with leaves) in a leaf.
    fn chains_hold(snaps: &[Snapshot], chain: &[u32], leaves: Option<&[FBall]>) {
        for (x, &t) in chain.iter().enumerate() {
            let v = [x as i64, 0, 0];
            assert!(dist2(v, snaps[1].balls[t as usize].c) <= snaps[1].balls[t as usize].r2);
            assert!(dist2(v, snaps[0].balls[0].c) <= snaps[0].balls[0].r2);
            if let Some(lb) = leaves {
                let inside = |u: &u32| dist2(v, lb[*u as usize].c) <= lb[*u as usize].r2;
                assert!(snaps[1].units[t as usize].iter().any(inside), "voxel {x}");
            }
        }
    }

    /// The batched, parallel hand-on of big spheres gives the heap's answer: voxels at tied
    /// distances, chains that end anywhere in the order (or nowhere), one voxel, none.
    #[test]
    fn spread_hands_on_as_the_heap_does() {
        use rand::{seq::SliceRandom, Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for case in 0..60 {
            let n = match case {
                0 => 0,
                1 => 1,
                _ => rng.gen_range(2..3 * BATCH + 7),
            };
            let side = rng.gen_range(3..40i64);
            let xyz: Vec<[i64; 3]> = (0..n)
                .map(|_| [0; 3].map(|_: i64| rng.gen_range(0..side)))
                .collect();
            let at = |v: u32| xyz[v as usize];
            let mut held: Vec<u32> = (0..n as u32).collect();
            held.shuffle(&mut rng);
            let c = [0; 3].map(|_: i64| rng.gen_range(0..side * Q));
            // A voxel has no other chain with a chance that runs from never to always.
            let p = match case % 5 {
                0 => 0.0,
                4 => 1.0,
                k => rng.gen_range(0.0..0.0005) * k as f64,
            };
            let mut none: Vec<bool> = (0..n).map(|_| rng.gen_bool(p)).collect();
            // Or the first stop at a batch's edge (in the heap's order), the others after it.
            if case % 3 == 1 && n > 0 {
                let mut order: Vec<(Reverse<i64>, u32)> = held
                    .iter()
                    .map(|&v| (Reverse(dist2(at(v), c)), v))
                    .collect();
                order.sort_unstable();
                let edges = [
                    0,
                    1,
                    BATCH - 1,
                    BATCH,
                    BATCH + 1,
                    2 * BATCH,
                    n.saturating_sub(2),
                    n - 1,
                ];
                let at_edge = edges[rng.gen_range(0..edges.len())].min(n - 1);
                none.iter_mut().for_each(|x| *x = false);
                for &(_, v) in &order[at_edge..] {
                    none[v as usize] = rng.gen_bool(0.3);
                }
                none[order[at_edge].1 as usize] = true;
            }
            let other = |v: u32| (!none[v as usize]).then_some(v % 7);
            assert_eq!(
                spread(&held, c, &at, other),
                hand_on(&held, c, &at, other),
                "case {case}"
            );
        }
    }

    #[test]
    fn spheres_hand_voxels_on_and_shrink() {
        // B (the larger) goes first: voxel 6, its farthest, goes to A; voxel 10 stays, so B
        // shrinks to 10 (r2 = 14²). A then cannot hand voxel 6 back (B no longer reaches it),
        // so it keeps its radius.
        let (obj, mut snaps, leaf_of, _) = row();
        let chain = shrink(&obj, &mut snaps, &leaf_of, None);
        assert_eq!(
            snaps[1].balls.iter().map(|b| b.r2).collect::<Vec<_>>(),
            [784, 196]
        );
        assert_eq!(snaps[0].balls[0].r2, 1600, "the root stays");
        assert_eq!(chain, [0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1]);
        chains_hold(&snaps, &chain, None);
    }

    #[test]
    fn a_chain_must_end_in_a_leaf_that_holds_the_voxel() {
        // With the leaves kept, voxel 6 has no leaf under A: B keeps it (r2 = 18²), and A
        // shrinks to its own leaf set's farthest voxels, 0 and 5 (r2 = 20²).
        let (obj, mut snaps, leaf_of, leaves) = row();
        let chain = shrink(&obj, &mut snaps, &leaf_of, Some(&leaves));
        assert_eq!(
            snaps[1].balls.iter().map(|b| b.r2).collect::<Vec<_>>(),
            [400, 324]
        );
        assert_eq!(chain, [0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1]);
        chains_hold(&snaps, &chain, Some(&leaves));
    }
}
