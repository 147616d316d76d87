//! The tight tree: the exact RDMA of the input as leaves (medial axis on the backend), every
//! object voxel in the leaf set of its power label, then the coarser levels top down by
//! splitting those sets (see `divide.rs`), sized 1, B, B², … (or up to an exact budget).
use super::divide::divide;
use super::fit::units;
use super::lattice::{radius_of, Q};
use super::objects::Objects;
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
    objects: &Objects,
    opts: &BuildOptions,
    st: &mut BuildStats,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<Work>> {
    let d = grid.d();
    let t = Instant::now();
    let (labels, balls) = backend.medial_axis(finest, opts.border)?;
    st.medial_axis += t.elapsed();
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
    let leaf_balls: Vec<_> = grids.iter().zip(&balls).map(|(g, b)| leaf_fball(g, b.r2 as i64)).collect();
    let mut leaves: Vec<Sphere> = grids
        .into_iter()
        .zip(&balls)
        .map(|(g, b)| leaf_sphere(g, b.r2 as i64, d))
        .collect();
    progress(&format!("leaves: {} spheres (the RDMA of {dims:?})", leaves.len()));

    let t = Instant::now();
    let units = units(objects, &set, &leaf_balls);
    drop(set);
    let sizes = targets(units.len(), opts.branch, opts.max_spheres);
    let snaps = divide(objects, &units, &sizes);
    drop(units);
    st.fitting += t.elapsed();
    let mut levels: Vec<Work> = Vec::new();
    let keep_leaves = opts.max_spheres.is_none_or(|k| k >= leaves.len());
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
                radius: radius_of(b.r2),
                parent: (j > 0).then(|| s.parent[i]),
                grid: (0..d)
                    .map(|a| (b.c[a] as f64 / Q as f64).round().clamp(0.0, dims[a] as f64 - 1.0) as u32)
                    .collect(),
                r2: 0,
                dag_parents: None,
            })
            .collect();
        progress(&format!("level {j}: {} spheres (fitted)", s.balls.len()));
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
    Ok(levels)
}

/// Grows every parent until it holds each child sphere (G2), finest level first.
fn nest(levels: &mut [Work]) {
    for li in 0..levels.len().saturating_sub(1) {
        let (fine, coarse) = levels.split_at_mut(li + 1);
        let (fine, coarse) = (&fine[li], &mut coarse[0]);
        for (s, b) in fine.spheres.iter().zip(&fine.fballs) {
            let Some(p) = s.parent else { continue };
            let pb = &mut coarse.fballs[p as usize];
            let dd: i64 = (0..3).map(|a| (pb.c[a] - b.c[a]).pow(2)).sum();
            // The child's real radius, in 1/Q units.
            let rc = s.radius * Q as f64;
            let need = ((dd as f64).sqrt() + rc).powi(2).ceil() as i64 + 2;
            if need > pb.r2 {
                pb.r2 = need;
            }
        }
        for (s, b) in coarse.spheres.iter_mut().zip(&coarse.fballs) {
            s.radius = radius_of(b.r2);
        }
    }
}
