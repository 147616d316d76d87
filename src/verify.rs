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
    /// G3: the leaf level's discrete balls reconstruct the input exactly (None: not required,
    /// a tree cut to a sphere budget has no exact leaves).
    pub leaves_exact: Option<bool>,
    /// G1: every level covers every object voxel.
    pub g1: bool,
    /// G2: every sphere inside its parent (None: not required).
    pub g2: Option<bool>,
    /// G2p: object voxels without a root-to-finest chain of spheres that all contain them.
    pub path_uncovered: u64,
    /// G2p is required (tight and extended trees).
    pub g2p_required: bool,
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
fn rasterize(dims: &[usize], balls: &[Ball]) -> (Vec<u8>, u64) {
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
fn path_uncovered(tree: &SphereTree, grid: &Grid) -> u64 {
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

/// Whether `n` is a sum of `d` squares of integers (`d` of 1 to 3; `n` below 2⁵²).
fn sum_of_squares(n: i64, d: usize) -> bool {
    let isqrt = |m: i64| -> i64 {
        let mut r = (m.max(0) as f64).sqrt() as i64;
        while r * r > m {
            r -= 1;
        }
        while (r + 1) * (r + 1) <= m {
            r += 1;
        }
        r
    };
    match d {
        1 => isqrt(n).pow(2) == n,
        2 => (0..=isqrt(n / 2)).any(|a| {
            let b = n - a * a;
            isqrt(b).pow(2) == b
        }),
        _ => {
            // Legendre: n is a sum of three squares iff it is not 4^a (8b + 7).
            let mut m = n;
            while m > 0 && m % 4 == 0 {
                m /= 4;
            }
            m % 8 != 7
        }
    }
}

/// The radius a leaf of open discrete ball `r2` must carry: `√max{|a|² < r2}` over lattice
/// vectors `a` of `d` axes (0.5 for a single voxel), recomputed here; `None` when no such
/// radius is found within a bounded search (not a real leaf).
pub fn leaf_radius(r2: i64, d: usize) -> Option<f64> {
    if r2 < 1 {
        return None;
    }
    let mut n = r2 - 1;
    // Gaps between sums of two or three squares are short; 4096 steps is far more than any.
    for _ in 0..4096 {
        if n == 0 {
            return Some(0.5);
        }
        if sum_of_squares(n, d) {
            return Some((n as f64).sqrt());
        }
        n -= 1;
    }
    None
}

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

/// The bounds every field of a tree must keep before anything is rasterized: each problem
/// names the level, the sphere and the field. Empty when the tree can be checked.
fn field_problems(
    tree: &SphereTree,
    grid: &Grid,
    opts: &VerifyOptions,
) -> (Vec<String>, Vec<String>) {
    let mut p = Vec::new();
    let mut soft = Vec::new();
    let d = grid.d();
    let n = grid.dims().iter().copied().max().unwrap_or(1);
    let reach = (MAX_REACH * n + 8) as f64;
    let max_r2 = (reach * reach) as i64;
    if tree.version != 1 {
        soft.push(format!("version {}: only version 1 is known", tree.version));
    }
    if tree.factor < 2 || tree.factor > n.max(2) * 2 {
        soft.push(format!(
            "factor {}: expected 2 to {} for this grid",
            tree.factor,
            n.max(2) * 2
        ));
    }
    let object = grid.count() as u64;
    if tree.object_voxels != object {
        soft.push(format!(
            "object_voxels: the file claims {}, the input has {object}",
            tree.object_voxels
        ));
    }
    if tree.levels.len() > MAX_LEVELS {
        p.push(format!(
            "{} levels: at most {MAX_LEVELS} are accepted",
            tree.levels.len()
        ));
        return (p, soft);
    }
    let budget = tree.max_spheres.is_some();
    let last = tree.levels.len().saturating_sub(1);
    for (li, level) in tree.levels.iter().enumerate() {
        let scale_ok = level.scale >= 1
            && level.scale <= (2 * n as u64).max(2).saturating_mul(tree.factor as u64);
        if !scale_ok {
            p.push(format!("level {li}: scale {} out of range", level.scale));
            continue;
        }
        let want: Vec<usize> = grid
            .dims()
            .iter()
            .map(|&x| x.div_ceil(level.scale as usize))
            .collect();
        if level.dims != want {
            p.push(format!(
                "level {li}: dims {:?}, expected {want:?} for scale {}",
                level.dims, level.scale
            ));
            continue;
        }
        if level.spheres.is_empty() {
            p.push(format!("level {li}: no sphere"));
        }
        if level.spheres.len() as u64 > 2 * object + 64 {
            p.push(format!(
                "level {li}: {} spheres, more than the {object} object voxels allow (2 × {object} + 64)",
                level.spheres.len()
            ));
            continue;
        }
        if !level.error_percent.is_finite() || level.error_percent < 0.0 {
            soft.push(format!(
                "level {li}: error_percent {} is not a percentage",
                level.error_percent
            ));
        }
        let leaves = li == last && level.scale == 1 && !budget;
        // The work of counting a level: one row per lattice row a sphere crosses. Real trees
        // stay below 4 rows per grid voxel (leaves of bunny-64, Al.100, Torus_Knot-64);
        // radii inflated to the bound would make it quadratic in the grid.
        let rows: f64 = level
            .spheres
            .iter()
            .map(|s| {
                let r = if s.radius.is_finite() {
                    s.radius.clamp(0.0, reach)
                } else {
                    reach
                };
                (2.0 * r + 3.0).powi(d.saturating_sub(1) as i32)
            })
            .sum();
        let most = MAX_ROWS_PER_VOXEL * grid.len() as f64 + 65536.0;
        if rows > most {
            p.push(format!(
                "level {li}: the spheres cross {rows:.0} lattice rows, more than {MAX_ROWS_PER_VOXEL} per grid voxel (radii far too large for this grid)"
            ));
            continue;
        }
        for (si, s) in level.spheres.iter().enumerate() {
            let at = format!("level {li} sphere {si}");
            if s.center.len() != d {
                p.push(format!(
                    "{at}: center has {} axes, the grid {d}",
                    s.center.len()
                ));
                continue;
            }
            for (a, &c) in s.center.iter().enumerate() {
                let hi = grid.dims()[a] as f64 + reach;
                if !c.is_finite() || c < -reach || c > hi {
                    p.push(format!(
                        "{at}: center[{a}] = {c} lies outside the grid's reach [{}, {hi}]",
                        -reach
                    ));
                }
            }
            if !s.radius.is_finite() || s.radius < 0.0 || s.radius > reach {
                p.push(format!(
                    "{at}: radius {} out of range (0, {reach}]",
                    s.radius
                ));
            } else if s.radius == 0.0 {
                // Bounded, so the checks below still run (and say what it breaks).
                soft.push(format!("{at}: radius 0 out of range (0, {reach}]"));
            }
            if s.grid.len() != d
                || s.grid
                    .iter()
                    .zip(&level.dims)
                    .any(|(&g, &e)| g as usize >= e)
            {
                p.push(format!(
                    "{at}: grid {:?} outside the level's grid {:?}",
                    s.grid, level.dims
                ));
            }
            if s.r2 < 0 || s.r2 > max_r2 {
                p.push(format!("{at}: r2 {} out of range [0, {max_r2}]", s.r2));
                continue;
            }
            if let Some(ps) = &s.dag_parents {
                let above = if li == 0 {
                    0
                } else {
                    tree.levels[li - 1].spheres.len()
                };
                if ps.len() > above || ps.iter().any(|&q| q as usize >= above) {
                    soft.push(format!("{at}: dag_parents out of range"));
                }
            }
            if leaves {
                // A leaf is the open ball |q − grid|² < r2 around an object voxel, and its
                // radius holds exactly that ball's lattice points.
                if s.r2 < 1 {
                    soft.push(format!(
                        "{at}: leaf r2 {} (a leaf holds its voxel: r2 ≥ 1)",
                        s.r2
                    ));
                    continue;
                }
                let inside = s.grid.len() == d
                    && s.grid
                        .iter()
                        .zip(grid.dims())
                        .all(|(&g, &e)| (g as usize) < e);
                if inside {
                    let d3 = grid.dims3();
                    let g: Vec<usize> = (0..3)
                        .map(|a| if a < d { s.grid[a] as usize } else { 0 })
                        .collect();
                    if !grid.get(g[0] + d3[0] * (g[1] + d3[1] * g[2])) {
                        soft.push(format!(
                            "{at}: leaf grid {:?} is not an object voxel",
                            s.grid
                        ));
                    }
                }
                let tol = 1e-9 * (1.0 + s.radius.abs());
                match leaf_radius(s.r2, d) {
                    Some(r) if s.radius >= r - tol && s.radius <= r + opts.leaf_growth + tol => {}
                    Some(r) => soft.push(format!(
                        "{at}: radius {} does not match r2 {} (its lattice points need radius {r})",
                        s.radius, s.r2
                    )),
                    None => soft.push(format!("{at}: r2 {} has no leaf radius", s.r2)),
                }
            }
        }
    }
    (p, soft)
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
    let budget = tree.max_spheres.is_some();
    let mut leaves_exact = leaves.scale == 1 && !budget;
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
    Report {
        levels,
        problems,
        leaves_exact: (!budget).then_some(leaves_exact),
        g1,
        g2,
        path_uncovered,
        g2p_required: tree.algorithm != Algorithm::Reversible,
    }
}
