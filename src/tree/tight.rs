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
    let msg = format!("leaves: {} spheres (the RDMA of {dims:?})", leaves.len());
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
