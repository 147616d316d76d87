//! Fitting one sphere to a set of object voxels: the centre among a few candidates (the
//! centroid, the box centre, their midpoint, an approximate minimum enclosing ball; or the centre
//! of the sphere before, for a refit) and a pattern search, by the excess of the sphere's own
//! ball; the radius is the exact largest distance to the set's voxels, so the sphere holds every
//! one of them.
use super::hull::may_be_vertex;
use super::lattice::{dist2, FBall, Q};
use super::objects::Objects;
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Mutex;

/// Where a fit's search for the centre starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Start {
    /// A new set: from the candidates (`c`, the centroid, the box centre, their midpoint, an
    /// approximate minimum enclosing ball), first step an eighth of the set's box.
    Cold([i64; 3]),
    /// A set that changed a little (a Lloyd round, a move): from the centre `c` of its sphere
    /// before, first step 1/32 of the box, and the other candidates only when `candidates`.
    Warm {
        /// The centre before (1/Q voxel).
        c: [i64; 3],
        /// Also try the candidates of a cold start.
        candidates: bool,
    },
}

/// The first step of the pattern search, as a fraction of the set's box: cold and warm.
const COLD_STEP: i64 = 8;
/// Measured on 34 shapes (Al.100, the 64³ and 128³ gallery): a refit that goes on from the
/// sphere before, in small steps, instead of from the centroid in big ones ends each Lloyd round
/// nearer the last, so the rounds go on falling: 2–7 % less excess at 64 to 512 spheres, for
/// fewer evaluations (1/8 of the box: tighter at 512 still, 1.25× the time).
const WARM_STEP: i64 = 32;
/// Big balls are scored on a subset of rows, this many to twice as many across (the score only
/// picks the centre: radii and the level's error stay exact). Measured on the same 34 shapes
/// against 24: as tight on average (±5 % shape by shape, either way), a third less build time.
const SCORE_ROWS: i64 = 12;

/// The pattern search also tries the diagonal moves ([`diagonals`]) while its step is at
/// least this long (1/Q voxel units: one voxel). Measured on 34 shapes (Al.100, the 64³ and
/// 128³ gallery) against the axis moves alone: ×1.00 / ×0.99 / ×0.76 excess at 8 / 64 / 512
/// spheres for 1.05× the CPU time; with the diagonals at every step down to 1/8 voxel,
/// ×1.00 / ×0.98 / ×0.73 for 1.29×.
const DIAGONAL_STEP: i64 = Q;

/// A leaf set (the voxels of one leaf's power label), or a group of them (a coarse level's
/// piece, [`Unit::group_of`]): a ball that holds it and the voxels that can be farthest from a
/// centre.
pub struct Unit {
    /// A ball that holds the set: a leaf set's leaf ball (inscribed), a group's ball about its
    /// box centre.
    pub ball: FBall,
    /// The largest leaf ball (inscribed: the object holds it) among the leaf sets it is made
    /// of: the seeds of a cover. The leaf ball for a leaf set.
    pub seed: FBall,
    /// Voxels of the set that can be farthest from any centre: the ends of its rows that may
    /// be corners of its convex hull, in row order (converted once: every fit reads them).
    pub pts: Pts,
    /// The set's bounding box (voxel coordinates, inclusive).
    pub lo: [i64; 3],
    /// Upper corner of the bounding box.
    pub hi: [i64; 3],
    /// Voxel count and coordinate sums of the set (for centroids).
    pub count: u64,
    /// Sums of the voxel coordinates over the set.
    pub sum: [i64; 3],
}

/// Points as three coordinate arrays in 1/Q voxel, in doubles: every squared distance to a
/// centre on the 1/Q lattice is an integer below 2^53, so exact, and the arrays let the
/// compiler use vector instructions for the farthest-point scans that dominate the fits.
#[derive(Default)]
pub struct Pts {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Pts {
    fn push(&mut self, p: [i32; 3]) {
        self.x.push((p[0] as i64 * Q) as f64);
        self.y.push((p[1] as i64 * Q) as f64);
        self.z.push((p[2] as i64 * Q) as f64);
    }

    /// The voxel coordinates of point `i`.
    fn voxel(&self, i: usize) -> [i64; 3] {
        [self.x[i], self.y[i], self.z[i]].map(|v| v as i64 / Q)
    }

    /// The coordinate arrays cut to one length (so that indexing them needs no bounds test
    /// in the scans) and the squared distance (1/Q² units) of point `k` from `c`: the one
    /// expression both scans below use, so that the first one's largest value is found again
    /// by the second.
    #[inline(always)]
    fn d2(&self) -> impl Fn(usize, [f64; 3]) -> f64 + '_ {
        let n = self.x.len();
        let (xs, ys, zs) = (&self.x[..n], &self.y[..n], &self.z[..n]);
        move |k, c| {
            let (dx, dy, dz) = (xs[k] - c[0], ys[k] - c[1], zs[k] - c[2]);
            dx * dx + dy * dy + dz * dz
        }
    }

    /// The largest squared distance (1/Q² units) from `c` to the points (−1 when none), in
    /// four independent lanes.
    fn max_d2(&self, c: [i64; 3]) -> i64 {
        let c = c.map(|v| v as f64);
        let (n, e) = (self.x.len(), self.d2());
        let mut acc = [-1.0f64; 4];
        let full = n / 4 * 4;
        for k in (0..full).step_by(4) {
            for (l, a) in acc.iter_mut().enumerate() {
                let v = e(k + l, c);
                *a = if v > *a { v } else { *a };
            }
        }
        for k in full..n {
            let v = e(k, c);
            acc[0] = if v > acc[0] { v } else { acc[0] };
        }
        acc.iter().fold(-1.0f64, |m, &v| if v > m { v } else { m }) as i64
    }

    /// The squared distance (1/Q² units) from `c` to the first point (−1 when none): a lower
    /// bound of [`max_d2`](Self::max_d2) at the cost of one distance.
    pub fn first_d2(&self, c: [i64; 3]) -> i64 {
        if self.x.is_empty() {
            return -1;
        }
        (self.d2())(0, c.map(|v| v as f64)) as i64
    }

    /// The first point at squared distance `d2` from `c`.
    fn first_at(&self, c: [i64; 3], d2: i64) -> usize {
        let (c, e) = (c.map(|v| v as f64), self.d2());
        (0..self.x.len())
            .find(|&k| e(k, c) == d2 as f64)
            .expect("a point at the largest distance")
    }
}

impl Unit {
    /// A unit of no voxels yet, held by `ball`.
    fn empty(ball: FBall) -> Unit {
        Unit {
            ball,
            seed: ball,
            pts: Pts::default(),
            lo: [i64::MAX; 3],
            hi: [i64::MIN; 3],
            count: 0,
            sum: [0; 3],
        }
    }

    /// The union of the leaf sets `ids` as one unit, held by `ball` (which must hold them):
    /// a finer level's set, as the smallest piece a coarser level's sets are made of.
    pub fn union_of(units: &[Unit], ids: &[u32], ball: FBall) -> Unit {
        let u = Unit::merged(units, ids, ball);
        // The farthest-voxel scans skip a unit by its ball: the ball must hold it (its kept
        // points include every corner of its hull).
        debug_assert!((0..u.pts.x.len()).all(|i| dist2(u.pts.voxel(i), ball.c) <= ball.r2));
        u
    }

    /// The union of the leaf sets `ids` as one unit (see [`union_of`](Self::union_of)), held
    /// by the ball about its bounding box's centre through its farthest voxel.
    pub fn group_of(units: &[Unit], ids: &[u32]) -> Unit {
        if let [k] = *ids {
            return Unit::union_of(units, ids, units[k as usize].ball);
        }
        let mut u = Unit::merged(units, ids, FBall { c: [0; 3], r2: 0 });
        let c: [i64; 3] = std::array::from_fn(|a| (u.lo[a] + u.hi[a]) * Q / 2);
        u.ball = FBall {
            c,
            r2: max_dist2(&u.pts, c),
        };
        u
    }

    /// The union of the leaf sets `ids`, its ball set to `ball` as given.
    fn merged(units: &[Unit], ids: &[u32], ball: FBall) -> Unit {
        let mut u = Unit::empty(ball);
        u.seed.r2 = i64::MIN;
        for &k in ids {
            let v = &units[k as usize];
            if v.seed.r2 > u.seed.r2 {
                u.seed = v.seed;
            }
            // (The farthest voxel of a union is the farthest voxel of one of its sets.)
            u.pts.x.extend_from_slice(&v.pts.x);
            u.pts.y.extend_from_slice(&v.pts.y);
            u.pts.z.extend_from_slice(&v.pts.z);
            u.count += v.count;
            for a in 0..3 {
                u.lo[a] = u.lo[a].min(v.lo[a]);
                u.hi[a] = u.hi[a].max(v.hi[a]);
                u.sum[a] += v.sum[a];
            }
        }
        // Of the sets' hull corners, only those of the union's hull can be farthest (kept in
        // order: the first farthest voxel stays the first).
        let vox: Vec<[i32; 3]> = (0..u.pts.x.len())
            .map(|i| u.pts.voxel(i).map(|v| v as i32))
            .collect();
        let keep = may_be_vertex(&vox);
        let mut pts = Pts::default();
        for (q, k) in vox.into_iter().zip(keep) {
            if k {
                pts.push(q);
            }
        }
        u.pts = pts;
        u
    }
}

/// The leaf sets from each object voxel's leaf `cl` (leaf balls `balls`).
pub fn units(obj: &Objects, cl: &[u32], balls: &[FBall]) -> Vec<Unit> {
    let n = balls.len();
    let parts: Vec<Vec<(u32, [i32; 3])>> = obj
        .chunks()
        .into_par_iter()
        .map(|rows| {
            let mut out: Vec<(u32, [i32; 3])> = Vec::new();
            let mut seen: Vec<(u32, u16, u16)> = Vec::new();
            for r in rows {
                let (y, z) = obj.row_yz(r);
                let (y, z) = (y as i32, z as i32);
                seen.clear();
                let range = obj.row(r);
                for i in range.clone() {
                    let (c, x) = (cl[i], obj.xs[i]);
                    match seen.iter_mut().find(|s| s.0 == c) {
                        Some(s) => s.2 = x,
                        None => seen.push((c, x, x)),
                    }
                }
                for &(c, a, b) in &seen {
                    out.push((c, [a as i32, y, z]));
                    if b != a {
                        out.push((c, [b as i32, y, z]));
                    }
                }
            }
            out
        })
        .collect();
    let mut units: Vec<Unit> = balls.iter().map(|&ball| Unit::empty(ball)).collect();
    let mut ends: Vec<Vec<[i32; 3]>> = vec![Vec::new(); n];
    for p in parts {
        for (c, q) in p {
            let u = &mut units[c as usize];
            // The farthest-voxel scans skip a leaf set by its ball: the ball must hold it.
            debug_assert!(dist2(q.map(|v| v as i64), u.ball.c) <= u.ball.r2);
            ends[c as usize].push(q);
            for a in 0..3 {
                u.lo[a] = u.lo[a].min(q[a] as i64);
                u.hi[a] = u.hi[a].max(q[a] as i64);
            }
        }
    }
    // Only the row ends that may be corners of the set's hull can be farthest from a centre;
    // kept in their order, so a scan finds the same first farthest voxel.
    units
        .par_iter_mut()
        .zip(ends.into_par_iter())
        .for_each(|(u, e)| {
            let keep = may_be_vertex(&e);
            for (q, k) in e.into_iter().zip(keep) {
                if k {
                    u.pts.push(q);
                }
            }
        });
    // Counts and sums.
    let sums = obj
        .chunks()
        .into_par_iter()
        .map(|rows| {
            let mut s = vec![(0u64, [0i64; 3]); n];
            for r in rows {
                let (y, z) = obj.row_yz(r);
                for i in obj.row(r) {
                    let e = &mut s[cl[i] as usize];
                    e.0 += 1;
                    e.1[0] += obj.xs[i] as i64;
                    e.1[1] += y;
                    e.1[2] += z;
                }
            }
            s
        })
        .reduce(
            || vec![(0u64, [0i64; 3]); n],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    x.0 += y.0;
                    for k in 0..3 {
                        x.1[k] += y.1[k];
                    }
                }
                a
            },
        );
    for (u, (c, s)) in units.iter_mut().zip(sums) {
        u.count = c;
        u.sum = s;
    }
    units
}

/// The voxels of a set that can be farthest from a centre, grouped by unit with each
/// group's bounding ball (its unit's ball), so that a query skips the groups that cannot hold the
/// farthest voxel. Exact.
struct Far<'a> {
    /// Leaf-set groups, farthest reach from `m` first: (reach, group).
    order: Vec<(f64, usize)>,
    /// A reference point (the set's centroid).
    m: [i64; 3],
    pts: Vec<&'a Pts>,
    /// Each group's bounding ball: centre (1/Q voxel) and radius with a margin.
    balls: Vec<([i64; 3], f64)>,
}

impl<'a> Far<'a> {
    fn new(units: &'a [Unit], kids: &[u32]) -> Far<'a> {
        let (mut n, mut s) = (0u64, [0i64; 3]);
        for &k in kids {
            n += units[k as usize].count;
            for a in 0..3 {
                s[a] += units[k as usize].sum[a];
            }
        }
        let m: [i64; 3] =
            std::array::from_fn(|a| ((s[a] as f64 / n.max(1) as f64) * Q as f64).round() as i64);
        let mut order: Vec<(f64, usize)> = kids
            .iter()
            .enumerate()
            .map(|(g, &k)| {
                let b = units[k as usize].ball;
                let dd: i64 = (0..3).map(|a| (b.c[a] - m[a]).pow(2)).sum();
                ((dd as f64).sqrt() + (b.r2.max(0) as f64).sqrt() + 1.0, g)
            })
            .collect();
        order.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
        Far {
            order,
            m,
            pts: kids.iter().map(|&k| &units[k as usize].pts).collect(),
            balls: kids
                .iter()
                .map(|&k| {
                    let b = units[k as usize].ball;
                    (b.c, (b.r2.max(0) as f64).sqrt() + 1.0)
                })
                .collect(),
        }
    }

    /// The farthest voxel from `c` and its squared distance (1/Q² units): the first in scan
    /// order of those at the largest distance. Groups come in decreasing reach from `m`; a
    /// voxel of a group of reach `ρ` is at most `ρ + |m − c|` from `c`, so the scan stops once
    /// that cannot beat the best. `lb`, a squared distance some voxel of the set is known to
    /// reach (or −1), also skips every group that cannot reach it: the answer is the same.
    fn farthest(&self, c: [i64; 3], lb: i64) -> ([i64; 3], i64) {
        let dm: i64 = (0..3).map(|a| (self.m[a] - c[a]).pow(2)).sum();
        let dm = (dm as f64).sqrt();
        let lbf = lb as f64;
        let mut best = ([0i64; 3], -1i64);
        for &(reach, g) in &self.order {
            let ub = reach + dm;
            // (Before any best, `best.1` is −1 and only `lb` can stop the scan.)
            if ub * ub <= best.1 as f64 || ub * ub < lbf {
                break;
            }
            // This group's own bound: its ball's far side from `c`.
            let (bc, br) = self.balls[g];
            let dd: i64 = (0..3).map(|a| (bc[a] - c[a]).pow(2)).sum();
            let u = (dd as f64).sqrt() + br;
            if u * u <= best.1 as f64 || u * u < lbf {
                continue;
            }
            // As a scan that keeps the first point of a larger distance: the group's first
            // point at its largest distance, if that beats the best.
            let e = self.pts[g].max_d2(c);
            if e > best.1 {
                best = (self.pts[g].voxel(self.pts[g].first_at(c, e)), e);
            }
        }
        best
    }
}

/// The last few distinct farthest voxels of one fit.
#[derive(Default)]
struct Hot(std::cell::RefCell<Vec<[i64; 3]>>);

impl Hot {
    /// The largest squared distance from `c` to them, −1 when there are none.
    fn lb(&self, c: [i64; 3]) -> i64 {
        self.0
            .borrow()
            .iter()
            .map(|&p| dist2(p, c))
            .max()
            .unwrap_or(-1)
    }

    /// Remembers `p`, the farthest voxel at squared distance `e` (none when `e` < 0: an
    /// empty set).
    fn add(&self, p: [i64; 3], e: i64) {
        if e < 0 {
            return;
        }
        let mut h = self.0.borrow_mut();
        if !h.contains(&p) {
            if h.len() == 8 {
                h.remove(0);
            }
            h.push(p);
        }
    }
}

pub(super) fn max_dist2(pts: &Pts, c: [i64; 3]) -> i64 {
    pts.max_d2(c).max(0)
}

/// The pattern search's diagonal moves: the corner directions `{−1, 1}^d` (none in 1-D), x
/// varying fastest. Measured on 34 shapes (Al.100, the 64³ and 128³ gallery) against the edge
/// diagonals too (two non-zero components): tighter at 64 and 512 spheres (×0.988, ×0.945) for
/// 0.92× the CPU time.
fn diagonals(d: usize) -> &'static [[i64; 3]] {
    const PLANE: [[i64; 3]; 4] = [[-1, -1, 0], [1, -1, 0], [-1, 1, 0], [1, 1, 0]];
    const SPACE: [[i64; 3]; 8] = [
        [-1, -1, -1],
        [1, -1, -1],
        [-1, 1, -1],
        [1, 1, -1],
        [-1, -1, 1],
        [1, -1, 1],
        [-1, 1, 1],
        [1, 1, 1],
    ];
    match d {
        2 => &PLANE,
        3 => &SPACE,
        _ => &[],
    }
}

/// The scored counts of the candidate balls of one level: the ways of cutting a set and
/// their Lloyd rounds fit overlapping sets, whose searches score the same balls again (about
/// one count in six on bunny-128). A count stopped early is kept as a lower bound.
#[derive(Default)]
pub struct Counts {
    shards: [Mutex<HashMap<([i32; 3], i64, i64), Count>>; 16],
}

#[derive(Clone, Copy)]
enum Count {
    /// The count.
    Exact(u64),
    /// Above this bound (a count stopped early).
    Above(u64),
}

impl Counts {
    /// [`FBall::excess_below`] of `b` with stride `st` and bound `cap`: the same answer, from
    /// an earlier count of the same ball where it decides.
    fn excess_below(&self, obj: &Objects, b: FBall, st: i64, cap: u64) -> Option<u64> {
        let key = (b.c.map(|v| v as i32), b.r2, st);
        let h = (b.c[0] ^ b.c[1].rotate_left(21) ^ b.c[2].rotate_left(42) ^ b.r2) as u64;
        let shard = &self.shards[(h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 60) as usize];
        let lock = || shard.lock().unwrap_or_else(|e| e.into_inner());
        // (A count above `cap` stops early, so the one bound known is kept.)
        let known = lock().get(&key).copied();
        let floor = match known {
            Some(Count::Exact(v)) => return (v <= cap).then_some(v),
            Some(Count::Above(l)) if cap <= l => return None,
            Some(Count::Above(l)) => l,
            None => 0,
        };
        let r = b.excess_below(obj, st, cap);
        let entry = match r {
            Some(v) => Count::Exact(v),
            None => Count::Above(cap.max(floor)),
        };
        lock().insert(key, entry);
        r
    }
}

/// Fits a sphere to the union of the leaf sets `kids`: the centre among a few candidates (and a
/// pattern search when `search`), as [`Start`] says, with the least excess of its own ball; the
/// radius is the exact largest distance. Also returns the ball's excess as scored (exact for
/// small sets, sampled rows for large ones).
pub(super) fn fit_parent(
    obj: &Objects,
    units: &[Unit],
    counts: &Counts,
    kids: &[u32],
    from: Start,
    search: bool,
) -> (FBall, u64) {
    let (start, candidates, first_step) = match from {
        Start::Cold(c) => (c, true, COLD_STEP),
        Start::Warm { c, candidates } => (c, candidates, WARM_STEP),
    };
    let d = obj.d;
    let far = Far::new(units, kids);
    let (mut n, mut s) = (0u64, [0i64; 3]);
    let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
    for &k in kids {
        let u = &units[k as usize];
        n += u.count;
        for a in 0..3 {
            s[a] += u.sum[a];
        }
    }
    for &k in kids {
        let u = &units[k as usize];
        for a in 0..3 {
            lo[a] = lo[a].min(u.lo[a]);
            hi[a] = hi[a].max(u.hi[a]);
        }
    }
    let mut cands = vec![start];
    // The farthest voxels found so far in this fit: lower bounds of the radius at any centre.
    let hot = Hot::default();
    if candidates {
        let centroid: [i64; 3] = std::array::from_fn(|a| {
            if a < d {
                ((s[a] as f64 / n.max(1) as f64) * Q as f64).round() as i64
            } else {
                0
            }
        });
        let boxc: [i64; 3] =
            std::array::from_fn(|a| if a < d { (lo[a] + hi[a]) * Q / 2 } else { 0 });
        cands.push(centroid);
        cands.push(boxc);
        cands.push(std::array::from_fn(|a| (centroid[a] + boxc[a]) / 2));
        // Approximate minimum enclosing ball (Bădoiu–Clarkson) on the extreme voxels.
        let mut m = [boxc[0] as f64, boxc[1] as f64, boxc[2] as f64];
        for it in 1..=24 {
            let c: [i64; 3] = std::array::from_fn(|a| m[a].round() as i64);
            let (p, e) = far.farthest(c, hot.lb(c));
            hot.add(p, e);
            for a in 0..d {
                m[a] += ((p[a] * Q) as f64 - m[a]) / (it as f64 + 1.0);
            }
        }
        cands.push(std::array::from_fn(|a| m[a].round() as i64));
    }
    let extent = (0..3).map(|a| hi[a] - lo[a]).max().unwrap_or(0);
    let rough = (extent / SCORE_ROWS).max(1);
    // Scores above `cap` (the best so far) stop early and read as u64::MAX: never chosen.
    // The farthest voxels found so far give a lower bound of the radius at little cost, and
    // a ball of that radius already worse than `cap` is rejected without the exact radius
    // (the excess only grows with the radius, so the exact one would be rejected too).
    let eval = |c: [i64; 3], cap: u64| {
        let lb = hot.lb(c);
        let mut early = None;
        if lb >= 0 && cap < u64::MAX {
            let b = FBall { c, r2: lb };
            match counts.excess_below(obj, b, rough, cap) {
                None => return (u64::MAX, b),
                Some(e) => early = Some((lb, e)),
            }
        }
        let (p, r2) = far.farthest(c, lb);
        hot.add(p, r2);
        let b = FBall { c, r2 };
        match early {
            Some((lb, e)) if lb == r2 => (e, b),
            _ => (
                counts.excess_below(obj, b, rough, cap).unwrap_or(u64::MAX),
                b,
            ),
        }
    };
    let mut best = (u64::MAX, FBall { c: start, r2: 0 });
    for (i, &c) in cands.iter().enumerate() {
        if cands[..i].contains(&c) {
            continue;
        }
        let e = eval(c, best.0);
        if (e.0, e.1.r2) < (best.0, best.1.r2) || best.0 == u64::MAX {
            best = e;
        }
        // Only a capped evaluation is rejected (with a ball too small to hold the set), and
        // the first one is uncapped: a rejected ball can never be taken.
        debug_assert!(best.0 < u64::MAX);
    }
    if search {
        let mut step = (extent * Q / first_step).max(1);
        let mut evals = 0;
        let mut seen = vec![best];
        // Measured on Al.100, bunny and dragon at 8–512 spheres: 48 steps cut the coarse levels'
        // excess 5–20 % against 24; more do not help.
        let budget = if kids.len() > 8 { 48 } else { 24 };
        // Scores centre `c` and takes it when it beats `best`. The search steps back onto
        // centres it has scored: score each once.
        let mut try_at = |c: [i64; 3], best: &mut (u64, FBall), evals: &mut usize| {
            let e = match seen.iter().find(|s| s.1.c == c) {
                Some(&s) => s,
                None => {
                    let e = eval(c, best.0);
                    seen.push(e);
                    e
                }
            };
            *evals += 1;
            let better = (e.0, e.1.r2) < (best.0, best.1.r2);
            if better {
                *best = e;
            }
            better
        };
        while step >= 1 && evals < budget {
            let mut moved = false;
            for a in 0..d {
                for sgn in [-1i64, 1] {
                    let mut c = best.1.c;
                    c[a] += sgn * step;
                    moved |= try_at(c, &mut best, &mut evals);
                }
            }
            // Stuck along the axes: the minimum often lies along a ridge between them (a
            // corner piece of a box-like object wants its centre moved along the diagonal,
            // where every axis step moves the farthest voxel away), so the corner directions
            // are tried, the first that improves taken, before the step halves.
            if !moved && step >= DIAGONAL_STEP {
                for v in diagonals(d) {
                    let c: [i64; 3] = std::array::from_fn(|a| best.1.c[a] + v[a] * step);
                    if try_at(c, &mut best, &mut evals) {
                        moved = true;
                        break;
                    }
                }
            }
            if !moved {
                step /= 2;
            }
        }
    }
    (best.1, best.0)
}

#[cfg(test)]
mod tests {
    use super::diagonals;

    /// The diagonal moves: every corner direction of the dimension once, none in 1-D.
    #[test]
    fn diagonals_are_the_corner_directions() {
        assert!(diagonals(1).is_empty());
        for d in 2..=3 {
            let v = diagonals(d);
            assert_eq!(v.len(), 1 << d);
            for (i, a) in v.iter().enumerate() {
                assert!(a[..d].iter().all(|&c| c == 1 || c == -1), "{a:?}");
                assert!(a[d..].iter().all(|&c| c == 0), "{a:?}");
                assert!(!v[..i].contains(a), "{a:?} twice");
            }
        }
    }
}
