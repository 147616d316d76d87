//! An exact sphere budget: the levels of at most `K` spheres, and below them the best cut of
//! the tree that fills `K`: some spheres of the finest such level replaced by their children.
//! Every sphere of the cut keeps a parent whose chain holds its voxels (G2p holds).
use super::lattice::{dist2, FBall};
use super::objects::Objects;
use super::progress::{Phase, Reporter};
use super::{BuildOptions, Level, Sphere, Work};
use crate::error::Result;
use rayon::prelude::*;
use std::collections::HashMap;

/// Cuts `levels` (finest first) to a budget of `k` spheres.
pub(super) fn cut(
    obj: &Objects,
    mut levels: Vec<Work>,
    k: usize,
    _opts: &BuildOptions,
    rep: &mut Reporter,
) -> Result<Vec<Work>> {
    let Some(a) = levels.iter().position(|w| w.spheres.len() <= k) else {
        return Ok(levels);
    };
    if a == 0 {
        // The finest level is within the budget; a coarser one may not be.
        return Ok(drop_over(levels, k));
    }
    let (fine, coarse) = (&levels[a - 1], &levels[a]);
    // Children of every coarse sphere, and what splitting it gains in own excess.
    let mut kids: Vec<Vec<usize>> = vec![Vec::new(); coarse.spheres.len()];
    for (i, s) in fine.spheres.iter().enumerate() {
        kids[s.parent.expect("linked") as usize].push(i);
    }
    let own: Vec<u64> = coarse.fballs.par_iter().map(|b| b.excess(obj)).collect();
    let fine_own: Vec<u64> = fine.fballs.par_iter().map(|b| b.excess(obj)).collect();
    let mut gains: Vec<(f64, usize)> = kids
        .iter()
        .enumerate()
        .filter(|(_, ks)| ks.len() > 1)
        .map(|(p, ks)| {
            let after: u64 = ks.iter().map(|&i| fine_own[i]).sum();
            let gain = own[p] as f64 - after as f64;
            (gain / (ks.len() - 1) as f64, p)
        })
        .collect();
    gains.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
    let mut count = coarse.spheres.len();
    let mut split = vec![false; coarse.spheres.len()];
    for &(g, p) in &gains {
        if g <= 0.0 {
            break;
        }
        if count + kids[p].len() - 1 <= k {
            count += kids[p].len() - 1;
            split[p] = true;
        }
    }
    // In the paper's trees a parent's voxels need not all lie in its own children (a child
    // picks its parent, Definition 3): a split that would leave a voxel uncovered is undone,
    // until the cut covers every object voxel (G1; with no split it is the coarse level).
    loop {
        let balls: Vec<FBall> = (0..coarse.spheres.len())
            .flat_map(|p| {
                if split[p] {
                    kids[p].iter().map(|&i| fine.fballs[i]).collect::<Vec<_>>()
                } else {
                    vec![coarse.fballs[p]]
                }
            })
            .collect();
        let missed = uncovered(obj, &balls);
        if missed.is_empty() {
            break;
        }
        let mut undone = false;
        for v in missed {
            // A split parent holds `v` (the coarse level covers it, an unsplit one would too).
            if let Some(p) = (0..coarse.spheres.len())
                .find(|&p| split[p] && dist2(v, coarse.fballs[p].c) <= coarse.fballs[p].r2)
            {
                split[p] = false;
                count -= kids[p].len() - 1;
                undone = true;
            }
        }
        if !undone {
            break;
        }
    }
    let mut spheres = Vec::with_capacity(count);
    let mut fballs = Vec::with_capacity(count);
    for (p, s) in coarse.spheres.iter().enumerate() {
        if split[p] {
            for &i in &kids[p] {
                let mut c = fine.spheres[i].clone();
                c.parent = Some(p as u32);
                c.dag_parents = None;
                spheres.push(c);
                fballs.push(fine.fballs[i]);
            }
        } else {
            let mut c = s.clone();
            c.parent = Some(p as u32);
            c.dag_parents = None;
            spheres.push(c);
            fballs.push(coarse.fballs[p]);
        }
    }
    let msg = format!(
        "budget {k}: {} spheres below the level of {} ({} split)",
        spheres.len(),
        coarse.spheres.len(),
        split.iter().filter(|&&s| s).count()
    );
    rep.say(Phase::Budget, 0, spheres.len(), 0.95, msg)?;
    let cut = Work {
        scale: fine.scale,
        dims: fine.dims.clone(),
        balls: Vec::new(),
        spheres,
        fballs,
        exact: false,
    };
    let mut out: Vec<Work> = levels.drain(a..).collect();
    out.insert(0, cut);
    Ok(drop_over(out, k))
}

/// `levels` (finest first) without the levels between the finest and the root that are over
/// the budget `k` (the paper's level sizes need not shrink): each one's children link to its
/// parents, so containment (G2) and each voxel's chain carry over.
fn drop_over(mut out: Vec<Work>, k: usize) -> Vec<Work> {
    let mut i = 1;
    while i + 1 < out.len() {
        if out[i].spheres.len() > k {
            let gone = out.remove(i);
            link_past(&mut out[i - 1].spheres, &gone.spheres);
        } else {
            i += 1;
        }
    }
    out
}

/// Links `children` (whose parents were `gone`) to their parents' parents, for a level left out
/// of a tree; their DAG parents, which lay in `gone` too, are dropped.
fn link_past(children: &mut [Sphere], gone: &[Sphere]) {
    for s in children {
        s.parent = s.parent.and_then(|p| gone[p as usize].parent);
        s.dag_parents = None;
    }
}

/// Leaves out of `levels` (root first) every fitted level that holds at least as much excess as
/// a coarser level (a compact shape, a ball or a dense tangle, can be tighter as one sphere than
/// as eight; under a level of no excess, a finer one only adds spheres): at no budget is it the
/// better choice. Its children link to its parents, so each
/// voxel's chain keeps a sphere at every remaining level that holds it (G2p), and nested
/// spheres stay nested (G2). The root and the exact leaves (`exact`) always stay. Returns, for
/// each level left out, a line that says so.
pub(super) fn drop_dominated(levels: &mut Vec<Level>, exact: &[bool]) -> Vec<String> {
    let mut exact = exact.to_vec();
    let mut said = Vec::new();
    let mut i = 1;
    while i < levels.len() {
        // The kept levels' excess only falls, so the last kept one is the least so far.
        let e = levels[i].extra_voxels;
        if !exact[i] && e >= levels[i - 1].extra_voxels {
            let gone = levels.remove(i);
            let above = &levels[i - 1];
            said.push(format!(
                "level of {} spheres left out: {:.3} % excess, no less than the {:.3} % of the \
                 level of {} above it",
                gone.spheres.len(),
                gone.error_percent,
                above.error_percent,
                above.spheres.len()
            ));
            exact.remove(i);
            if let Some(next) = levels.get_mut(i) {
                link_past(&mut next.spheres, &gone.spheres);
            }
        } else {
            i += 1;
        }
    }
    said
}

/// Merges the spheres of a tight tree's level that are the same sphere (centre, radius, discrete ball) under
/// the same parent, coarsest level first, their children linked to the one kept: a leaf set cut
/// in orthants (`cut_big_sets`) whose copies end under one parent, or a level's two sets that
/// are single copies of one ball. The union of a level stays the same (its excess too), and a
/// voxel's chain through a merged sphere passes through the kept one, the same ball (G1, G2p;
/// G2 for nested trees, whose chains are the same spheres). Returns how many were merged.
pub(super) fn merge_twins(levels: &mut [Level]) -> usize {
    // (Centre and radius bits, the discrete ball, the parent.)
    type TwinKey = (Vec<u64>, u64, Vec<u32>, i64, Option<u32>);
    let mut merged = 0;
    for i in 0..levels.len() {
        let spheres = std::mem::take(&mut levels[i].spheres);
        let mut first: HashMap<TwinKey, u32> = HashMap::new();
        let mut new_id: Vec<u32> = Vec::with_capacity(spheres.len());
        let mut kept: Vec<Sphere> = Vec::with_capacity(spheres.len());
        for s in spheres {
            let key = (
                s.center.iter().map(|c| c.to_bits()).collect(),
                s.radius.to_bits(),
                s.grid.clone(),
                s.r2,
                s.parent,
            );
            // (Tight trees only: no DAG parents, whose lists could differ.)
            debug_assert!(s.dag_parents.is_none());
            let id = match first.get(&key) {
                Some(&k) => {
                    merged += 1;
                    k
                }
                None => {
                    let k = kept.len() as u32;
                    first.insert(key, k);
                    kept.push(s);
                    k
                }
            };
            new_id.push(id);
        }
        levels[i].spheres = kept;
        if let Some(next) = levels.get_mut(i + 1) {
            for s in &mut next.spheres {
                s.parent = s.parent.map(|p| new_id[p as usize]);
            }
        }
    }
    merged
}

/// The object voxels outside every ball of `balls` (ascending, each once), from a bitmap of the
/// grid's lattice points inside them.
fn uncovered(obj: &Objects, balls: &[FBall]) -> Vec<[i64; 3]> {
    let [nx, ny, nz] = obj.dims.map(|n| n as i64);
    let mut inside = vec![0u64; (nx * ny * nz) as usize / 64 + 1];
    for b in balls {
        let Some((z0, z1)) = b.z_span(obj.d) else {
            continue;
        };
        for z in z0.max(0)..=z1.min(nz - 1) {
            b.plane_rows(obj.d, z, 1, |y, a, e| {
                if y < 0 || y >= ny {
                    return;
                }
                let base = (y + ny * z) * nx;
                for x in a.max(0)..=e.min(nx - 1) {
                    let i = (base + x) as usize;
                    inside[i / 64] |= 1 << (i % 64);
                }
            });
        }
    }
    let mut out = Vec::new();
    for r in 0..obj.rows() {
        let (y, z) = obj.row_yz(r);
        for &x in &obj.xs[obj.row(r)] {
            let i = ((y + ny * z) * nx + x as i64) as usize;
            if inside[i / 64] >> (i % 64) & 1 == 0 {
                out.push([x as i64, y, z]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::merge_twins;
    use crate::tree::{Level, Sphere};
    use rand::{Rng, SeedableRng};

    fn sphere(k: u32, parent: Option<u32>) -> Sphere {
        Sphere {
            center: vec![k as f64, 0.5, 2.0],
            radius: 1.0 + k as f64,
            parent,
            grid: vec![k, 0, 2],
            r2: k as i64,
            dag_parents: None,
        }
    }

    /// Random levels of spheres drawn from a few distinct ones: after the merge no level holds
    /// the same sphere twice under one parent, every chain of every sphere before maps to a
    /// chain of the same spheres, and each level keeps each of its distinct (sphere, parent
    /// chain) pairs.
    #[test]
    fn the_same_sphere_under_the_same_parent_is_merged() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        for case in 0..300 {
            let depth = rng.gen_range(1..5);
            let mut levels: Vec<Level> = Vec::new();
            for l in 0..depth {
                let n = if l == 0 { 1 } else { rng.gen_range(1..12) };
                let kinds = rng.gen_range(1..4);
                let prev = levels.last().map_or(0, |p: &Level| p.spheres.len() as u32);
                let spheres = (0..n)
                    .map(|_| {
                        sphere(
                            rng.gen_range(0..kinds),
                            (l > 0).then(|| rng.gen_range(0..prev)),
                        )
                    })
                    .collect();
                levels.push(Level {
                    scale: 1,
                    dims: vec![4, 4, 4],
                    error_percent: 0.0,
                    extra_voxels: 0,
                    spheres,
                });
            }
            // Each sphere's chain, as the spheres from the root down.
            let chains = |levels: &[Level]| -> Vec<Vec<Vec<u32>>> {
                let mut out: Vec<Vec<Vec<u32>>> = Vec::new();
                for (l, lv) in levels.iter().enumerate() {
                    let row = lv
                        .spheres
                        .iter()
                        .map(|s| {
                            let mut c = s
                                .parent
                                .map_or(Vec::new(), |p| out[l - 1][p as usize].clone());
                            c.push(s.grid[0]);
                            c
                        })
                        .collect();
                    out.push(row);
                }
                out
            };
            let before = chains(&levels);
            let total: usize = levels.iter().map(|l| l.spheres.len()).sum();
            let merged = merge_twins(&mut levels);
            let after = chains(&levels);
            assert_eq!(
                total - merged,
                levels.iter().map(|l| l.spheres.len()).sum::<usize>(),
                "case {case}"
            );
            for (l, (b, a)) in before.iter().zip(&after).enumerate() {
                let mut want = b.clone();
                want.sort();
                want.dedup();
                let mut got = a.clone();
                got.sort();
                assert_eq!(got.len(), a.len(), "case {case}");
                got.dedup();
                assert_eq!(
                    got, want,
                    "case {case}, level {l}: the same chains, each once"
                );
                for (i, s) in levels[l].spheres.iter().enumerate() {
                    let twin = levels[l].spheres[..i]
                        .iter()
                        .any(|t| t.grid == s.grid && t.parent == s.parent);
                    assert!(!twin, "case {case}, level {l}: a twin kept");
                }
            }
        }
    }
}
