//! The tight tree's levels, top down: the object's leaf sets (voxels grouped by the leaf ball
//! of their power label) are split again and again, always the set whose split removes the
//! most excess, and the partition is recorded whenever it reaches the next level's size
//! (1, B, B², …, or an exact budget). Each split is a 2-means of the leaf sets refined by power
//! (a set goes to the half that needs to grow least to hold it); at each recorded level the
//! sets may move between siblings (Lloyd rounds), and the coarse levels try moves out of the
//! Lloyd minimum (`regroup.rs`). Coarse levels are divided in groups of leaf sets
//! (`grain.rs`): below, a level's "leaf sets" are its pieces, leaf sets or groups. Every
//! level's sets are unions of the finer level's sets, so each voxel's chain of spheres
//! contains it (G2p), and each sphere is fitted to its own voxels (G1).
use super::fit::{fit_parent, max_dist2, Counts, Pts, Start, Unit};
use super::lattice::{isqrt, pair_counts_sampled, union_counts_sampled, FBall, Q};
use super::objects::Objects;
use rayon::prelude::*;
use std::collections::{BinaryHeap, HashMap};
use std::hash::{Hash, Hasher};
use std::sync::Mutex;

mod cover;
mod grain;
mod regroup;
use cover::cover_pieces;
use grain::Grain;
use regroup::{regroup, relocate};

/// One recorded level.
pub struct Snapshot {
    /// The spheres.
    pub balls: Vec<FBall>,
    /// Each sphere's parent in the previous (coarser) snapshot; empty for the first.
    pub parent: Vec<u32>,
    /// Each sphere's leaf sets.
    pub units: Vec<Vec<u32>>,
}

#[derive(Clone)]
struct Node {
    /// The set's pieces, ascending: ids into the level's units (leaf sets, or groups of them on
    /// the coarse levels: [`Grain`]).
    units: Vec<u32>,
    ball: FBall,
    own: u64,
    /// Index of the sphere of the last snapshot that holds this set.
    anc: u32,
    /// The best split found and the excess of its two spheres' union.
    split: Option<Box<(Node, Node, u64)>>,
    tried: bool,
    /// The centre went through the pattern search.
    searched: bool,
}

impl Node {
    /// How much (squared radius, 1/Q² units) the sphere must grow to hold the points `p`
    /// (negative: room to spare): the measure by which leaf sets move between siblings.
    fn growth(&self, p: &Pts) -> i64 {
        max_dist2(p, self.ball.c) - self.ball.r2
    }
}

/// An upper bound of the squared distance (1/Q² units) from `c` to any point of the ball `b`:
/// `(|b.c − c| + r)²`, rounded up with room for the doubles' rounding.
fn far_side(b: FBall, c: [i64; 3]) -> i64 {
    let d2: i64 = (0..3).map(|a| (b.c[a] - c[a]).pow(2)).sum();
    let s = (d2 as f64).sqrt() + (b.r2.max(0) as f64).sqrt();
    (s * (1.0 + 1e-9) + 1e-3).powi(2).ceil() as i64 + 1
}

/// Of the siblings `cands` (index, node), the first in order that needs to grow least to hold
/// the points `p`.
fn least_growth<'a>(p: &Pts, cands: impl IntoIterator<Item = (usize, &'a Node)>) -> usize {
    let mut best: Option<(i64, usize)> = None;
    for (h, n) in cands {
        // Any one point's distance bounds the growth from below: a sibling that cannot beat
        // the best (strictly) is skipped without the scan.
        if best.is_some_and(|b| p.first_d2(n.ball.c) - n.ball.r2 >= b.0) {
            continue;
        }
        let c = n.growth(p);
        if best.is_none_or(|b| c < b.0) {
            best = Some((c, h));
        }
    }
    best.expect("a sibling").1
}

fn make(obj: &Objects, units: &Units, ids: Vec<u32>, anc: u32, search: bool) -> Node {
    make_from(obj, units, ids, anc, search, None)
}

/// [`make`], the fit starting as `from` says (`None`: cold, from the set's centroid).
fn make_from(
    obj: &Objects,
    units: &Units,
    ids: Vec<u32>,
    anc: u32,
    search: bool,
    from: Option<Start>,
) -> Node {
    let d = obj.d;
    let from = from.unwrap_or_else(|| {
        let (mut n, mut s) = (0u64, [0i64; 3]);
        for &k in &ids {
            n += units[k as usize].count;
            for a in 0..3 {
                s[a] += units[k as usize].sum[a];
            }
        }
        Start::Cold(std::array::from_fn(|a| {
            if a < d {
                ((s[a] as f64 / n.max(1) as f64) * Q as f64).round() as i64
            } else {
                0
            }
        }))
    });
    let single = (ids.len() == 1).then(|| units[ids[0] as usize].ball);
    let (ball, own) = match single.filter(|b| b.excess(obj) == 0) {
        // A single piece whose ball adds no excess (a leaf set: its leaf ball is inscribed).
        Some(b) => (b, 0),
        // The fit's own score (sampled rows on big sets): it only orders and shares out splits.
        None => units.fit(&ids, search, from, || {
            fit_parent(obj, units, &units.counts, &ids, from, search)
        }),
    };
    Node {
        own,
        ball,
        units: ids,
        anc,
        split: None,
        tried: false,
        searched: search,
    }
}

/// A level's pieces (the leaf sets, or groups of them: [`Grain`]), and the fits made of their
/// unions so far in this level: the ways of cutting
/// a set and their Lloyd rounds often fit the same list of leaf sets again (12–24 % of the
/// fits on bunny-128 before the warm refits), and a fit depends only on the list (in order),
/// the search flag and where it starts.
struct Units<'a> {
    list: &'a [Unit],
    /// The counts of the candidate balls scored in this level.
    counts: Counts,
    fits: Mutex<HashMap<(u64, bool), Vec<Fitted>>>,
}

/// A fit made: its leaf sets, where it started, the sphere and its score.
type Fitted = (Vec<u32>, Start, FBall, u64);

impl std::ops::Deref for Units<'_> {
    type Target = [Unit];
    fn deref(&self) -> &[Unit] {
        self.list
    }
}

impl Units<'_> {
    /// The fit of `ids`, made by `fit` unless made before.
    fn fit(
        &self,
        ids: &[u32],
        search: bool,
        from: Start,
        fit: impl FnOnce() -> (FBall, u64),
    ) -> (FBall, u64) {
        let mut h = std::hash::DefaultHasher::new();
        ids.hash(&mut h);
        from.hash(&mut h);
        let key = (h.finish(), search);
        let lock = || self.fits.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(v) = lock().get(&key) {
            if let Some(&(_, _, b, e)) = v.iter().find(|t| t.0[..] == *ids && t.1 == from) {
                return (b, e);
            }
        }
        let (b, e) = fit();
        lock()
            .entry(key)
            .or_default()
            .push((ids.to_vec(), from, b, e));
        (b, e)
    }
}

fn centre_of(u: &Unit) -> [f64; 3] {
    std::array::from_fn(|a| u.sum[a] as f64 / u.count.max(1) as f64)
}

fn d2f(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// The best split of a set in two, if it has two leaf sets or more.
/// With `search`, the halves' centres go through the pattern search; without, the halves are
/// a cheaper estimate (refitted with the search when the split is taken).
fn split(
    obj: &Objects,
    units: &Units,
    node: &Node,
    search: bool,
) -> Option<Box<(Node, Node, u64)>> {
    let ids = &node.units;
    if ids.len() < 2 {
        return None;
    }
    let cen: Vec<[f64; 3]> = ids.iter().map(|&k| centre_of(&units[k as usize])).collect();
    let w: Vec<f64> = ids
        .iter()
        .map(|&k| units[k as usize].count as f64)
        .collect();
    let tw: f64 = w.iter().sum();
    let m: [f64; 3] =
        std::array::from_fn(|a| cen.iter().zip(&w).map(|(c, w)| c[a] * w).sum::<f64>() / tw);
    let mut side = two_means(&cen, &w, m, obj.d)?;
    let halves = |side: &[bool]| {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for (i, &s) in side.iter().enumerate() {
            if s {
                y.push(ids[i])
            } else {
                x.push(ids[i])
            }
        }
        (x, y)
    };
    let (x, y) = halves(&side);
    let (mut na, mut nb) = rayon::join(
        || make(obj, units, x, node.anc, false),
        || make(obj, units, y, node.anc, false),
    );
    let st = stride(obj, &[node.ball]);
    let mut pair_excess = union_excess(obj, &[na.ball, nb.ball], st);
    // Power rounds: every leaf set goes to the half that needs to grow least to hold it.
    let pts: Vec<&Pts> = ids.iter().map(|&k| &units[k as usize].pts).collect();
    for _ in 0..2 {
        let next: Vec<bool> = pts.iter().map(|p| nb.growth(p) < na.growth(p)).collect();
        if next == side || next.iter().all(|&s| s) || next.iter().all(|&s| !s) {
            break;
        }
        let (x, y) = halves(&next);
        let (ma, mb) = rayon::join(
            || make(obj, units, x, node.anc, false),
            || make(obj, units, y, node.anc, false),
        );
        let e = union_excess(obj, &[ma.ball, mb.ball], st);
        if e >= pair_excess {
            break;
        }
        pair_excess = e;
        side = next;
        na = ma;
        nb = mb;
    }
    if !search {
        return Some(Box::new((na, nb, pair_excess)));
    }
    let (na, nb) = searched(obj, units, na, nb);
    let pair_excess = union_excess(obj, &[na.ball, nb.ball], st);
    Some(Box::new((na, nb, pair_excess)))
}

/// A 2-means of the weighted points `cen` (`m` their mean), as the side of each point: from
/// the farthest pair (the point farthest from `m` and the point farthest from it) and from
/// the cut through `m` across each axis, 6 Lloyd rounds each, the one of least weighted sum of
/// squares kept (the farthest pair on ties). The axis cuts matter for box-like sets: there the
/// farthest pair lies on a diagonal, the diagonal cut is a fixed point of the rounds, and the
/// sets split from it again and again never come back to the box's octants. `None` when a
/// side would be empty.
fn two_means(cen: &[[f64; 3]], w: &[f64], m: [f64; 3], d: usize) -> Option<Vec<bool>> {
    let far = |p: [f64; 3]| {
        (0..cen.len())
            .max_by(|&i, &j| d2f(cen[i], p).total_cmp(&d2f(cen[j], p)).then(j.cmp(&i)))
            .expect("nonempty")
    };
    // Lloyd rounds from a first assignment; the sides and their sum of squares.
    let rounds = |mut side: Vec<bool>| -> Option<(Vec<bool>, f64)> {
        let mut cs = [[0.0f64; 3]; 2];
        for it in 0..=5 {
            let mut acc = [[0.0f64; 4]; 2];
            for i in 0..cen.len() {
                let s = side[i] as usize;
                for k in 0..3 {
                    acc[s][k] += cen[i][k] * w[i];
                }
                acc[s][3] += w[i];
            }
            if acc[0][3] == 0.0 || acc[1][3] == 0.0 {
                return None;
            }
            cs = [0, 1].map(|s| std::array::from_fn(|k| acc[s][k] / acc[s][3]));
            if it == 5 {
                break;
            }
            for (i, c) in cen.iter().enumerate() {
                side[i] = d2f(*c, cs[1]) < d2f(*c, cs[0]);
            }
        }
        let sse = (0..cen.len())
            .map(|i| w[i] * d2f(cen[i], cs[side[i] as usize]))
            .sum::<f64>();
        Some((side, sse))
    };
    let a = far(m);
    let b = far(cen[a]);
    if a == b {
        return None;
    }
    let (ca, cb) = (cen[a], cen[b]);
    let first: Vec<bool> = cen.iter().map(|c| d2f(*c, cb) < d2f(*c, ca)).collect();
    let mut best = rounds(first);
    for axis in 0..d {
        let cut: Vec<bool> = cen.iter().map(|c| c[axis] > m[axis]).collect();
        if let Some((side, sse)) = rounds(cut) {
            if best.as_ref().is_none_or(|b| sse < b.1) {
                best = Some((side, sse));
            }
        }
    }
    best.map(|b| b.0)
}

/// The two halves of a split, refitted with the pattern search where they were not.
fn searched(obj: &Objects, units: &Units, a: Node, b: Node) -> (Node, Node) {
    let fit = |n: Node| {
        if n.searched {
            n
        } else {
            make(obj, units, n.units, n.anc, true)
        }
    };
    rayon::join(|| fit(a), || fit(b))
}

/// The row stride at which the choices between unions of spheres about as big as the union of
/// `balls` count them ([`union_excess`]): 1 (exact) below `2·DECIDE_ROWS` voxels across, else
/// about `DECIDE_ROWS` rows across. Both sides of a choice are counted at one stride, on the
/// same rows, so that the sampling errors of the rows they share cancel.
fn stride(obj: &Objects, balls: &[FBall]) -> i64 {
    let mut extent = 0i64;
    for a in 0..obj.d {
        let reach = |b: &FBall, s: i64| b.c[a] + s * isqrt(b.r2);
        let lo = balls.iter().map(|b| reach(b, -1)).min().unwrap_or(0);
        let hi = balls.iter().map(|b| reach(b, 1)).max().unwrap_or(0);
        extent = extent.max((hi - lo) / Q);
    }
    (extent / DECIDE_ROWS).max(1)
}

/// Lattice points outside the object in the union of some spheres, counted on every `st`-th
/// row (an estimate for choosing between unions; exact for `st = 1`).
fn union_excess(obj: &Objects, balls: &[FBall], st: i64) -> u64 {
    let (lat, inobj) = match *balls {
        [a, b] => pair_counts_sampled(obj, a, b, st),
        _ => union_counts_sampled(obj, balls, st),
    };
    lat - inobj
}

/// Priority of splitting a piece: what its split removes (`by_gain`), or its own excess
/// (worst first).
fn priority(n: &Node, by_gain: bool) -> i64 {
    match (&n.split, by_gain) {
        (Some(s), true) => n.own as i64 - s.2 as i64,
        (Some(_), false) => n.own as i64,
        (None, _) => i64::MIN,
    }
}

/// Sibling `n` with the leaf sets `s` (sorted here): as it is when they are its own, else
/// refitted with the pattern search from its sphere before (with the cold candidates too in
/// groups of at most [`WARM_CANDIDATES`] `siblings`).
fn refit(obj: &Objects, units: &Units, mut s: Vec<u32>, n: &Node, siblings: usize) -> Node {
    s.sort_unstable();
    if s == n.units {
        Node {
            units: s,
            ball: n.ball,
            own: n.own,
            anc: n.anc,
            split: None,
            tried: false,
            searched: n.searched,
        }
    } else {
        let from = Start::Warm {
            c: n.ball.c,
            candidates: siblings <= WARM_CANDIDATES,
        };
        make_from(obj, units, s, n.anc, true, Some(from))
    }
}

/// Lloyd rounds among siblings: leaf sets move to the sibling that needs to grow least to hold
/// them, while the siblings' union excess goes down (as [`union_excess`] counts it: on sampled
/// rows for big unions).
fn refine(obj: &Objects, units: &Units, group: &mut [Node]) {
    if group.len() < 2 {
        return;
    }
    // Small groups (the coarse levels) afford more rounds.
    let rounds = if group.len() <= 16 { 10 } else { 3 };
    // The group's union excess, counted once and then carried from round to round.
    let mut before: Option<u64> = None;
    // (The group's spheres until a round is kept: the stride and the first count.)
    let start: Vec<FBall> = group.iter().map(|n| n.ball).collect();
    let st = stride(obj, &start);
    for _ in 0..rounds {
        let owner: Vec<(u32, usize)> = group
            .iter()
            .enumerate()
            .flat_map(|(g, n)| n.units.iter().map(move |&u| (u, g)))
            .collect();
        let moved: Vec<(u32, usize)> = owner
            .par_iter()
            .map(|&(u, g)| {
                // Its own sibling first: it stays unless another needs to grow less. Deep
                // inside its own sphere (its leaf ball's far side needs less growth than any
                // other sibling's lower bound), it stays without the scans: the same answer.
                let unit = &units[u as usize];
                let ub = far_side(unit.ball, group[g].ball.c) - group[g].ball.r2;
                let stays = group
                    .iter()
                    .enumerate()
                    .all(|(h, n)| h == g || unit.pts.first_d2(n.ball.c) - n.ball.r2 >= ub);
                if stays {
                    return (u, g);
                }
                let own = std::iter::once((g, &group[g]));
                let rest = group.iter().enumerate().filter(|&(h, _)| h != g);
                (u, least_growth(&unit.pts, own.chain(rest)))
            })
            .collect();
        if moved.iter().zip(&owner).all(|(a, b)| a.1 == b.1) {
            return;
        }
        let mut sets: Vec<Vec<u32>> = vec![Vec::new(); group.len()];
        for &(u, g) in &moved {
            sets[g].push(u);
        }
        if sets.iter().any(Vec::is_empty) {
            return;
        }
        let prev = *before.get_or_insert_with(|| union_excess(obj, &start, st));
        let fresh: Vec<Node> = sets
            .into_par_iter()
            .zip(group.par_iter())
            .map(|(s, n)| refit(obj, units, s, n, group.len()))
            .collect();
        let balls: Vec<FBall> = fresh.iter().map(|n| n.ball).collect();
        let after = union_excess(obj, &balls, st);
        if after >= prev {
            return;
        }
        before = Some(after);
        for (g, n) in group.iter_mut().zip(fresh) {
            *g = n;
        }
    }
}

/// Splits one set into at most `m` pieces by repeated 2-means splits, in order of
/// [`priority`], until there are `m` or none can be split.
fn pieces(obj: &Objects, units: &Units, node: Node, m: usize, by_gain: bool) -> Vec<Node> {
    more_pieces(obj, units, vec![node], m, by_gain)
}

/// Splits the pieces `start` further, as [`pieces`], until there are `m`.
fn more_pieces(
    obj: &Objects,
    units: &Units,
    mut start: Vec<Node>,
    m: usize,
    by_gain: bool,
) -> Vec<Node> {
    if start.len() >= m {
        return start;
    }
    if by_gain {
        // The priority needs every candidate's split.
        start.par_iter_mut().filter(|n| !n.tried).for_each(|n| {
            // Gains are estimated without the pattern search (refitted when taken).
            n.split = split(obj, units, n, false);
            n.tried = true;
        });
    }
    let key = |n: &Node| {
        if by_gain {
            priority(n, true)
        } else {
            n.own as i64
        }
    };
    let mut count = start.len();
    let mut slots: Vec<Option<Node>> = start.into_iter().map(Some).collect();
    let mut heap: BinaryHeap<(i64, std::cmp::Reverse<usize>)> = slots
        .iter()
        .enumerate()
        .filter_map(|(i, n)| {
            n.as_ref()
                .filter(|n| n.units.len() > 1 && (!n.tried || n.split.is_some()))
                .map(|n| (key(n), std::cmp::Reverse(i)))
        })
        .collect();
    while count < m {
        let Some((_, std::cmp::Reverse(i))) = heap.pop() else {
            break;
        };
        let mut n = slots[i].take().expect("alive");
        if !n.tried {
            // Worst first: a piece's split is found only when it is its turn.
            n.split = split(obj, units, &n, true);
            n.tried = true;
        }
        let Some(pair) = n.split.take() else {
            slots[i] = Some(n);
            continue;
        };
        let (a, b, _) = *pair;
        let (mut a, mut b) = searched(obj, units, a, b);
        a.anc = n.anc;
        b.anc = n.anc;
        if by_gain {
            let (sa, sb) = rayon::join(
                || split(obj, units, &a, false),
                || split(obj, units, &b, false),
            );
            a.split = sa;
            b.split = sb;
            a.tried = true;
            b.tried = true;
        }
        for c in [a, b] {
            let j = slots.len();
            if c.units.len() > 1 && (!c.tried || c.split.is_some()) {
                heap.push((key(&c), std::cmp::Reverse(j)));
            }
            slots.push(Some(c));
        }
        count += 1;
    }
    slots.into_iter().flatten().collect()
}

/// Children per parent for a level of `k` spheres: in proportion to each parent's own excess
/// (to the power 0.75; at least one each, at most its number of pieces), largest remainders
/// first.
fn allocate(parents: &[Node], k: usize) -> Vec<usize> {
    let n = parents.len();
    let cap: Vec<usize> = parents.iter().map(|p| p.units.len()).collect();
    let mut m = vec![1usize; n];
    let mut left = k.saturating_sub(n);
    // Rounds of proportional shares among parents below their cap.
    while left > 0 {
        let open: Vec<usize> = (0..n).filter(|&i| m[i] < cap[i]).collect();
        if open.is_empty() {
            break;
        }
        // Excess^0.75: measured a little better than plain proportion on Al, bunny and dragon.
        let w: Vec<f64> = open
            .iter()
            .map(|&i| (parents[i].own as f64 + 1.0).powf(0.75))
            .collect();
        let tw: f64 = w.iter().sum();
        let mut given = 0;
        let mut rem: Vec<(f64, usize)> = Vec::new();
        for (j, &i) in open.iter().enumerate() {
            let share = left as f64 * w[j] / tw;
            let add = (share.floor() as usize).min(cap[i] - m[i]);
            m[i] += add;
            given += add;
            rem.push((share - share.floor(), i));
        }
        left -= given;
        if given == 0 {
            rem.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            for &(_, i) in &rem {
                if left == 0 {
                    break;
                }
                if m[i] < cap[i] {
                    m[i] += 1;
                    left -= 1;
                }
            }
            if rem.iter().all(|&(_, i)| m[i] >= cap[i]) {
                break;
            }
        }
    }
    m
}

/// Levels of at most this many spheres get every way of cutting and the Lloyd rounds (and a
/// budget's level at any size: bunny-128 `--max-spheres 2048` 4.8 → 2.8 % excess, Torus_Knot-128's
/// 2048 spheres 2.7 % where the cheap way left more excess than its 512 spheres'; 1.1–1.3× the
/// time of such a build).
const FULL_EFFORT: usize = 1024;

/// Of the ways of cutting a set, this many (the least excess as cut) go through the Lloyd
/// rounds. Measured on 34 shapes (Al.100, the 64³ and 128³ gallery) against all of them (up to
/// 9): within 0.5 % on average at 8 to 512 spheres, a tenth less build time.
const WAYS_REFINED: usize = 3;

/// Refits in groups of at most this many siblings (the coarse levels) also try the cold
/// candidates ([`Start::Warm`]): 1–2 % less excess at 8 and 64 spheres on the same shapes.
const WARM_CANDIDATES: usize = 8;

/// The choices between unions of spheres (a split's halves, a Lloyd round, a way of cutting, a
/// move) count them on this many to twice as many rows across ([`union_excess`]): as tight on
/// the same shapes, a tenth less build time at 256³.
const DECIDE_ROWS: i64 = 32;

/// Levels of at most this many spheres also get the moves out of the Lloyd minimum
/// ([`relocate`], at most `MOVES` moves per set cut). Measured on nine shapes (Al.100,
/// bunny-128, dragon-128, six 64³ volumes): 6 % less excess at 8 and at 64 spheres (up to 17 %:
/// Al.100 and octa-flower at 8) for 2 % more at 512 (the finer cuts of the moved sets). With
/// the moves at the 8-sphere level only, the 64-sphere level, cut from the moved sets, had up to
/// 16 % more excess. Build time: 1.2–2× (BENCHMARKS.md).
const RELOCATE: usize = 64;
// (The moves run after the Lloyd rounds of every way of cutting.)
const _: () = assert!(RELOCATE <= FULL_EFFORT);
/// Moves per set cut, at most.
const MOVES: usize = 3;
/// Levels of at most this many spheres try the move from every sibling.
const ALL_TRIES: usize = 8;
/// Finer levels try only the moves that drop one of the `TRIES` siblings whose sets the others
/// need to grow least to hold: a fifth less build time for 2 % more excess at 64 spheres,
/// measured on the same nine shapes.
const TRIES: usize = 4;

/// Levels of at most this many spheres are moved once more as unions of the finished level
/// below ([`regroup`]; 1.3 % less excess at 8 spheres on the same nine shapes, for next to
/// nothing). When the finest level asked for is such a level (a budget of at most 8 spheres,
/// a small object), a finer level is cut for it and dropped, so that a budget of 8 gets the
/// tree's own level of 8.
pub(super) const REGROUP: usize = 8;

/// Splits the leaf sets `units` top down and records a level at every size of `targets`
/// (ascending), with the moves out of the Lloyd minimum when `moves` (they are scored by the
/// fitted spheres, which `--nested` spheres are not: measured there, they help at 8 spheres on
/// Al.100 and cost up to 17 % at 64 on bunny-128). `after(i, n)` hears each recorded level;
/// once `cancelled()`, the sets stop splitting and the levels so far come back (the caller
/// reports the cancellation). Coarse levels move groups of leaf sets, not each one
/// ([`Grain`]). The level of `budget` spheres (an exact budget asked for) gets every way of
/// cutting and the Lloyd rounds at any size (see [`FULL_EFFORT`]).
pub fn divide(
    obj: &Objects,
    units: &[Unit],
    targets: &[usize],
    moves: bool,
    budget: Option<usize>,
    cancelled: &(dyn Fn() -> bool + Sync),
    after: &mut dyn FnMut(usize, usize),
) -> Vec<Snapshot> {
    let rule = grain::RULE;
    divide_in(obj, units, targets, moves, budget, rule, cancelled, after)
}

/// [`divide`], each level in the pieces `rule` gives it ([`Grain`]).
#[allow(clippy::too_many_arguments)]
fn divide_in(
    obj: &Objects,
    units: &[Unit],
    targets: &[usize],
    moves: bool,
    budget: Option<usize>,
    rule: grain::Rule,
    cancelled: &(dyn Fn() -> bool + Sync),
    after: &mut dyn FnMut(usize, usize),
) -> Vec<Snapshot> {
    let leaves = units;
    // The finer level cut only for the regroup (see `REGROUP`): the last step of `targets`
    // once more, at least twice as many sets.
    let hidden = match *targets {
        [.., p, t] if moves && (2..=REGROUP).contains(&t) && t < leaves.len() => {
            Some((t * (t / p.max(1)).max(2)).min(leaves.len()))
        }
        _ => None,
    };
    let sizes: Vec<usize> = targets.iter().chain(&hidden).copied().collect();
    // Each level's grid, the root's that of the first level.
    let grids: Vec<Option<u32>> = sizes
        .iter()
        .map(|&k| grain::grid_for(leaves, k, rule))
        .collect();
    let mut grain = Grain::new(leaves, grids.first().copied().flatten());
    let mut alive: Vec<Node> = {
        let units = &Units {
            list: grain.units(leaves),
            counts: Counts::default(),
            fits: Mutex::default(),
        };
        let all: Vec<u32> = (0..units.len() as u32).collect();
        vec![make(obj, units, all, 0, true)]
    };
    let mut out: Vec<Snapshot> = Vec::new();
    for (&k, &grid) in sizes.iter().zip(&grids) {
        if cancelled() {
            break;
        }
        // This level's pieces: the sets so far, as whole pieces of its (finer) grid.
        if grid != grain.grid() {
            let finer = Grain::new(leaves, grid);
            for n in alive.iter_mut() {
                n.units = finer.pieces_of(&grain.leaves_of(&n.units));
                n.split = None;
                n.tried = false;
            }
            grain = finer;
        }
        let units = &Units {
            list: grain.units(leaves),
            counts: Counts::default(),
            fits: Mutex::default(),
        };
        let m = if out.is_empty() {
            vec![k]
        } else {
            // Shares go by exact excess (the fits only estimated it on big sets).
            alive
                .par_iter_mut()
                .for_each(|n| n.own = n.ball.excess(obj));
            allocate(&alive, k)
        };
        let groups: Vec<Vec<Node>> = alive
            .into_par_iter()
            .zip(m)
            .map(|(n, m)| {
                if cancelled() {
                    return vec![n];
                }
                // Several ways to cut the set; the one with the least excess wins.
                // Levels of many spheres take the cheapest way only.
                // The ways run side by side (the coarse levels have few parents to share out).
                let full = k <= FULL_EFFORT || budget == Some(k);
                let ((gain, covers), worst) = rayon::join(
                    || {
                        rayon::join(
                            || (m <= 64 && full).then(|| pieces(obj, units, n.clone(), m, true)),
                            || {
                                if full {
                                    cover_pieces(obj, units, &n, m)
                                        .into_par_iter()
                                        .map(|g| more_pieces(obj, units, g, m, false))
                                        .collect()
                                } else {
                                    Vec::new()
                                }
                            },
                        )
                    },
                    || pieces(obj, units, n.clone(), m, false),
                );
                let tries: Vec<Vec<Node>> = gain.into_iter().chain(covers).chain([worst]).collect();
                let st = stride(obj, &[n.ball]);
                // Only the best few ways (by their excess as cut) go through the Lloyd rounds
                // (with no more ways than that, all of them, in order: no count needed).
                let tries = if tries.len() <= WAYS_REFINED {
                    tries
                } else {
                    let mut cut: Vec<(u64, usize, Vec<Node>)> = tries
                        .into_par_iter()
                        .enumerate()
                        .map(|(i, g)| {
                            let balls: Vec<FBall> = g.iter().map(|n| n.ball).collect();
                            (union_excess(obj, &balls, st), i, g)
                        })
                        .collect();
                    cut.sort_by_key(|t| (t.0, t.1));
                    cut.truncate(WAYS_REFINED);
                    cut.sort_by_key(|t| t.1);
                    cut.into_iter().map(|t| t.2).collect()
                };
                let scored: Vec<(u64, Vec<Node>)> = tries
                    .into_par_iter()
                    .map(|mut g| {
                        g.sort_by_key(|n| n.units[0]);
                        if full {
                            refine(obj, units, &mut g);
                        }
                        g.sort_by_key(|n| n.units[0]);
                        let balls: Vec<FBall> = g.iter().map(|n| n.ball).collect();
                        (union_excess(obj, &balls, st), g)
                    })
                    .collect();
                // The first way of the least excess, as in a sequential scan.
                let g = scored.into_iter().min_by_key(|t| t.0).expect("one way").1;
                // (Two pieces: dropping one and splitting the other is the cut again.)
                if moves && g.len() >= 3 && k <= RELOCATE {
                    let tries = if k <= ALL_TRIES { usize::MAX } else { TRIES };
                    relocate(obj, units, g, MOVES, tries).0
                } else {
                    g
                }
            })
            .collect();
        alive = groups.into_iter().flatten().collect();
        out.push(Snapshot {
            balls: alive.iter().map(|n| n.ball).collect(),
            parent: if out.is_empty() {
                Vec::new()
            } else {
                alive.iter().map(|n| n.anc).collect()
            },
            units: alive.iter().map(|n| grain.leaves_of(&n.units)).collect(),
        });
        for (i, n) in alive.iter_mut().enumerate() {
            n.anc = i as u32;
        }
        if out.len() <= targets.len() {
            after(out.len() - 1, alive.len());
        }
    }
    if moves {
        regroup(obj, leaves, &mut out, REGROUP, cancelled);
    }
    out.truncate(targets.len());
    out
}

#[cfg(test)]
mod tests {
    use super::far_side;
    use super::{d2f, two_means};
    use crate::tree::lattice::{dist2, FBall, Q};
    use rand::{Rng, SeedableRng};

    /// The refine's shortcut keeps a leaf set in its sphere by this bound: it must hold every
    /// lattice point of the ball from every centre, and stay within a voxel of the true reach.
    #[test]
    fn far_side_bounds_every_point_of_the_ball() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for _ in 0..2000 {
            let b = FBall {
                c: [0; 3].map(|_: i64| rng.gen_range(-400..400)),
                r2: rng.gen_range(0..(30 * Q).pow(2)),
            };
            let c = [0; 3].map(|_: i64| rng.gen_range(-4000..4000));
            let r = (b.r2 as f64).sqrt() / Q as f64 + 1.0;
            let mut reach = -1;
            for _ in 0..200 {
                let q = [0, 1, 2]
                    .map(|a| (b.c[a] as f64 / Q as f64 + rng.gen_range(-r..r)).round() as i64);
                if dist2(q, b.c) <= b.r2 {
                    reach = reach.max(dist2(q, c));
                }
            }
            let ub = far_side(b, c);
            assert!(reach <= ub, "{b:?} from {c:?}: {reach} > {ub}");
            let d = (0..3)
                .map(|a| ((b.c[a] - c[a]) as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            let loose = (d + (b.r2 as f64).sqrt() + Q as f64).powi(2);
            assert!((ub as f64) <= loose, "{b:?} from {c:?}: {ub} too loose");
        }
    }

    fn sse(cen: &[[f64; 3]], w: &[f64], side: &[bool]) -> f64 {
        let mut total = 0.0;
        for s in [false, true] {
            let (mut c, mut tw) = ([0.0; 3], 0.0);
            for i in (0..cen.len()).filter(|&i| side[i] == s) {
                for a in 0..3 {
                    c[a] += cen[i][a] * w[i];
                }
                tw += w[i];
            }
            let c = c.map(|v| v / tw);
            total += (0..cen.len())
                .filter(|&i| side[i] == s)
                .map(|i| w[i] * d2f(cen[i], c))
                .sum::<f64>();
        }
        total
    }

    /// A cube of points is cut across an axis, through its middle (from its farthest pair,
    /// two opposite corners, the rounds would stay on the diagonal cut).
    #[test]
    fn a_box_is_cut_across_an_axis() {
        let mut cen = Vec::new();
        for z in 0..6 {
            for y in 0..6 {
                for x in 0..6 {
                    cen.push([x as f64, y as f64, z as f64]);
                }
            }
        }
        let w = vec![1.0; cen.len()];
        let side = two_means(&cen, &w, [2.5; 3], 3).expect("a cut");
        let axis = (0..3).find(|&a| cen.iter().zip(&side).all(|(c, &s)| s == (c[a] > 2.5)));
        assert!(axis.is_some(), "not an axis cut: {side:?}");
        let diagonal = two_means(&cen, &w, [2.5; 3], 0).expect("a cut");
        assert!(sse(&cen, &w, &side) < sse(&cen, &w, &diagonal));
    }

    /// On random weighted points the cut kept is never worse (weighted sum of squares) than
    /// the one from the farthest pair alone (`d` = 0 tries no axis), and both sides hold points.
    #[test]
    fn the_cut_kept_is_the_least_sum_of_squares() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        for case in 0..300 {
            let n = rng.gen_range(2..60);
            let d = rng.gen_range(1..=3);
            let stretch: [f64; 3] = [0; 3].map(|_| rng.gen_range(0.2..5.0));
            let cen: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    std::array::from_fn(|a| {
                        if a < d {
                            rng.gen_range(-1.0..1.0) * stretch[a]
                        } else {
                            0.0
                        }
                    })
                })
                .collect();
            let w: Vec<f64> = (0..n).map(|_| rng.gen_range(1..100) as f64).collect();
            let tw: f64 = w.iter().sum();
            let m: [f64; 3] = std::array::from_fn(|a| {
                cen.iter().zip(&w).map(|(c, w)| c[a] * w).sum::<f64>() / tw
            });
            let Some(side) = two_means(&cen, &w, m, d) else {
                continue;
            };
            assert!(
                side.iter().any(|&s| s) && side.iter().any(|&s| !s),
                "case {case}"
            );
            if let Some(pair) = two_means(&cen, &w, m, 0) {
                assert!(
                    sse(&cen, &w, &side) <= sse(&cen, &w, &pair) * (1.0 + 1e-12),
                    "case {case}"
                );
            }
        }
    }
}
