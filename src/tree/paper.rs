//! The paper's trees: reversible (Section 3.2), extended (Algorithm 2) and the Sphere-DAG
//! (Algorithm 1), level by level on the OR pyramid.
use super::lattice::{from_real, FBall};
use super::progress::{Phase, Reporter};
use super::{
    block_ball_4r2, fixed, grid_coords, leaf_fball, leaf_sphere, world_center, Algorithm,
    BuildOptions, BuildStats, Sphere, Work,
};
use crate::backend::Backend;
use crate::cpu::reverse::check_weight;
use crate::error::{Error, Result};
use crate::medial::Ball;
use crate::medial::Site;
use crate::volume::{coords, dims3, index, Grid};
use std::collections::BTreeSet;
use std::time::Instant;

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The levels of a paper tree, finest first.
pub(super) fn levels<B: Backend>(
    backend: &mut B,
    grid: &Grid,
    finest: &B::Field,
    opts: &BuildOptions,
    st: &mut BuildStats,
    rep: &mut Reporter,
) -> Result<Vec<Work>> {
    let f = opts.factor;
    let d = grid.d();
    // Levels at most: the grid halves (by f) until one voxel.
    let max_dim = grid.dims().iter().copied().max().unwrap_or(1).max(1);
    let mut expected = 1usize;
    while f
        .checked_pow(expected as u32 - 1)
        .is_some_and(|p| p < max_dim)
    {
        expected += 1;
    }
    let frac = |k: usize| 0.9 * (k + 1) as f64 / (expected + 1) as f64;

    // Level N: the exact RDMA of the input.
    let t = Instant::now();
    let (mut labels, balls) = backend.medial_axis(&finest, opts.border)?;
    st.medial_axis += t.elapsed();
    let dims = grid.dims().to_vec();
    let spheres = balls
        .iter()
        .map(|b| {
            let g = grid_coords(&dims, b.index);
            leaf_sphere(g, b.r2 as i64, d)
        })
        .collect();
    let fballs = balls
        .iter()
        .map(|b| leaf_fball(&grid_coords(&dims, b.index), b.r2 as i64))
        .collect();
    let mut levels = vec![Work {
        scale: 1,
        dims: dims.clone(),
        balls,
        spheres,
        fballs,
        exact: true,
    }];
    let msg = format!(
        "level 0 (finest): {:?}, {} spheres",
        dims,
        levels[0].balls.len()
    );
    rep.say(Phase::Leaves, 0, levels[0].balls.len(), frac(0), msg)?;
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
        let next_field = backend.or_reduce(field.as_ref().unwrap_or(finest), f)?;
        st.or_reduce += t.elapsed();
        let next_dims = backend.field_dims(&next_field);
        // AM_{N−1}, C_{N−1}
        let t = Instant::now();
        let (next_labels, next_balls) = match backend.medial_axis(&next_field, opts.border) {
            Err(Error::NoBackground) => {
                rep.note(format!(
                    "stopping at {:?}: the coarser level fills its grid, which has no finite distance in border mode 'ignore'",
                    next_dims
                ))?;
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
                    Error::internal(
                        "linking",
                        format!("label {l} of a coarse voxel is not a medial-axis site"),
                    )
                })?;
            parent_of.push(t);
        }
        let dag = if opts.dag {
            Some(dag_edges(
                backend,
                field.as_ref().unwrap_or(finest),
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
                let mut fballs = Vec::with_capacity(next_balls.len());
                let spheres = next_balls
                    .iter()
                    .map(|b| {
                        let g = grid_coords(&next_dims, b.index);
                        let t4 = block_ball_4r2(scale, b.r2 as i64, d);
                        fballs.push(FBall {
                            c: fixed(&world_center(&g, scale)),
                            r2: 16 * t4,
                        });
                        Sphere {
                            center: world_center(&g, scale),
                            // √t4 / 2, rounded up where needed: its square holds 16·t4 / Q².
                            radius: super::lattice::radius_of(16 * t4),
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
                    fballs,
                    exact: false,
                }
            }
            // (the tight tree has its own loop)
            Algorithm::Extended | Algorithm::Tight => {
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
                let mut fballs = Vec::new();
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
                    fballs.push(from_real(&centers[i], radius[i]));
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
                    fballs,
                    exact: false,
                }
            }
        };
        st.extension += t.elapsed();
        let msg = format!(
            "level {} (scale {}): {:?}, {} spheres",
            levels.len(),
            next.scale,
            next.dims,
            next.spheres.len()
        );
        rep.say(
            Phase::Pyramid,
            levels.len(),
            next.spheres.len(),
            frac(levels.len()),
            msg,
        )?;
        levels.push(next);
        labels = next_labels;
    }
    Ok(levels)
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
