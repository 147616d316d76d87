//! An exact sphere budget: the levels of at most `K` spheres, and below them the best cut of
//! the tree that fills `K`: some spheres of the finest such level replaced by their children.
//! Every sphere of the cut keeps a parent whose chain holds its voxels (G2p holds).
use super::objects::Objects;
use super::progress::{Phase, Reporter};
use super::{BuildOptions, Work};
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
        return Ok(levels);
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
    Ok(out)
}
