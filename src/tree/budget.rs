//! An exact sphere budget: the levels of at most `K` spheres, and below them the best cut of
//! the tree that fills `K`: some spheres of the finest such level replaced by their children.
//! Every sphere of the cut keeps a parent whose chain holds its voxels (G2p holds).
use super::lattice::{dist2, FBall};
use super::objects::Objects;
use super::progress::{Phase, Reporter};
use super::{BuildOptions, Level, Sphere, Work};
use crate::error::Result;
use rayon::prelude::*;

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

/// Leaves out of `levels` (root first) every fitted level that holds some excess and at least
/// as much as a coarser level (a compact shape, a ball or a dense tangle, can be tighter as one
/// sphere than as eight): at no budget is it the better choice. Its children link to its parents, so each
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
        if !exact[i] && e > 0 && e >= levels[i - 1].extra_voxels {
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
