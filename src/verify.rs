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
    /// A report for a tree that cannot be checked at all.
    fn unusable(problem: String) -> Self {
        Report {
            levels: vec![],
            problems: vec![problem],
            leaves_exact: false,
            g1: false,
            g2: None,
        }
    }

    /// True when every guarantee holds.
    pub fn ok(&self) -> bool {
        self.problems.is_empty() && self.g1 && self.g2.unwrap_or(true) && self.leaves_exact
    }
}

/// Reads a tree file written by `hdma build`.
pub fn read_tree(path: &Path) -> Result<SphereTree> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_tree(path, &bytes)
}

/// Parses the bytes of a tree file; `path` only names it in errors.
pub fn parse_tree(path: &Path, bytes: &[u8]) -> Result<SphereTree> {
    let tree: SphereTree = serde_json::from_slice(bytes).map_err(|e| Error::Tree {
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

/// A sphere as the verifier rasterizes it.
enum Ball<'a> {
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

/// Marks, in a grid of extents `dims`, every voxel centre inside one of the balls. Each ball
/// adds one x-interval per grid row it crosses; a row's intervals are merged and filled once,
/// so the cost grows with the balls' cross-sections, not their volumes.
fn rasterize(dims: &[usize], balls: &[Ball]) -> Vec<u8> {
    let d3 = crate::volume::dims3(dims);
    let d = dims.len();
    let plane = d3[0] * d3[1];
    let mut out = vec![0u8; plane * d3[2]];
    out.par_chunks_mut(plane).enumerate().for_each(|(z, slab)| {
        let mut rows: Vec<Vec<(usize, usize)>> = vec![Vec::new(); d3[1]];
        for b in balls {
            let Some((ya, yb)) = b.y_range(d, z as i64) else {
                continue;
            };
            let y0 = ya.ceil().max(0.0) as usize;
            let y1 = yb.floor().min(d3[1] as f64 - 1.0);
            if y1 < 0.0 {
                continue;
            }
            for (y, row) in rows.iter_mut().enumerate().take(y1 as usize + 1).skip(y0) {
                if let Some((xa, xb)) = b.row(d, y as i64, z as i64) {
                    let x0 = xa.ceil().max(0.0);
                    let x1 = xb.floor().min(d3[0] as f64 - 1.0);
                    if x1 >= x0 {
                        row.push((x0 as usize, x1 as usize));
                    }
                }
            }
        }
        for (y, row) in rows.iter_mut().enumerate() {
            row.sort_unstable();
            let line = &mut slab[d3[0] * y..d3[0] * (y + 1)];
            let mut filled = 0usize; // everything below is done
            for &(a, b) in row.iter() {
                let a = a.max(filled);
                if a <= b {
                    line[a..=b].iter_mut().for_each(|v| *v = 1);
                    filled = b + 1;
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
        return Report::unusable(format!(
            "tree is for a grid of {:?}, input is {:?}",
            tree.dims,
            grid.dims()
        ));
    }
    if tree.levels.is_empty() {
        return Report::unusable("tree has no level".into());
    }
    let object = grid.count() as u64;
    let extended = tree.algorithm == Algorithm::Extended;
    // G3: the leaves, as discrete open balls, reconstruct the input exactly.
    let leaves = tree.levels.last().expect("nonempty");
    let mut leaves_exact = leaves.scale == 1;
    // The leaves are open discrete balls: their cover is the reconstruction itself.
    let mut leaf_cover = None;
    if leaves_exact {
        let mut balls = Vec::with_capacity(leaves.spheres.len());
        for s in &leaves.spheres {
            if s.grid.len() != d || s.grid.iter().zip(&s.center).any(|(&g, &c)| g as f64 != c) {
                problems.push("leaf sphere: grid and centre disagree".into());
                leaves_exact = false;
                break;
            }
            let c: Vec<i64> = (0..3)
                .map(|a| if a < d { s.grid[a] as i64 } else { 0 })
                .collect();
            balls.push(Ball::Lattice([c[0], c[1], c[2]], s.r2));
        }
        let rec = rasterize(grid.dims(), &balls);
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
            spheres.push(Ball::Real(&s.center, s.radius));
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
