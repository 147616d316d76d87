//! Independent checks of a sphere-tree against its input (`hdma verify`): coverage (G1),
//! nesting (G2, extended and `--nested` trees), path coverage (G2p), exactness of the leaves
//! (G3) and the error per level over the whole lattice. Uses
//! only the tree file's spheres and the input grid, in f64, none of the builder's state.
use crate::error::{Error, Result};
use crate::tree::{Algorithm, SphereTree};
use crate::volume::Grid;
use rayon::prelude::*;
use std::path::Path;

/// Tolerance of the real-sphere point tests (G1, G2p and the error count, the same test the
/// builder counts with): a point at distance `D` from a centre is inside radius `R` iff
/// `D ≤ R·(1 + TOL) + TOL`. Every centre and radius is first bounded by the grid
/// ([`MAX_REACH`]), so the slack is absolute: at most `TOL·(4N + 9)` voxels for a largest
/// extent `N` (4·10⁻⁶ voxel at N = 1024). The builder's radii are f64 sums of square roots;
/// rounding stays many orders of magnitude below this.
pub const TOL: f64 = 1e-9;

/// Absolute tolerance of the nesting test G2, in voxels: a child is inside its parent iff
/// `|c_p − c_c| + R_c − R_p ≤ NEST_TOL`.
pub const NEST_TOL: f64 = 1e-7;

/// How far, in multiples of the largest extent `N` (plus 8 voxels), a centre may lie outside
/// the grid and how large a radius may be: `4N + 8`. The builder's spheres stay well inside
/// (a root's radius is below 2N even for grown trees with leaves past the grid).
pub const MAX_REACH: usize = 4;

/// The most lattice rows per grid voxel a level's spheres may cross (see [`verify`]).
pub const MAX_ROWS_PER_VOXEL: f64 = 256.0;

/// The most levels a tree may have (a real tree has about log₂ of the largest extent).
pub const MAX_LEVELS: usize = 128;

/// The checks of one level.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelReport {
    /// Spheres of the level.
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
    /// The checks of every level, root first.
    pub levels: Vec<LevelReport>,
    /// Structural problems (bad parent indices, dimension mismatch, ...).
    pub problems: Vec<String>,
    /// G3: the leaf level's discrete balls reconstruct the input exactly (None: not required,
    /// a tree cut to a sphere budget whose finest level is not the leaves: [`finest_is_leaves`]).
    pub leaves_exact: Option<bool>,
    /// G1: every level covers every object voxel.
    pub g1: bool,
    /// G2: every sphere inside its parent (None: not required).
    pub g2: Option<bool>,
    /// G2p: object voxels without a root-to-finest chain of spheres that all contain them.
    pub path_uncovered: u64,
    /// G2p is required (tight and extended trees).
    pub g2p_required: bool,
    /// Levels (root first, exact leaves aside) whose spheres hold at least as many extra lattice
    /// points as a coarser level's, as counted here: a tight tree from `hdma build`
    /// has none (such a level is left out, being the better choice at no budget). Informational,
    /// not part of [`ok`](Self::ok): a mesh bound may grow radii after the build.
    pub loose_levels: Vec<usize>,
}

impl Report {
    /// A report for a tree that cannot be checked at all.
    fn unusable(problem: String) -> Self {
        Report {
            levels: vec![],
            problems: vec![problem],
            leaves_exact: Some(false),
            g1: false,
            g2: None,
            path_uncovered: 0,
            g2p_required: false,
            loose_levels: vec![],
        }
    }

    /// True when every guarantee holds.
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
            && self.g1
            && self.g2.unwrap_or(true)
            && (!self.g2p_required || self.path_uncovered == 0)
            && self.leaves_exact.unwrap_or(true)
    }
}

/// Reads a tree file written by `hdma build`.
pub fn read_tree(path: &Path) -> Result<SphereTree> {
    let bytes = crate::io::read_file(path)?;
    parse_tree(path, &bytes)
}

/// Parses the bytes of a tree file; `path` only names it in errors.
pub fn parse_tree(path: &Path, bytes: &[u8]) -> Result<SphereTree> {
    let tree: SphereTree = serde_json::from_slice(bytes).map_err(|e| Error::Tree {
        path: path.into(),
        msg: match serde_json::from_slice::<serde_json::Value>(bytes) {
            // (serde reads a struct from an array too, and says only that a field is off.)
            Ok(serde_json::Value::Array(a)) => {
                let flat = a
                    .iter()
                    .all(|s| s.get("origin").is_some() && s.get("radius").is_some());
                if flat && !a.is_empty() {
                    format!(
                        "not a sphere-tree file: a flat export (one level, {} sphere{}, \
                         `--format flat`); verify reads the tree JSON of `hdma build -o` \
                         (`--format json`)",
                        a.len(),
                        if a.len() == 1 { "" } else { "s" }
                    )
                } else {
                    "not a sphere-tree file: a JSON array, not an hdma sphere-tree object".into()
                }
            }
            _ => format!("not a sphere-tree file: {e}"),
        },
    })?;
    if tree.format != "hdma-sphere-tree" {
        return Err(Error::Tree {
            path: path.into(),
            msg: format!("format '{}' is not hdma-sphere-tree", tree.format),
        });
    }
    Ok(tree)
}

mod fields;
mod leaf;
mod raster;

use fields::field_problems;
pub use leaf::leaf_radius;
use raster::{path_uncovered, rasterize, Ball};

/// How much a leaf's radius may exceed the radius of its `r2` in a tree of a bounded mesh:
/// the bound grows a sphere only for surface voxels whose centre it holds, to reach every
/// piece of surface within half a voxel diagonal (√3/2, plus padding) of that centre.
pub const MESH_LEAF_GROWTH: f64 = 1.0;

/// What [`verify_with`] allows beyond the strictest reading.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VerifyOptions {
    /// How far, in voxels, a leaf's radius may exceed its `r2`'s ([`MESH_LEAF_GROWTH`] for a
    /// tree of a bounded mesh; 0: it must match exactly). Never less.
    pub leaf_growth: f64,
}

/// Whether the finest level of `tree` stands for the exact leaves (G3 and the leaf fields are
/// checked on it): without a budget always (at scale 1). With one (`--max-spheres`, which keeps
/// the leaves when they fit): in a tight tree when any sphere of it has r2 ≥ 1 (a budget's
/// fitted spheres all have r2 0, so one leaf-like sphere claims the level and every sphere of
/// it is then checked as a leaf); in a paper tree when every sphere of it is a lattice ball,
/// its grid point its centre and r2 ≥ 1 (a cut mixes leaves with coarse spheres on their own
/// grid). So a file cannot skip the leaf checks by naming a budget or editing some leaves.
pub fn finest_is_leaves(tree: &SphereTree) -> bool {
    let Some(l) = tree.levels.last() else {
        return false;
    };
    let lattice = |s: &crate::tree::Sphere| {
        s.r2 >= 1
            && s.grid.len() == s.center.len()
            && s.grid.iter().zip(&s.center).all(|(&g, &c)| g as f64 == c)
    };
    let claimed = if tree.algorithm == Algorithm::Tight {
        l.spheres.iter().any(|s| s.r2 >= 1)
    } else {
        !l.spheres.is_empty() && l.spheres.iter().all(lattice)
    };
    l.scale == 1 && (tree.max_spheres.is_none() || claimed)
}

/// Checks `tree` against the input `grid`, strictly: each leaf's radius must be its `r2`'s.
pub fn verify(tree: &SphereTree, grid: &Grid) -> Report {
    verify_with(tree, grid, &VerifyOptions::default())
}

/// [`verify`] with the allowances of `opts` (a tree of a bounded mesh).
pub fn verify_with(tree: &SphereTree, grid: &Grid, opts: &VerifyOptions) -> Report {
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
    // Bounds first: nothing below loops over an input-controlled range unless it is bounded.
    let (bounds, soft) = field_problems(tree, grid, opts);
    if !bounds.is_empty() {
        let mut r = Report::unusable(bounds.join("; "));
        r.problems = bounds.into_iter().chain(soft).collect();
        return r;
    }
    problems.extend(soft);
    let object = grid.count() as u64;
    let extended = tree.algorithm == Algorithm::Extended || tree.nested;
    // G3: the leaves, as discrete open balls, reconstruct the input exactly.
    let leaves = tree.levels.last().expect("nonempty");
    let claimed = finest_is_leaves(tree);
    let mut leaves_exact = claimed;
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
        leaves_exact = leaves_exact && rec.0 == grid.data();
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
                            if slack > NEST_TOL {
                                not_nested += 1;
                            }
                        }
                    }
                },
            }
        }
        // The error counts the spheres as consumers read them (centre and radius), the leaves
        // too (their discrete balls are checked for G3 above).
        let (covered, total) = rasterize(grid.dims(), &spheres);
        let (uncovered, inside) = covered
            .par_iter()
            .zip(grid.data().par_iter())
            .map(|(&c, &o)| (((c == 0) & (o != 0)) as u64, ((c != 0) & (o != 0)) as u64))
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        let extra = total - inside;
        if extra != level.extra_voxels {
            problems.push(format!(
                "level {li}: the file claims {} extra lattice points, the spheres hold {extra}",
                level.extra_voxels
            ));
        }
        let percent = 100.0 * extra as f64 / object.max(1) as f64;
        if (level.error_percent - percent).abs() > 1e-9 * (1.0 + percent) {
            problems.push(format!(
                "level {li}: error_percent: the file claims {}, the spheres give {percent}",
                level.error_percent
            ));
        }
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
    let path_uncovered = path_uncovered(tree, grid);
    let fitted = levels.len() - claimed as usize;
    let loose_levels = (1..fitted)
        .filter(|&i| levels[..i].iter().any(|c| c.extra <= levels[i].extra))
        .collect();
    Report {
        levels,
        problems,
        leaves_exact: claimed.then_some(leaves_exact),
        g1,
        g2,
        path_uncovered,
        g2p_required: tree.algorithm != Algorithm::Reversible,
        loose_levels,
    }
}
