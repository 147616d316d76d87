//! Rasterizing spheres over the lattice, row by row, and path coverage (G2p).
use super::TOL;
use crate::tree::SphereTree;
use crate::volume::Grid;
use rayon::prelude::*;

/// A sphere as the verifier rasterizes it.
pub(super) enum Ball<'a> {
    /// Closed real sphere (with the tolerance [`TOL`]).
    Real(&'a [f64], f64),
    /// Open discrete ball `|q − c|² < r2` (exact integers).
    Lattice([i64; 3], i64),
}

impl Ball<'_> {
    /// The x-interval of row (y, z) inside the ball, if any.
    fn row(&self, d: usize, y: i64, z: i64) -> Option<(f64, f64)> {
        match *self {
            Ball::Real(c, r) => {
                let rr = r * (1.0 + TOL) + TOL;
                let cy = if d > 1 { c[1] } else { 0.0 };
                let cz = if d > 2 { c[2] } else { 0.0 };
                let rem = rr * rr - (y as f64 - cy).powi(2) - (z as f64 - cz).powi(2);
                (rem >= 0.0).then(|| (c[0] - rem.sqrt(), c[0] + rem.sqrt()))
            }
            Ball::Lattice(c, r2) => {
                let rem = r2 - (y - c[1]).pow(2) - (z - c[2]).pow(2);
                if rem <= 0 {
                    return None;
                }
                // largest a with a² < rem
                let mut a = ((rem - 1) as f64).sqrt() as i64;
                while a * a >= rem {
                    a -= 1;
                }
                while (a + 1) * (a + 1) < rem {
                    a += 1;
                }
                Some(((c[0] - a) as f64, (c[0] + a) as f64))
            }
        }
    }
    /// Planes (z range) the ball may cross, as a conservative integer range.
    fn z_range(&self, d: usize) -> Option<(i64, i64)> {
        if d < 3 {
            return Some((0, 0));
        }
        match *self {
            Ball::Real(c, r) => {
                let rr = r * (1.0 + TOL) + TOL;
                (rr.is_finite() && c[2].is_finite()).then(|| {
                    (
                        (c[2] - rr).floor() as i64 - 1,
                        (c[2] + rr).ceil() as i64 + 1,
                    )
                })
            }
            Ball::Lattice(c, r2) => {
                let r = (r2.max(0) as f64).sqrt().ceil() as i64 + 1;
                Some((c[2] - r, c[2] + r))
            }
        }
    }
    /// Rows (y range) the ball may cross in plane z, as a conservative f64 range.
    fn y_range(&self, d: usize, z: i64) -> Option<(f64, f64)> {
        match *self {
            Ball::Real(c, r) => {
                let rr = r * (1.0 + TOL) + TOL;
                let cz = if d > 2 { c[2] } else { 0.0 };
                let rem = rr * rr - (z as f64 - cz).powi(2);
                let cy = if d > 1 { c[1] } else { 0.0 };
                (rem >= 0.0).then(|| (cy - rem.sqrt() - 1.0, cy + rem.sqrt() + 1.0))
            }
            Ball::Lattice(c, r2) => {
                let rem = r2 - (z - c[2]).pow(2);
                let ry = (rem.max(0) as f64).sqrt() + 1.0;
                (rem > 0).then(|| (c[1] as f64 - ry, c[1] as f64 + ry))
            }
        }
    }
}

/// Marks, in a grid of extents `dims`, every voxel centre inside one of the balls, and counts
/// the lattice points inside them over the whole lattice (also outside the grid). Each ball
/// adds one x-interval per lattice row it crosses; a row's intervals are merged once, so the
/// cost grows with the balls' cross-sections, not their volumes.
pub(super) fn rasterize(dims: &[usize], balls: &[Ball]) -> (Vec<u8>, u64) {
    let d3 = crate::volume::dims3(dims);
    let d = dims.len();
    let plane = d3[0] * d3[1];
    let mut out = vec![0u8; plane * d3[2]];
    let zs: Vec<(i64, i64)> = balls.iter().filter_map(|b| b.z_range(d)).collect();
    let (Some(zmin), Some(zmax)) = (zs.iter().map(|z| z.0).min(), zs.iter().map(|z| z.1).max())
    else {
        return (out, 0);
    };
    let total: u64 = (zmin..=zmax)
        .into_par_iter()
        .map(|z| {
            let mut iv: Vec<(i64, i64, i64)> = Vec::new();
            for b in balls {
                let Some((ya, yb)) = b.y_range(d, z) else {
                    continue;
                };
                let (ya, yb) = if d < 2 { (0.0, 0.0) } else { (ya, yb) };
                for y in ya.ceil() as i64..=yb.floor() as i64 {
                    if let Some((xa, xb)) = b.row(d, y, z) {
                        let (x0, x1) = (xa.ceil() as i64, xb.floor() as i64);
                        if x1 >= x0 {
                            iv.push((y, x0, x1));
                        }
                    }
                }
            }
            iv.sort_unstable();
            let mut count = 0u64;
            let mut fills = Vec::new();
            let inside_plane = z >= 0 && (z as usize) < d3[2];
            let mut k = 0;
            while k < iv.len() {
                let y = iv[k].0;
                let mut filled = i64::MIN; // everything below is counted
                while k < iv.len() && iv[k].0 == y {
                    let (_, a, b) = iv[k];
                    k += 1;
                    let a = a.max(filled);
                    if a <= b {
                        count += (b - a + 1) as u64;
                        filled = b + 1;
                        let (fa, fb) = (a.max(0), b.min(d3[0] as i64 - 1));
                        if inside_plane && y >= 0 && (y as usize) < d3[1] && fa <= fb {
                            fills.push((
                                z as usize * plane + y as usize * d3[0],
                                fa as usize,
                                fb as usize,
                            ));
                        }
                    }
                }
            }
            (count, fills)
        })
        .collect::<Vec<_>>()
        .into_iter()
        .map(|(count, fills)| {
            for (base, a, b) in fills {
                out[base + a..=base + b].iter_mut().for_each(|v| *v = 1);
            }
            count
        })
        .sum();
    (out, total)
}

/// Path coverage (G2p): object voxels with no chain of parent links from a root to the finest
/// level whose every sphere contains them. Each sphere of the finest level marks the object
/// voxels it holds whose every ancestor holds them too; the unmarked object voxels are counted.
/// The cost is the finest spheres' volume times the depth.
pub(super) fn path_uncovered(tree: &SphereTree, grid: &Grid) -> u64 {
    use std::sync::atomic::{AtomicBool, Ordering};
    let d = grid.d();
    let levels = &tree.levels;
    let Some(finest) = levels.last() else {
        return grid.count() as u64;
    };
    let holds = |s: &crate::tree::Sphere, v: [f64; 3]| -> bool {
        if s.center.len() != d || !s.radius.is_finite() {
            return false;
        }
        let dd: f64 = (0..d).map(|a| (s.center[a] - v[a]).powi(2)).sum();
        let rr = s.radius * (1.0 + TOL) + TOL;
        dd <= rr * rr
    };
    // The chain of ancestors of a finest sphere (None: a broken link).
    let chain = |si: usize| -> Option<Vec<&crate::tree::Sphere>> {
        let mut out = Vec::with_capacity(levels.len());
        let mut s = finest.spheres.get(si)?;
        for li in (0..levels.len() - 1).rev() {
            let p = s.parent? as usize;
            s = levels[li].spheres.get(p)?;
            out.push(s);
        }
        (s.parent.is_none()).then_some(out)
    };
    let d3 = grid.dims3();
    let data = grid.data();
    let marked: Vec<AtomicBool> = (0..grid.len()).map(|_| AtomicBool::new(false)).collect();
    finest.spheres.par_iter().enumerate().for_each(|(si, s)| {
        let Some(anc) = chain(si) else { return };
        if s.center.len() != d || !s.radius.is_finite() || s.center.iter().any(|c| !c.is_finite()) {
            return;
        }
        let b = Ball::Real(&s.center, s.radius);
        let Some((z0, z1)) = b.z_range(d) else { return };
        for z in z0.max(0)..=z1.min(d3[2] as i64 - 1) {
            let Some((ya, yb)) = b.y_range(d, z) else {
                continue;
            };
            let (ya, yb) = if d < 2 { (0.0, 0.0) } else { (ya, yb) };
            for y in (ya.ceil() as i64).max(0)..=(yb.floor() as i64).min(d3[1] as i64 - 1) {
                let Some((xa, xb)) = b.row(d, y, z) else {
                    continue;
                };
                let base = (z as usize * d3[1] + y as usize) * d3[0];
                for x in (xa.ceil() as i64).max(0)..=(xb.floor() as i64).min(d3[0] as i64 - 1) {
                    let i = base + x as usize;
                    if marked[i].load(Ordering::Relaxed) || data[i] == 0 {
                        continue;
                    }
                    let v = [x as f64, y as f64, z as f64];
                    if holds(s, v) && anc.iter().all(|a| holds(a, v)) {
                        marked[i].store(true, Ordering::Relaxed);
                    }
                }
            }
        }
    });
    (0..grid.len())
        .into_par_iter()
        .filter(|&i| grid.get(i) && !marked[i].load(Ordering::Relaxed))
        .count() as u64
}
