//! Independent checks of a sphere-tree against its input (`hdma verify`): coverage (G1),
//! nesting (G2, extended trees), exactness of the leaves (G3) and the error per level. Uses
//! only the tree file's spheres and the input grid, in f64, none of the builder's state.
use crate::error::{Error, Result};
use crate::tree::{Algorithm, SphereTree};
use crate::volume::Grid;
use rayon::prelude::*;
use std::path::Path;

/// Relative tolerance of the real-sphere tests (G1 and G2): a point at distance `D` from a
/// centre is inside radius `R` iff `D ≤ R·(1 + TOL) + TOL`. The builder's radii are f64 sums
/// of square roots; rounding stays many orders of magnitude below this.
pub const TOL: f64 = 1e-9;

/// The checks of one level.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelReport {
    pub spheres: usize,
    /// Object voxels whose centre no sphere of the level contains (G1 needs 0).
    pub uncovered: u64,
    /// Non-object voxel centres inside the level's spheres.
    pub extra: u64,
    /// `extra` in percent of the object voxels.
    pub error_percent: f64,
    /// The error the tree file states.
    pub claimed_error_percent: f64,
    /// Spheres not contained in their parent (G2 needs 0; extended trees only).
    pub not_nested: usize,
    /// Largest `|c_p − c_c| + R_c − R_p` over the level's spheres (≤ 0 when nested).
    pub worst_nesting: f64,
}

/// The outcome of `verify`.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    pub levels: Vec<LevelReport>,
    /// Structural problems (bad parent indices, dimension mismatch, ...).
    pub problems: Vec<String>,
    /// G3: the leaf level's discrete balls reconstruct the input exactly.
    pub leaves_exact: bool,
    pub g1: bool,
    pub g2: Option<bool>,
}

impl Report {
    /// True when every guarantee holds.
    pub fn ok(&self) -> bool {
        self.problems.is_empty() && self.g1 && self.g2.unwrap_or(true) && self.leaves_exact
    }
}

/// Reads a tree file written by `hdma build`.
pub fn read_tree(path: &Path) -> Result<SphereTree> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let tree: SphereTree = serde_json::from_slice(&bytes).map_err(|e| Error::Tree {
        path: path.into(),
        msg: format!("not a sphere-tree file: {e}"),
    })?;
    if tree.format != "hdma-sphere-tree" {
        return Err(Error::Tree {
            path: path.into(),
            msg: format!("format '{}' is not hdma-sphere-tree", tree.format),
        });
    }
    Ok(tree)
}

/// Marks, in a grid of extents `dims`, every voxel centre inside one of the closed spheres.
fn rasterize(dims: &[usize], spheres: &[(Vec<f64>, f64)]) -> Vec<u8> {
    let d3 = crate::volume::dims3(dims);
    let d = dims.len();
    let plane = d3[0] * d3[1];
    let mut out = vec![0u8; plane * d3[2]];
    out.par_chunks_mut(plane).enumerate().for_each(|(z, slab)| {
        for (c, r) in spheres {
            let cz = if d > 2 { c[2] } else { 0.0 };
            let rr = r * (1.0 + TOL) + TOL;
            let dz = z as f64 - cz;
            let rem = rr * rr - dz * dz;
            if rem < 0.0 {
                continue;
            }
            let cy = if d > 1 { c[1] } else { 0.0 };
            let ry = rem.sqrt();
            let y0 = (cy - ry).ceil().max(0.0) as usize;
            let y1 = ((cy + ry).floor()).min(d3[1] as f64 - 1.0);
            if y1 < 0.0 {
                continue;
            }
            for y in y0..=(y1 as usize) {
                let dy = y as f64 - cy;
                let rem2 = rem - dy * dy;
                if rem2 < 0.0 {
                    continue;
                }
                let rx = rem2.sqrt();
                let x0 = (c[0] - rx).ceil().max(0.0) as usize;
                let x1 = (c[0] + rx).floor().min(d3[0] as f64 - 1.0);
                if x1 < 0.0 {
                    continue;
                }
                for x in x0..=(x1 as usize) {
                    slab[x + d3[0] * y] = 1;
                }
            }
        }
    });
    out
}

/// Checks `tree` against the input `grid`.
pub fn verify(tree: &SphereTree, grid: &Grid) -> Report {
    let mut problems = Vec::new();
    let d = grid.d();
    if tree.dims != grid.dims() {
        problems.push(format!(
            "tree is for a grid of {:?}, input is {:?}",
            tree.dims,
            grid.dims()
        ));
        return Report {
            levels: vec![],
            problems,
            leaves_exact: false,
            g1: false,
            g2: None,
        };
    }
    if tree.levels.is_empty() {
        problems.push("tree has no level".into());
        return Report {
            levels: vec![],
            problems,
            leaves_exact: false,
            g1: false,
            g2: None,
        };
    }
    let object = grid.count() as u64;
    let extended = tree.algorithm == Algorithm::Extended;
    // G3: the leaves, as discrete open balls, reconstruct the input exactly.
    let leaves = tree.levels.last().expect("nonempty");
    let mut leaves_exact = leaves.scale == 1;
    // The leaves are open discrete balls: their cover is the reconstruction itself.
    let mut leaf_cover = None;
    if leaves_exact {
        let mut rec = vec![0u8; grid.len()];
        let d3 = grid.dims3();
        for s in &leaves.spheres {
            if s.grid.len() != d || s.grid.iter().zip(&s.center).any(|(&g, &c)| g as f64 != c) {
                problems.push("leaf sphere: grid and centre disagree".into());
                leaves_exact = false;
                break;
            }
            let r = (s.r2 as f64).sqrt().ceil() as i64;
            let c: Vec<i64> = (0..3)
                .map(|a| if a < d { s.grid[a] as i64 } else { 0 })
                .collect();
            let lo = |a: usize| if a < d { (c[a] - r).max(0) } else { 0 };
            let hi = |a: usize| {
                if a < d {
                    (c[a] + r).min(d3[a] as i64 - 1)
                } else {
                    0
                }
            };
            for z in lo(2)..=hi(2) {
                for y in lo(1)..=hi(1) {
                    for x in lo(0)..=hi(0) {
                        let q = [x, y, z];
                        let d2: i64 = (0..3).map(|a| (q[a] - c[a]).pow(2)).sum();
                        if d2 < s.r2 {
                            rec[x as usize + d3[0] * (y as usize + d3[1] * z as usize)] = 1;
                        }
                    }
                }
            }
        }
        leaves_exact = leaves_exact && rec == grid.data();
        leaf_cover = Some(rec);
    }
    let mut levels = Vec::new();
    for (li, level) in tree.levels.iter().enumerate() {
        let mut not_nested = 0;
        let mut worst = f64::NEG_INFINITY;
        let mut spheres = Vec::with_capacity(level.spheres.len());
        for (si, s) in level.spheres.iter().enumerate() {
            if s.center.len() != d
                || !s.radius.is_finite()
                || s.radius < 0.0
                || s.center.iter().any(|c| !c.is_finite())
            {
                problems.push(format!("level {li} sphere {si}: bad centre or radius"));
                continue;
            }
            spheres.push((s.center.clone(), s.radius));
            match (li, s.parent) {
                (0, None) => {}
                (0, Some(_)) => problems.push(format!("level 0 sphere {si} has a parent")),
                (_, None) => problems.push(format!("level {li} sphere {si} has no parent")),
                (_, Some(p)) => match tree.levels[li - 1].spheres.get(p as usize) {
                    None => {
                        problems.push(format!("level {li} sphere {si}: parent {p} out of range"))
                    }
                    Some(ps) => {
                        if extended && ps.center.len() == d {
                            let dd: f64 = ps
                                .center
                                .iter()
                                .zip(&s.center)
                                .map(|(a, b)| (a - b) * (a - b))
                                .sum::<f64>()
                                .sqrt();
                            let slack = dd + s.radius - ps.radius;
                            worst = worst.max(slack);
                            if slack > TOL * (1.0 + ps.radius) {
                                not_nested += 1;
                            }
                        }
                    }
                },
            }
        }
        let covered = match (&leaf_cover, li + 1 == tree.levels.len()) {
            (Some(rec), true) => rec.clone(),
            _ => rasterize(grid.dims(), &spheres),
        };
        let (uncovered, extra) = covered
            .par_iter()
            .zip(grid.data().par_iter())
            .map(|(&c, &o)| (((c == 0) & (o != 0)) as u64, ((c != 0) & (o == 0)) as u64))
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        levels.push(LevelReport {
            spheres: level.spheres.len(),
            uncovered,
            extra,
            error_percent: 100.0 * extra as f64 / object.max(1) as f64,
            claimed_error_percent: level.error_percent,
            not_nested,
            worst_nesting: worst,
        });
    }
    let g1 = levels.iter().all(|l| l.uncovered == 0);
    let g2 = extended.then(|| levels.iter().all(|l| l.not_nested == 0));
    Report {
        levels,
        problems,
        leaves_exact,
        g1,
        g2,
    }
}
