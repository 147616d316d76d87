//! The hierarchy: pyramid, Sphere-DAG (Algorithm 1), reversible sphere-tree (Section 3.2) and
//! extended sphere-tree (Algorithm 2), in world space (the input's voxel-index space).
//!
//! The level loop reads like Algorithm 2; every per-voxel stage goes through a [`Backend`].
//! World placement: a voxel `v` of a level of scale `s` (= f^(N−L)) covers the finest voxels
//! `s·v .. s·v + s − 1` and has its centre at `s·v + (s − 1)/2` on each real axis.
use crate::backend::Backend;
use crate::cpu::edt::Border;
use crate::cpu::envelope::Scale;
use crate::cpu::rdma::Ball;
use crate::cpu::reverse::{check_weight, Site};
use crate::error::{Error, Result};
use crate::volume::{coords, dims3, index, Grid};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// Which sphere-tree to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// Section 3.2: every level is the exact RDMA of its pyramid level; parent(s) = C_{L−1}(S(c_s)).
    Reversible,
    /// Algorithm 2: childless parents deleted, radii refitted to contain the children, next
    /// level computed from the union of the refitted balls.
    #[default]
    Extended,
}

impl std::str::FromStr for Algorithm {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reversible" => Ok(Algorithm::Reversible),
            "extended" => Ok(Algorithm::Extended),
            _ => Err(Error::Invalid(format!(
                "algorithm '{s}': expected reversible or extended"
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
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            algorithm: Algorithm::Extended,
            factor: 2,
            border: Border::Background,
            dag: false,
            check_leaves: false,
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
    /// Centre voxel in its own level's grid.
    pub grid: Vec<u32>,
    /// Squared radius of the discrete open ball `|q − grid|² < r2` in its own level's grid.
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
    /// Hamming error at the finest grid: non-object voxel centres inside the spheres, in
    /// percent of the object voxels.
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
}

/// Where the time of a build went.
#[derive(Clone, Debug, Default)]
pub struct BuildStats {
    pub medial_axis: Duration,
    pub or_reduce: Duration,
    pub linking: Duration,
    pub extension: Duration,
    pub error: Duration,
    pub total: Duration,
}

/// One level while building, finest first.
struct Work {
    scale: u64,
    dims: Vec<usize>,
    balls: Vec<Ball>,
    spheres: Vec<Sphere>,
    /// Weight of each sphere for the finest-grid union test in doubled units: the finest voxel
    /// q is inside iff `4|q − C|² < weight` (kept exact: leaves `4·r2`, reversible `4R² + 1`).
    weights: Vec<i64>,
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

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Builds a sphere-tree of `grid` with `backend`. `progress` hears one line per level.
pub fn build<B: Backend>(
    backend: &mut B,
    grid: &Grid,
    opts: &BuildOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<(SphereTree, BuildStats)> {
    let f = opts.factor;
    if f < 2 {
        return Err(Error::Invalid(format!(
            "factor {f}: the pyramid needs a factor of at least 2"
        )));
    }
    if opts.dag && opts.algorithm != Algorithm::Reversible {
        return Err(Error::Invalid("the Sphere-DAG is defined on the reversible pyramid: use --algorithm reversible with --dag".into()));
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
    crate::limits::check_build(grid.dims(), need, backend.device_memory())?;
    let t0 = Instant::now();
    let mut st = BuildStats::default();
    let d = grid.d();

    // Level N: the exact RDMA of the input.
    let finest = backend.upload(grid)?;
    let t = Instant::now();
    let (mut labels, balls) = backend.medial_axis(&finest, opts.border)?;
    st.medial_axis += t.elapsed();
    let dims = grid.dims().to_vec();
    let spheres = balls
        .iter()
        .map(|b| {
            let g = grid_coords(&dims, b.index);
            Sphere {
                center: world_center(&g, 1),
                radius: (b.r2 as f64).sqrt(),
                parent: None,
                grid: g,
                r2: b.r2 as i64,
                dag_parents: None,
            }
        })
        .collect();
    let weights = balls.iter().map(|b| 4 * b.r2 as i64).collect();
    let mut levels = vec![Work {
        scale: 1,
        dims: dims.clone(),
        balls,
        spheres,
        weights,
    }];
    progress(&format!(
        "level 0 (finest): {:?}, {} spheres",
        dims,
        levels[0].balls.len()
    ));
    // F_L of the current level; `None` at level N, whose field is `finest` (one upload).
    let mut field: Option<B::Field> = None;

    // while |AM_N| > 1
    loop {
        let cur = levels.last().expect("one level");
        if cur.spheres.len() <= 1 || cur.dims.iter().all(|&n| n == 1) {
            break;
        }
        // F_{N−1} ← M(F_N)
        let t = Instant::now();
        let next_field = backend.or_reduce(field.as_ref().unwrap_or(&finest), f)?;
        st.or_reduce += t.elapsed();
        let next_dims = backend.field_dims(&next_field);
        // AM_{N−1}, C_{N−1}
        let t = Instant::now();
        let (next_labels, next_balls) = match backend.medial_axis(&next_field, opts.border) {
            Err(Error::NoBackground) => {
                progress(&format!(
                    "stopping at {:?}: the coarser level fills its grid, which has no finite distance in border mode 'ignore'",
                    next_dims
                ));
                break;
            }
            r => r?,
        };
        st.medial_axis += t.elapsed();
        let scale = cur.scale * f as u64;

        // Linking: parent(s) = C_{N−1}(S(c_s)).
        let t = Instant::now();
        let nd3 = dims3(&next_dims);
        let points: Vec<u32> = cur
            .spheres
            .iter()
            .map(|s| {
                let mut c = [0usize; 3];
                for a in 0..d {
                    c[a] = s.grid[a] as usize / f;
                }
                index(nd3, c) as u32
            })
            .collect();
        let plabels = backend.labels_at(&next_labels, &points)?;
        let mut parent_of = Vec::with_capacity(plabels.len());
        for &l in &plabels {
            let t = next_balls
                .binary_search_by_key(&l, |b| b.index)
                .map_err(|_| {
                    Error::Gpu(format!(
                        "internal: label {l} of a coarse voxel is not a medial-axis site"
                    ))
                })?;
            parent_of.push(t);
        }
        let dag = if opts.dag {
            Some(dag_edges(
                backend,
                field.as_ref().unwrap_or(&finest),
                &labels,
                &next_labels,
                &next_balls,
                &levels.last().expect("level").balls,
                f,
            )?)
        } else {
            None
        };
        st.linking += t.elapsed();

        let t = Instant::now();
        let cur = levels.last_mut().expect("one level");
        if let Some(dag) = dag {
            for (s, ps) in cur.spheres.iter_mut().zip(dag) {
                s.dag_parents = Some(ps);
            }
        }
        let next = match opts.algorithm {
            Algorithm::Reversible => {
                for (s, &p) in cur.spheres.iter_mut().zip(&parent_of) {
                    s.parent = Some(p as u32);
                }
                let mut weights = Vec::with_capacity(next_balls.len());
                let spheres = next_balls
                    .iter()
                    .map(|b| {
                        let g = grid_coords(&next_dims, b.index);
                        let t4 = block_ball_4r2(scale, b.r2 as i64, d);
                        weights.push(t4 + 1);
                        Sphere {
                            center: world_center(&g, scale),
                            radius: (t4 as f64).sqrt() / 2.0,
                            parent: None,
                            grid: g,
                            r2: b.r2 as i64,
                            dag_parents: None,
                        }
                    })
                    .collect();
                field = Some(next_field);
                Work {
                    scale,
                    dims: next_dims,
                    balls: next_balls,
                    spheres,
                    weights,
                }
            }
            Algorithm::Extended => {
                // Drop childless parents; each kept parent's radius becomes the smallest that
                // holds every child, as real spheres in world space.
                let mut radius = vec![f64::NEG_INFINITY; next_balls.len()];
                let centers: Vec<Vec<f64>> = next_balls
                    .iter()
                    .map(|b| world_center(&grid_coords(&next_dims, b.index), scale))
                    .collect();
                for (s, &p) in cur.spheres.iter().zip(&parent_of) {
                    let r = dist(&centers[p], &s.center) + s.radius;
                    if r > radius[p] {
                        radius[p] = r;
                    }
                }
                let mut new_index = vec![u32::MAX; next_balls.len()];
                let mut kept_balls = Vec::new();
                let mut spheres = Vec::new();
                let mut sites = Vec::new();
                let mut weights = Vec::new();
                for (i, b) in next_balls.iter().enumerate() {
                    if radius[i] == f64::NEG_INFINITY {
                        continue;
                    }
                    new_index[i] = spheres.len() as u32;
                    let rl = radius[i] / scale as f64;
                    let r2 = (rl * rl).ceil() as i64;
                    let r2 = r2.max(1);
                    sites.push(Site {
                        index: b.index,
                        weight: check_weight(r2)?,
                    });
                    kept_balls.push(Ball {
                        index: b.index,
                        r2: r2 as i32,
                    });
                    // Closed sphere with the verifier's tolerance: lattice points on the sphere are in.
                    let rt = radius[i] * (1.0 + crate::verify::TOL) + crate::verify::TOL;
                    weights.push((4.0 * rt * rt).floor() as i64 + 1);
                    spheres.push(Sphere {
                        center: centers[i].clone(),
                        radius: radius[i],
                        parent: None,
                        grid: grid_coords(&next_dims, b.index),
                        r2,
                        dag_parents: None,
                    });
                }
                for (s, &p) in cur.spheres.iter_mut().zip(&parent_of) {
                    s.parent = Some(new_index[p]);
                }
                // F_{N−1} ← ∪ t
                field = Some(backend.union_of_balls(&next_dims, &sites)?);
                Work {
                    scale,
                    dims: next_dims,
                    balls: kept_balls,
                    spheres,
                    weights,
                }
            }
        };
        st.extension += t.elapsed();
        progress(&format!(
            "level {} (scale {}): {:?}, {} spheres",
            levels.len(),
            next.scale,
            next.dims,
            next.spheres.len()
        ));
        levels.push(next);
        labels = next_labels;
    }
    drop(labels);

    // Errors per level at the finest grid, and the coverage check (G1) that must hold.
    let t = Instant::now();
    let mut out_levels = Vec::with_capacity(levels.len());
    for w in levels.into_iter().rev() {
        let s = w.scale as i64;
        let sc = Scale {
            qs: 2,
            ps: (2 * s) as i32,
            po: (s - 1) as i32,
        };
        let sites = w
            .weights
            .iter()
            .zip(&w.balls)
            .map(|(&weight, b)| {
                Ok(Site {
                    index: b.index,
                    weight: check_weight(weight)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let (extra, missed) = if w.scale == 1 && !opts.check_leaves {
            (0, 0)
        } else {
            backend.hamming(&finest, &w.dims, sc, &sites)?
        };
        if missed != 0 {
            return Err(Error::Invalid(format!(
                "internal: level of scale {} misses {missed} object voxels (coverage guarantee G1 broken); please report this input",
                w.scale
            )));
        }
        if w.scale == 1 && extra != 0 {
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
    st.error += t.elapsed();
    st.total = t0.elapsed();
    let tree = SphereTree {
        format: "hdma-sphere-tree".into(),
        version: 1,
        algorithm: opts.algorithm,
        factor: f,
        border: opts.border,
        dims,
        object_voxels,
        levels: out_levels,
    };
    Ok((tree, st))
}

/// Sphere-DAG edges t → s (Algorithm 1): one scan over the voxels v of F_L, linking the site
/// of v at level L to the site of S(v) at level L−1. Returns, per sphere of level L, its DAG
/// parents (indices into `next_balls`).
fn dag_edges<B: Backend>(
    backend: &mut B,
    field: &B::Field,
    labels: &B::Labels,
    next_labels: &B::Labels,
    next_balls: &[Ball],
    balls: &[Ball],
    f: usize,
) -> Result<Vec<Vec<u32>>> {
    let fine = backend.download(field)?;
    let (_, lab) = backend.read_labels(labels)?;
    let (_, nlab) = backend.read_labels(next_labels)?;
    let d3 = fine.dims3();
    let nd3 = dims3(&crate::cpu::or_reduce::reduced_dims(fine.dims(), f));
    let mut edges: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); balls.len()];
    for v in 0..fine.len() {
        if !fine.get(v) {
            continue;
        }
        let c = coords(d3, v);
        let pv = index(nd3, [c[0] / f, c[1] / f, c[2] / f]);
        let s = balls.binary_search_by_key(&lab[v], |b| b.index);
        let t = next_balls.binary_search_by_key(&nlab[pv], |b| b.index);
        if let (Ok(s), Ok(t)) = (s, t) {
            edges[s].insert(t as u32);
        } else {
            return Err(Error::Invalid(
                "internal: an object voxel's label is not a medial-axis site".into(),
            ));
        }
    }
    Ok(edges.into_iter().map(|e| e.into_iter().collect()).collect())
}
