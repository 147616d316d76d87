//! Tight levels: every object voxel belongs to one sphere of every level, and each sphere is
//! fitted to its voxels (exact largest distance from a centre chosen by its own excess). A
//! level's voxel sets are unions of the finer level's sets (one parent per child), so every
//! voxel's chain of parents contains it (path coverage, G2p) and every level covers the object
//! (G1) by construction. Lloyd rounds move whole children between parents where that lowers
//! the level's excess.
use super::lattice::{dist2, FBall, Q};
use super::objects::Objects;
use rayon::prelude::*;

/// Effort knobs of the fit (defaults in [`FitParams::default`]).
#[derive(Clone, Copy, Debug)]
pub struct FitParams {
    /// Lloyd rounds (reassign children, refit) per level.
    pub rounds: usize,
    /// Levels with at most this many parents get a pattern search of every centre.
    pub search_max_parents: usize,
    /// Children × parents up to which a level's children are reassigned.
    pub reassign_max_pairs: usize,
}

impl Default for FitParams {
    fn default() -> Self {
        FitParams {
            rounds: std::env::var("HDMA_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(4),
            search_max_parents: 4096,
            reassign_max_pairs: 40_000_000,
        }
    }
}

/// One child of the level being fitted: its sphere and the extreme voxels of its set.
pub struct Unit {
    /// The child's sphere.
    pub ball: FBall,
    /// Voxels of the child's set that can be farthest from any centre: the two ends of every
    /// row it holds (linear grid indices).
    pub extremes: Vec<u32>,
    /// Voxel count and coordinate sums of the set (for centroids).
    pub count: u64,
    pub sum: [i64; 3],
}

/// A fitted level: the kept parents and each child's parent among them.
pub struct Fitted {
    /// Kept parents' spheres.
    pub balls: Vec<FBall>,
    /// Index of each kept parent among the candidates (pyramid balls).
    pub origin: Vec<u32>,
    /// Each child's parent (index into `balls`).
    pub parent: Vec<u32>,
    /// Lattice points of the level's union outside the object.
    pub excess: u64,
}

pub(super) fn coords(obj: &Objects, i: u32) -> [i64; 3] {
    let i = i as usize;
    let [x, y, _] = obj.dims;
    [(i % x) as i64, ((i / x) % y) as i64, (i / (x * y)) as i64]
}

/// The units of a level from each object voxel's child `cl` (`n` children with spheres `balls`).
pub fn units(obj: &Objects, cl: &[u32], balls: &[FBall]) -> Vec<Unit> {
    let n = balls.len();
    let parts: Vec<Vec<(u32, u32)>> = obj
        .chunks()
        .into_par_iter()
        .map(|rows| {
            let mut out = Vec::new();
            let mut seen: Vec<(u32, u16, u16)> = Vec::new();
            for r in rows {
                seen.clear();
                let range = obj.row(r);
                for i in range.clone() {
                    let (c, x) = (cl[i], obj.xs[i]);
                    match seen.iter_mut().find(|s| s.0 == c) {
                        Some(s) => s.2 = x,
                        None => seen.push((c, x, x)),
                    }
                }
                let base = (r * obj.dims[0]) as u32;
                for &(c, a, b) in &seen {
                    out.push((c, base + a as u32));
                    if b != a {
                        out.push((c, base + b as u32));
                    }
                }
            }
            out
        })
        .collect();
    let mut units: Vec<Unit> = balls
        .iter()
        .map(|&ball| Unit {
            ball,
            extremes: Vec::new(),
            count: 0,
            sum: [0; 3],
        })
        .collect();
    for p in parts {
        for (c, i) in p {
            units[c as usize].extremes.push(i);
        }
    }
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

pub(super) fn max_dist2(pts: &[[i64; 3]], c: [i64; 3]) -> i64 {
    pts.iter().map(|&v| dist2(v, c)).max().unwrap_or(0)
}

/// Fits one parent to the voxels of its children: the centre among a few candidates (and a
/// pattern search when `search`) with the least excess of its own ball, radius the exact
/// largest distance.
pub(super) fn fit_parent(
    obj: &Objects,
    units: &[Unit],
    kids: &[u32],
    start: [i64; 3],
    scale: u64,
    search: bool,
) -> FBall {
    let d = obj.d;
    let pts: Vec<[i64; 3]> = kids
        .iter()
        .flat_map(|&k| units[k as usize].extremes.iter().map(|&i| coords(obj, i)))
        .collect();
    let (mut n, mut s) = (0u64, [0i64; 3]);
    let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
    for &k in kids {
        let u = &units[k as usize];
        n += u.count;
        for a in 0..3 {
            s[a] += u.sum[a];
        }
    }
    for p in &pts {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let mut cands = vec![start];
    let centroid: [i64; 3] = std::array::from_fn(|a| {
        if a < d {
            ((s[a] as f64 / n.max(1) as f64) * Q as f64).round() as i64
        } else {
            0
        }
    });
    let boxc: [i64; 3] = std::array::from_fn(|a| if a < d { (lo[a] + hi[a]) * Q / 2 } else { 0 });
    cands.push(centroid);
    cands.push(boxc);
    cands.push(std::array::from_fn(|a| (centroid[a] + boxc[a]) / 2));
    // Approximate minimum enclosing ball (Bădoiu–Clarkson) on the extreme voxels.
    let mut m = [boxc[0] as f64, boxc[1] as f64, boxc[2] as f64];
    for it in 1..=48 {
        let far = pts
            .iter()
            .max_by_key(|&&v| dist2(v, std::array::from_fn(|a| m[a].round() as i64)))
            .copied()
            .unwrap_or([0; 3]);
        for a in 0..d {
            m[a] += ((far[a] * Q) as f64 - m[a]) / (it as f64 + 1.0);
        }
    }
    cands.push(std::array::from_fn(|a| m[a].round() as i64));
    // Big balls are scored on a subset of rows (about 24 across): the score only picks the
    // centre; radii and the level's error stay exact.
    let rough = (((hi[0] - lo[0]).max(hi[1] - lo[1]).max(hi[2] - lo[2])) / 24).max(1);
    let eval = |c: [i64; 3]| {
        let b = FBall {
            c,
            r2: max_dist2(&pts, c),
        };
        (b.excess_sampled(obj, rough), b)
    };
    let mut best = cands
        .into_iter()
        .map(eval)
        .min_by_key(|(e, b)| (*e, b.r2))
        .expect("candidates");
    if search {
        let mut step = if scale == 0 {
            // Scale from the set's extent: an eighth of its box.
            ((0..d).map(|a| hi[a] - lo[a]).max().unwrap_or(0) * Q / 8).max(1)
        } else {
            (Q * scale as i64).max(1)
        };
        let mut evals = 0;
        while step >= 1 && evals < 36 {
            let mut moved = false;
            for a in 0..d {
                for sgn in [-1i64, 1] {
                    let mut c = best.1.c;
                    c[a] += sgn * step;
                    let e = eval(c);
                    evals += 1;
                    if (e.0, e.1.r2) < (best.0, best.1.r2) {
                        best = e;
                        moved = true;
                    }
                }
            }
            if !moved {
                step /= 2;
            }
        }
    }
    best.1
}

/// Fits the parents of a level. `init` gives each child's first parent among `starts.len()`
/// candidates (the pyramid's balls, `starts` their centres); `scale` is the level's scale.
pub fn fit_level(
    obj: &Objects,
    units: &[Unit],
    init: &[u32],
    starts: &[[i64; 3]],
    scale: u64,
    params: &FitParams,
    nested: bool,
) -> Fitted {
    let np = starts.len();
    let mut assign = init.to_vec();
    let search = np <= params.search_max_parents;
    let reassign = units.len().saturating_mul(np) <= params.reassign_max_pairs;
    let rounds = if reassign { params.rounds.max(1) } else { 1 };
    let mut best: Option<Fitted> = None;
    let mut centres: Vec<[i64; 3]> = starts.to_vec();
    for round in 0..rounds {
        let mut kids: Vec<Vec<u32>> = vec![Vec::new(); np];
        for (k, &p) in assign.iter().enumerate() {
            kids[p as usize].push(k as u32);
        }
        let balls: Vec<Option<FBall>> = kids
            .par_iter()
            .enumerate()
            .map(|(p, ks)| {
                (!ks.is_empty()).then(|| {
                    let mut b = fit_parent(obj, units, ks, centres[p], scale, search);
                    if nested {
                        for &k in ks {
                            let u = &units[k as usize].ball;
                            let dd: i64 = (0..3).map(|a| (b.c[a] - u.c[a]).pow(2)).sum();
                            let need = ((dd as f64).sqrt() + (u.r2 as f64).sqrt()).powi(2);
                            let need = need.ceil() as i64 + 2;
                            b.r2 = b.r2.max(need);
                        }
                    }
                    b
                })
            })
            .collect();
        for (p, b) in balls.iter().enumerate() {
            if let Some(b) = b {
                centres[p] = b.c;
            }
        }
        // Compact.
        let mut new_index = vec![u32::MAX; np];
        let mut kept = Vec::new();
        let mut origin = Vec::new();
        for (p, b) in balls.iter().enumerate() {
            if let Some(b) = b {
                new_index[p] = kept.len() as u32;
                kept.push(*b);
                origin.push(p as u32);
            }
        }
        let parent: Vec<u32> = assign.iter().map(|&p| new_index[p as usize]).collect();
        let excess = if rounds > 1 {
            let (lat, ino) = super::lattice::union_counts(obj, &kept);
            lat - ino
        } else {
            0
        };
        let better = best.as_ref().is_none_or(|b| excess < b.excess);
        if better {
            best = Some(Fitted {
                balls: kept,
                origin,
                parent,
                excess,
            });
        }
        if round + 1 == rounds {
            break;
        }
        // Reassign every child to the parent that needs to grow least (in power) to hold it.
        let live: Vec<(usize, FBall)> = balls
            .iter()
            .enumerate()
            .filter_map(|(p, b)| b.map(|b| (p, b)))
            .collect();
        let next: Vec<u32> = units
            .par_iter()
            .zip(assign.par_iter())
            .map(|(u, &cur)| {
                let pts: Vec<[i64; 3]> = u.extremes.iter().map(|&i| coords(obj, i)).collect();
                let cost = |b: &FBall| max_dist2(&pts, b.c) - b.r2;
                let mut bp = cur;
                let mut bc = balls[cur as usize].map(|b| cost(&b)).unwrap_or(i64::MAX);
                let ru = (u.ball.r2 as f64).sqrt();
                for &(p, b) in &live {
                    if p as u32 == cur {
                        continue;
                    }
                    let dd: i64 = (0..3).map(|a| (b.c[a] - u.ball.c[a]).pow(2)).sum();
                    let reach = (b.r2 as f64).sqrt() + ru;
                    if (dd as f64) > reach * reach {
                        continue;
                    }
                    let c = cost(&b);
                    if c < bc {
                        bc = c;
                        bp = p as u32;
                    }
                }
                bp
            })
            .collect();
        if next == assign {
            break;
        }
        assign = next;
    }
    best.expect("one round")
}
