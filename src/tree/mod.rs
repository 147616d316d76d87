//! The hierarchy: the tight tree (default: every level fitted to the object voxels, exact
//! coverage and path coverage), and the paper's Sphere-DAG (Algorithm 1), reversible
//! sphere-tree (Section 3.2) and extended sphere-tree (Algorithm 2), in world space (the
//! input's voxel-index space).
//!
//! Files: `paper.rs` (the paper's level loop), `tight.rs` (the tight tree: leaves, then
//! `divide.rs` splits the leaf sets top down into levels), `fit.rs` (one sphere fitted to a
//! voxel set), `link.rs` (labels to balls), `budget.rs` (an exact sphere budget for the paper's
//! trees), `lattice.rs` (exact sphere/lattice arithmetic and the error count), `objects.rs` (the
//! object voxels as rows). Every per-voxel stage of the pyramid goes
//! through a [`Backend`].
//! World placement: a voxel `v` of a level of scale `s` (= f^(N−L)) covers the finest voxels
//! `s·v .. s·v + s − 1` and has its centre at `s·v + (s − 1)/2` on each real axis.
mod budget;
mod divide;
pub(crate) mod fit;
mod hull;
pub(crate) mod lattice;
mod link;
pub(crate) mod objects;
mod paper;
mod progress;
mod shrink;
mod tight;
pub use progress::{spawn_build, BuildHandle, CancelToken, Phase, Progress};

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::medial::Ball;
use crate::medial::Border;
use crate::volume::{coords, dims3, Grid};
use lattice::{FBall, Q};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Which sphere-tree to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// Tight levels (default): the leaves are the exact RDMA; every object voxel belongs to the
    /// leaf set of its power label; the leaf sets are split top down into levels of 1, B, B², …
    /// spheres, each fitted to its voxels (free centre, exact radius). Exact coverage (G1) and
    /// path coverage (G2p) by construction.
    #[default]
    Tight,
    /// Section 3.2: every level is the exact RDMA of its pyramid level; parent(s) = C_{L−1}(S(c_s)).
    Reversible,
    /// Algorithm 2: childless parents deleted, radii refitted to contain the children, next
    /// level computed from the union of the refitted balls.
    Extended,
}

impl std::str::FromStr for Algorithm {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reversible" => Ok(Algorithm::Reversible),
            "extended" => Ok(Algorithm::Extended),
            "tight" => Ok(Algorithm::Tight),
            _ => Err(Error::Invalid(format!(
                "algorithm '{s}': expected tight, reversible or extended"
            ))),
        }
    }
}

/// Options of a build.
#[derive(Clone, Debug)]
pub struct BuildOptions {
    /// Which tree.
    pub algorithm: Algorithm,
    /// Pyramid factor f ≥ 2.
    pub factor: usize,
    /// Border mode of every level's distance transform.
    pub border: Border,
    /// Also record the Sphere-DAG edges (Algorithm 1; reversible only).
    pub dag: bool,
    /// Also count the leaves' error at the finest grid, and refuse the tree unless it is zero
    /// with no object voxel missed. Off by default: the leaves are the RDMA, whose balls hold
    /// no background voxel (radius² = DT²) and contain every object voxel (each voxel lies in
    /// the ball of its power label, which the RDMA keeps), so the count is 0 by construction,
    /// and it costs a third to a half of all the levels' counts (15–20 % of a build).
    /// `hdma verify` checks it independently.
    pub check_leaves: bool,
    /// Tight tree: every parent sphere contains each of its child spheres (G2), not only the
    /// object voxels of its children.
    pub nested: bool,
    /// Keep only the levels of at most this many spheres, and make the finest kept level the
    /// best set of at most this many spheres (leaves are then no longer the exact RDMA).
    pub max_spheres: Option<usize>,
    /// Tight tree: each level has B times the spheres of the one above (1, B, B², …; a level
    /// no tighter than a coarser one is left out).
    pub branch: usize,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            algorithm: Algorithm::Tight,
            factor: 2,
            border: Border::Background,
            dag: false,
            check_leaves: false,
            nested: false,
            max_spheres: None,
            branch: 8,
        }
    }
}

/// One sphere of a level, in world space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sphere {
    /// Centre in the input's voxel-index space (one entry per axis).
    pub center: Vec<f64>,
    /// Radius in input voxels. Closed sphere; leaves are open discrete balls (see `r2`).
    pub radius: f64,
    /// Index of the parent in the previous (coarser) level; null at the root level.
    pub parent: Option<u32>,
    /// Centre voxel in its own level's grid (tight levels: of the pyramid ball the sphere was
    /// fitted from).
    pub grid: Vec<u32>,
    /// Squared radius of the discrete open ball `|q − grid|² < r2` in its own level's grid
    /// (tight levels: of that pyramid ball).
    pub r2: i64,
    /// Sphere-DAG parents (Algorithm 1), when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dag_parents: Option<Vec<u32>>,
}

/// One level of the tree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Level {
    /// Finest voxels per level voxel along each axis (f^(N−L)).
    pub scale: u64,
    /// Extents of the level's grid.
    pub dims: Vec<usize>,
    /// Error: lattice points (voxel centres, over the whole lattice, also outside the input
    /// grid) inside the level's closed spheres that are not object voxels, in percent of the
    /// object voxels.
    pub error_percent: f64,
    /// The count behind `error_percent`.
    pub extra_voxels: u64,
    /// The spheres, ordered by centre voxel (x fastest).
    pub spheres: Vec<Sphere>,
}

/// A sphere-tree: levels ordered root first, leaves (the exact RDMA of the input) last.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SphereTree {
    /// Always "hdma-sphere-tree".
    pub format: String,
    /// Schema version (1).
    pub version: u32,
    /// Which tree.
    pub algorithm: Algorithm,
    /// Pyramid factor.
    pub factor: usize,
    /// Border mode.
    pub border: Border,
    /// Extents of the input grid.
    pub dims: Vec<usize>,
    /// Number of object voxels of the input.
    pub object_voxels: u64,
    /// Levels, root first.
    pub levels: Vec<Level>,
    /// Built with `--nested`: every sphere lies inside its parent (G2).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub nested: bool,
    /// Built with `--max-spheres K`: the finest level is a budget cut, not the exact leaves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_spheres: Option<usize>,
}

/// Where the time of a build went.
#[derive(Clone, Debug, Default)]
pub struct BuildStats {
    /// Fitting spheres to leaf sets (and cutting to a sphere budget).
    pub fitting: Duration,
    /// Distance transform, power labels and RDMA of every level.
    pub medial_axis: Duration,
    /// OR reductions to the coarser levels.
    pub or_reduce: Duration,
    /// Linking each level's spheres to their parents.
    pub linking: Duration,
    /// Extending parents to contain their children.
    pub extension: Duration,
    /// Measuring the error of every level.
    pub error: Duration,
    /// The whole build.
    pub total: Duration,
}

/// One level while building, finest first.
struct Work {
    scale: u64,
    dims: Vec<usize>,
    balls: Vec<Ball>,
    spheres: Vec<Sphere>,
    /// The spheres as exact fixed-point closed balls (the error count's input).
    fballs: Vec<FBall>,
    /// The level is the exact RDMA of the input (the leaves).
    exact: bool,
}

/// A centre in fixed point (1/Q voxel).
fn fixed(c: &[f64]) -> [i64; 3] {
    let mut out = [0; 3];
    for (o, &v) in out.iter_mut().zip(c) {
        *o = (v * Q as f64).round() as i64;
    }
    out
}

/// The leaf ball `|q − g|² < r2` as a closed fixed-point ball (the same lattice points).
fn leaf_fball(g: &[u32], r2: i64) -> FBall {
    let mut c = [0; 3];
    for (o, &v) in c.iter_mut().zip(g) {
        *o = Q * v as i64;
    }
    FBall {
        c,
        r2: Q * Q * (r2 - 1),
    }
}

/// The largest squared norm of an integer vector of `d` coordinates below `r2` (≥ 1): the
/// closed sphere of that radius holds exactly the lattice points of the open ball of `r2`.
pub fn leaf_norm2(r2: i64, d: usize) -> i64 {
    let sum_of_squares = |n: i64| -> bool {
        match d {
            1 => lattice::isqrt(n).pow(2) == n,
            2 => (0..=lattice::isqrt(n)).any(|a| lattice::isqrt(n - a * a).pow(2) == n - a * a),
            _ => {
                // Legendre: n is a sum of three squares unless n = 4^a (8b + 7).
                let mut m = n;
                while m > 0 && m % 4 == 0 {
                    m /= 4;
                }
                m % 8 != 7
            }
        }
    };
    let mut n = r2 - 1;
    while n > 0 && !sum_of_squares(n) {
        n -= 1;
    }
    n.max(0)
}

/// The radius written for a sphere whose exact squared radius is `r2` voxels²: `√r2` (the least
/// double whose square is at least r2), except
/// that a sphere of one voxel (r2 = 0) gets 0.5, which holds the same single lattice point
/// (planners and simulators refuse spheres of radius 0).
pub(crate) fn real_radius(r2: f64) -> f64 {
    if r2 <= 0.0 {
        0.5
    } else {
        // √r2 rounded up where rounding to nearest falls short, so that a voxel at squared
        // distance r2 also tests inside in doubles.
        lattice::covering_sqrt(r2)
    }
}

/// A leaf sphere: centre at voxel `g`, real radius `√max{|a|² < r2}` (same lattice points as
/// the open discrete ball).
fn leaf_sphere(g: Vec<u32>, r2: i64, d: usize) -> Sphere {
    Sphere {
        center: world_center(&g, 1),
        radius: real_radius(leaf_norm2(r2, d) as f64),
        parent: None,
        grid: g,
        r2,
        dag_parents: None,
    }
}

/// World centre of grid voxel `g` of a level of scale `s`.
fn world_center(g: &[u32], s: u64) -> Vec<f64> {
    g.iter()
        .map(|&c| s as f64 * c as f64 + (s as f64 - 1.0) / 2.0)
        .collect()
}

fn grid_coords(dims: &[usize], i: u32) -> Vec<u32> {
    let c = coords(dims3(dims), i as usize);
    c[..dims.len()].iter().map(|&v| v as u32).collect()
}

/// `4R²` of the smallest sphere centred at the world centre of `c` that holds the centre of
/// every finest voxel of every block in the discrete ball `|v − c|² < r2` of a level of scale
/// `s`: `max Σ (2s|a_i| + s − 1)²` over the ball's offsets `a` (the maximum lies on the outer
/// shell of the positive octant).
pub fn block_ball_4r2(s: u64, r2: i64, d: usize) -> i64 {
    let s = s as i64;
    let term = |a: i64| (2 * s * a + s - 1).pow(2);
    let rmax = |rest: i64| -> i64 {
        // largest a ≥ 0 with a² < rest (rest ≥ 1)
        let mut a = ((rest - 1) as f64).sqrt() as i64;
        while a * a >= rest {
            a -= 1;
        }
        while (a + 1) * (a + 1) < rest {
            a += 1;
        }
        a
    };
    let mut best = 0;
    match d {
        1 => best = term(rmax(r2)),
        2 => {
            for a0 in 0..=rmax(r2) {
                best = best.max(term(a0) + term(rmax(r2 - a0 * a0)));
            }
        }
        _ => {
            for a0 in 0..=rmax(r2) {
                let r1 = r2 - a0 * a0;
                for a1 in 0..=rmax(r1) {
                    best = best.max(term(a0) + term(a1) + term(rmax(r1 - a1 * a1)));
                }
            }
        }
    }
    best
}

/// Host bytes per finest voxel the tight tree adds to a backend's own need, budgeted for
/// the object rows as bits with running counts (0.4 B), and per object voxel its leaf set (4 B)
/// and its share of the leaf sets' row-end points (24 B each, at most two per row of a leaf set).
pub(crate) const TIGHT_HOST_BYTES_PER_VOXEL: u64 = 2;

/// Builds a sphere-tree of `grid` with `backend`. `progress` hears one line per level (see
/// [`build_with`] for structured progress and cancellation).
///
/// ```
/// # fn main() -> hdma::Result<()> {
/// use hdma::backend::CpuBackend;
/// use hdma::tree::{build, Algorithm, BuildOptions};
/// let grid = hdma::shapes::parse_shape("ball:24")?;
/// let opts = BuildOptions { algorithm: Algorithm::Extended, ..Default::default() };
/// let (tree, stats) = build(&mut CpuBackend, &grid, &opts, &mut |line| eprintln!("{line}"))?;
/// assert_eq!(tree.levels[0].spheres.len(), 1); // the root
/// assert_eq!(tree.levels.last().unwrap().error_percent, 0.0); // exact leaves
/// # let _ = stats; Ok(()) }
/// ```
pub fn build<B: Backend>(
    backend: &mut B,
    grid: &Grid,
    opts: &BuildOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<(SphereTree, BuildStats)> {
    build_with(backend, grid, opts, &mut |p| progress(&p.message), None)
}

/// [`build`] with structured [`Progress`] (phase, level, spheres, fraction done) and a
/// [`CancelToken`] checked between levels and steps.
///
/// ```
/// # fn main() -> hdma::Result<()> {
/// use hdma::tree::{build_with, CancelToken, Phase};
/// let grid = hdma::shapes::parse_shape("ball:24")?;
/// let cancel = CancelToken::new();
/// let mut last = 0.0;
/// let (tree, _) = build_with(&mut hdma::backend::CpuBackend, &grid, &Default::default(),
///     &mut |p| { assert!(p.fraction >= last); last = p.fraction; }, Some(&cancel))?;
/// assert_eq!(last, 1.0);
/// cancel.cancel();
/// let again = build_with(&mut hdma::backend::CpuBackend, &grid, &Default::default(), &mut |_| {}, Some(&cancel));
/// assert!(matches!(again, Err(hdma::Error::Cancelled)));
/// # let _ = (tree, Phase::Done); Ok(()) }
/// ```
pub fn build_with<B: Backend>(
    backend: &mut B,
    grid: &Grid,
    opts: &BuildOptions,
    progress: &mut dyn FnMut(&Progress),
    cancel: Option<&CancelToken>,
) -> Result<(SphereTree, BuildStats)> {
    let mut rep = progress::Reporter::new(progress, cancel);
    rep.check()?;
    let f = opts.factor;
    if f < 2 {
        return Err(Error::Invalid(format!(
            "factor {f}: the pyramid needs a factor of at least 2"
        )));
    }
    if opts.dag && opts.algorithm != Algorithm::Reversible {
        return Err(Error::Invalid("the Sphere-DAG is defined on the reversible pyramid: use Algorithm::Reversible with BuildOptions::dag".into()));
    }
    if opts.nested && opts.algorithm != Algorithm::Tight {
        return Err(Error::Invalid(
            "BuildOptions::nested applies to the tight tree (the extended tree is always nested)"
                .into(),
        ));
    }
    if opts.max_spheres == Some(0) {
        return Err(Error::Invalid(
            "BuildOptions::max_spheres 0: a level needs at least one sphere".into(),
        ));
    }
    let object_voxels = grid.count() as u64;
    if object_voxels == 0 {
        return Err(Error::EmptyObject);
    }
    let mut need = backend.memory_need();
    if opts.dag {
        // The Sphere-DAG scan brings both levels' labels to the host (4 + 4/f^d B/voxel) and
        // the field (1 B/voxel).
        need.host += 10;
    }
    if opts.algorithm == Algorithm::Tight {
        need.host += TIGHT_HOST_BYTES_PER_VOXEL;
    }
    crate::limits::check_build(grid.dims(), need, backend.device_memory())?;
    rep.note(format!(
        "medial axis of {:?} ({object_voxels} object voxels) on {}",
        grid.dims(),
        backend.describe()
    ))?;
    let t0 = Instant::now();
    let mut st = BuildStats::default();
    let finest = backend.upload(grid)?;
    // The object list is made after the medial axis, whose buffers are the build's peak.
    let (mut levels, objects) = match opts.algorithm {
        Algorithm::Tight => tight::levels(backend, grid, &finest, opts, &mut st, &mut rep)?,
        _ => {
            let levels = paper::levels(backend, grid, &finest, opts, &mut st, &mut rep)?;
            (levels, objects::Objects::from_grid(grid))
        }
    };
    if opts.branch < 2 {
        return Err(Error::Invalid(format!(
            "BuildOptions::branch {}: a level needs at least 2 children per sphere",
            opts.branch
        )));
    }
    if let (Some(k), false) = (opts.max_spheres, opts.algorithm == Algorithm::Tight) {
        let t = Instant::now();
        levels = budget::cut(&objects, levels, k, opts, &mut rep)?;
        st.fitting += t.elapsed();
    }

    // Errors per level over the whole lattice, and the coverage check (G1) that must hold:
    // on the backend where it counts the spheres itself (the GPU, when asked:
    // `GpuBackend::set_device_counts`), else on the host.
    let t = Instant::now();
    let mut out_levels = Vec::with_capacity(levels.len());
    let mut exact = Vec::with_capacity(levels.len());
    for w in levels.into_iter().rev() {
        let exact_leaves = w.exact;
        exact.push(exact_leaves);
        let (extra, missed) =
            if exact_leaves && !opts.check_leaves && opts.border == Border::Background {
                // The leaves are the RDMA: their balls hold no background voxel and stay in the
                // grid (border `background`), and each voxel lies in its power label's ball.
                (0, 0)
            } else {
                let balls: Vec<[i64; 4]> = w
                    .fballs
                    .iter()
                    .map(|b| [b.c[0], b.c[1], b.c[2], b.r2])
                    .collect();
                let (lat, inobj) = match backend.union_count(&finest, &balls)? {
                    Some(c) => c,
                    None => lattice::union_counts(&objects, &w.fballs),
                };
                (lat - inobj, object_voxels - inobj)
            };
        if missed != 0 {
            return Err(Error::Invalid(format!(
                "internal: level of scale {} misses {missed} object voxels (coverage guarantee G1 broken); please report this input",
                w.scale
            )));
        }
        if exact_leaves && opts.check_leaves && extra != 0 && opts.border == Border::Background {
            return Err(Error::Invalid(format!(
                "internal: the leaves cover {extra} background voxels (exactness guarantee G3 broken); please report this input"
            )));
        }
        out_levels.push(Level {
            scale: w.scale,
            dims: w.dims,
            error_percent: 100.0 * extra as f64 / object_voxels as f64,
            extra_voxels: extra,
            spheres: w.spheres,
        });
    }
    drop(finest);
    if opts.algorithm == Algorithm::Tight {
        // Twins first, so that a level of copies of one sphere counts as that sphere; then
        // again, for the children linked past a level left out.
        let mut twins = budget::merge_twins(&mut out_levels);
        for line in budget::drop_dominated(&mut out_levels, &exact) {
            rep.note(line)?;
        }
        twins += budget::merge_twins(&mut out_levels);
        if twins > 0 {
            rep.note(format!(
                "{twins} spheres merged into a twin (the same sphere under the same parent)"
            ))?;
        }
    }
    st.error += t.elapsed();
    st.total = t0.elapsed();
    let finest_spheres = out_levels.last().map_or(0, |l| l.spheres.len());
    rep.say(
        Phase::Done,
        0,
        finest_spheres,
        1.0,
        format!("done: {} levels", out_levels.len()),
    )?;
    let tree = SphereTree {
        format: "hdma-sphere-tree".into(),
        version: 1,
        algorithm: opts.algorithm,
        factor: f,
        border: opts.border,
        dims: grid.dims().to_vec(),
        object_voxels,
        levels: out_levels,
        nested: opts.nested,
        max_spheres: opts.max_spheres,
    };
    Ok((tree, st))
}

/// Recounts every level's error of `tree` against `grid` (after its radii were changed, e.g.
/// by the mesh bound), with the same exact count as the builder.
pub fn recount(tree: &mut SphereTree, grid: &Grid) {
    let objects = objects::Objects::from_grid(grid);
    let n = grid.count().max(1) as u64;
    for l in &mut tree.levels {
        let balls: Vec<FBall> = l
            .spheres
            .iter()
            .map(|s| lattice::from_real(&s.center, s.radius))
            .collect();
        let (lat, inobj) = lattice::union_counts(&objects, &balls);
        l.extra_voxels = lat - inobj;
        l.error_percent = 100.0 * l.extra_voxels as f64 / n as f64;
    }
}
