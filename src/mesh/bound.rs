//! Meshes bounded by construction: every point of every triangle inside some sphere of every
//! level of the tree.
//!
//! 1. [`voxelize_bounded`]: the solid voxelization plus every voxel whose (closed) cube meets a
//!    triangle, so the centre of every voxel that holds a piece of the surface is an object
//!    voxel and therefore inside some sphere of every level (G1).
//! 2. [`Surface`]: each triangle cut into its pieces inside each voxel cube (convex polygons,
//!    Sutherland–Hodgman), kept per voxel as the list of the pieces' vertices.
//! 3. [`bound_tree`], a pass over the built tree: for each level and each surface voxel, if no
//!    sphere already holds every piece vertex of the voxel, the sphere that contains the voxel
//!    centre and needs the least growth is grown to the farthest piece vertex. A ball is convex,
//!    so holding the vertices of a convex piece is holding the piece: after the pass every
//!    point of every triangle lies in some sphere of every level. The growth is never more than
//!    the farthest corner of the voxel cube (`R + √3/2` voxels at worst), and usually much less
//!    (only the pieces of surface in the cube count, not the whole cube). When every parent of
//!    the tree contained its children before the pass (extended trees, G2), parents are then
//!    refitted bottom-up so that they still do.
//!
//! Radii get a relative slack of [`SLACK`] over the farthest vertex so that the f64 check of
//! `hdma verify` (which tests `|p − c| ≤ R` with no tolerance) holds despite rounding.
use super::clip::{clip_box, dist, voxel_range, P3};
use super::{voxelize, Mesh, VoxelizeOptions, Voxelized};
use crate::error::{Error, Result};
use crate::tree::SphereTree;
use rayon::prelude::*;
use std::collections::HashMap;

/// Relative slack added to grown radii (and absolute, in voxels).
pub const SLACK: f64 = 1e-9;
/// The voxel cubes are widened by this much (voxels) when the triangles are cut, so that
/// every point of a triangle lands in some piece despite rounding.
pub const PAD: f64 = 1e-7;

/// A mesh's surface cut into voxel pieces, in voxel-index space.
#[derive(Clone, Debug, Default)]
pub struct Surface {
    /// The grid the voxels index.
    pub dims: [usize; 3],
    /// `(linear voxel index, vertices of every piece of triangle inside that voxel's cube)`,
    /// sorted by index.
    pub voxels: Vec<(usize, Vec<P3>)>,
}

/// The mesh's vertices in voxel-index space of `v` (voxel `i` has its centre at `i`).
pub fn to_voxel_space(mesh: &Mesh, world: &crate::export::World) -> Mesh {
    let (o, h) = (world.origin, world.voxel_size);
    mesh.map(|p| [(p[0] - o[0]) / h, (p[1] - o[1]) / h, (p[2] - o[2]) / h])
}

/// Whether the plane of the triangle misses the cube of centre `c`, half-size `h`.
fn plane_misses(t: &[P3; 3], c: P3, h: f64) -> bool {
    let e1 = [t[1][0] - t[0][0], t[1][1] - t[0][1], t[1][2] - t[0][2]];
    let e2 = [t[2][0] - t[0][0], t[2][1] - t[0][1], t[2][2] - t[0][2]];
    let n = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    let d = n[0] * (c[0] - t[0][0]) + n[1] * (c[1] - t[0][1]) + n[2] * (c[2] - t[0][2]);
    let r = h * (n[0].abs() + n[1].abs() + n[2].abs());
    // Degenerate normals never skip (the clip decides).
    d.abs() > r * (1.0 + 1e-9) + 1e-12 && r > 0.0
}

/// The pieces of every triangle of `mesh` (in voxel-index space) inside every voxel cube of
/// a grid of `dims` (cubes widened by [`PAD`]).
pub fn surface(mesh: &Mesh, dims: [usize; 3]) -> Surface {
    let tris: Vec<[P3; 3]> = mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| mesh.vertices[i as usize]))
        .collect();
    let per_tri: Vec<Vec<(usize, Vec<P3>)>> = tris
        .par_iter()
        .map(|t| {
            let mut out = Vec::new();
            let Some((lo, hi)) = voxel_range(t, dims, PAD) else {
                return out;
            };
            let h = 0.5 + PAD;
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let c = [x as f64, y as f64, z as f64];
                        if plane_misses(t, c, h) {
                            continue;
                        }
                        let p = clip_box(
                            t,
                            [c[0] - h, c[1] - h, c[2] - h],
                            [c[0] + h, c[1] + h, c[2] + h],
                        );
                        if !p.is_empty() {
                            out.push((x + dims[0] * (y + dims[1] * z), p));
                        }
                    }
                }
            }
            out
        })
        .collect();
    let mut map: HashMap<usize, Vec<P3>> = HashMap::new();
    for list in per_tri {
        for (i, p) in list {
            map.entry(i).or_default().extend(p);
        }
    }
    let mut voxels: Vec<(usize, Vec<P3>)> = map.into_iter().collect();
    voxels.sort_by_key(|v| v.0);
    // Pieces of neighbouring triangles share vertices: keep each once.
    voxels.par_iter_mut().for_each(|(_, pts)| {
        pts.sort_by(|a, b| {
            a[0].total_cmp(&b[0])
                .then(a[1].total_cmp(&b[1]))
                .then(a[2].total_cmp(&b[2]))
        });
        pts.dedup();
    });
    Surface { dims, voxels }
}

/// Voxelizes `mesh` as [`voxelize`] does with `conservative`, adds every voxel holding a piece
/// of the surface, and returns the surface pieces for [`bound_tree`].
pub fn voxelize_bounded(
    mesh: &Mesh,
    opts: &VoxelizeOptions,
    warn: &mut dyn FnMut(&str),
) -> Result<(Voxelized, Surface)> {
    // The surface pieces below mark every voxel whose cube meets a triangle (a superset of
    // `conservative`'s), so the solid voxelization need not mark them again.
    let o = VoxelizeOptions {
        conservative: false,
        ..*opts
    };
    let mut v = voxelize(mesh, &o, warn)?;
    let dims = v.grid.dims3();
    let s = surface(&to_voxel_space(mesh, &v.world), dims);
    let data = v.grid.data_mut();
    for (i, _) in &s.voxels {
        data[*i] = 1;
    }
    Ok((v, s))
}

/// What [`bound_tree`] changed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoundStats {
    /// Per level (root first): spheres whose radius grew.
    pub grown: Vec<usize>,
    /// Per level: the largest growth of a radius, in voxels.
    pub max_growth: Vec<f64>,
    /// Whether parents were refitted to keep containing their children.
    pub refitted_nesting: bool,
}

/// A uniform grid of buckets over sphere bounding boxes.
pub(crate) struct Buckets {
    cell: f64,
    n: [usize; 3],
    lists: Vec<Vec<u32>>,
}

impl Buckets {
    /// Buckets of the spheres `(centre, radius)`, each widened by `pad`, over a grid of `dims`.
    pub(crate) fn new(spheres: &[(P3, f64)], dims: [usize; 3], pad: f64) -> Buckets {
        let mean = spheres.iter().map(|s| s.1).sum::<f64>() / spheres.len().max(1) as f64;
        let cell = (2.0 * mean).clamp(2.0, 32.0);
        let n = dims.map(|d| ((d as f64 + 2.0) / cell).ceil().max(1.0) as usize);
        let mut lists = vec![Vec::new(); n[0] * n[1] * n[2]];
        for (i, (c, r)) in spheres.iter().enumerate() {
            let r = r + pad;
            let mut lo = [0usize; 3];
            let mut hi = [0usize; 3];
            for a in 0..3 {
                lo[a] = Self::axis_cell(cell, n[a], c[a] - r);
                hi[a] = Self::axis_cell(cell, n[a], c[a] + r);
            }
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        lists[x + n[0] * (y + n[1] * z)].push(i as u32);
                    }
                }
            }
        }
        Buckets { cell, n, lists }
    }
    fn axis_cell(cell: f64, n: usize, v: f64) -> usize {
        (((v + 1.0) / cell).floor().max(0.0) as usize).min(n - 1)
    }
    /// The spheres whose widened box may contain `p` (points outside the grid go to the
    /// border cells, which hold every sphere reaching past the border).
    pub(crate) fn at(&self, p: P3) -> &[u32] {
        let c: Vec<usize> = (0..3)
            .map(|a| Self::axis_cell(self.cell, self.n[a], p[a]))
            .collect();
        &self.lists[c[0] + self.n[0] * (c[1] + self.n[1] * c[2])]
    }
}

/// Whether every parent contains each of its children (within `verify`'s tolerance).
fn nested(tree: &SphereTree) -> bool {
    let tol = crate::verify::TOL;
    (1..tree.levels.len()).all(|l| {
        tree.levels[l].spheres.iter().all(|s| match s.parent {
            Some(p) => match tree.levels[l - 1].spheres.get(p as usize) {
                Some(ps) => {
                    let d = dist3(&ps.center, &s.center);
                    d + s.radius - ps.radius <= tol * (1.0 + ps.radius)
                }
                None => false,
            },
            None => false,
        })
    })
}

fn dist3(a: &[f64], b: &[f64]) -> f64 {
    (0..3)
        .map(|k| {
            let d = a.get(k).copied().unwrap_or(0.0) - b.get(k).copied().unwrap_or(0.0);
            d * d
        })
        .sum::<f64>()
        .sqrt()
}

fn center3(c: &[f64]) -> P3 {
    [
        c.first().copied().unwrap_or(0.0),
        c.get(1).copied().unwrap_or(0.0),
        c.get(2).copied().unwrap_or(0.0),
    ]
}

/// Grows the radii of `tree` (built from the grid of [`voxelize_bounded`]) so that every
/// level holds every piece of `surface` (see the module docs). An error when a surface voxel's
/// centre is in no sphere of a level (the tree is not of this grid).
pub fn bound_tree(tree: &mut SphereTree, surface: &Surface) -> Result<BoundStats> {
    let was_nested = nested(tree);
    let mut stats = BoundStats::default();
    for (li, level) in tree.levels.iter_mut().enumerate() {
        let spheres: Vec<(P3, f64)> = level
            .spheres
            .iter()
            .map(|s| (center3(&s.center), s.radius))
            .collect();
        let buckets = Buckets::new(&spheres, surface.dims, 1.0);
        let d = surface.dims;
        let needs: Vec<Option<(u32, f64)>> = surface
            .voxels
            .par_iter()
            .map(|(i, pts)| {
                let v = [
                    (i % d[0]) as f64,
                    ((i / d[0]) % d[1]) as f64,
                    (i / (d[0] * d[1])) as f64,
                ];
                let mut best: Option<(u32, f64, f64)> = None; // (sphere, need, growth)
                // Every piece vertex is within HALF_DIAG of the voxel centre.
                const HALF_DIAG: f64 = 0.8660254037844387 + 2.0 * PAD;
                for &s in buckets.at(v) {
                    let (c, r) = spheres[s as usize];
                    let dv = dist(v, &c);
                    if dv + HALF_DIAG <= r {
                        // Holds the whole (widened) cube.
                        return Ok(None);
                    }
                    let covers_centre =
                        dv <= r * (1.0 + crate::verify::TOL) + crate::verify::TOL;
                    if !covers_centre && dv - HALF_DIAG > r {
                        // Holds no piece vertex and cannot be grown for this voxel.
                        continue;
                    }
                    let need = pts.iter().map(|p| dist(*p, &c)).fold(0.0, f64::max);
                    if need <= r {
                        return Ok(None);
                    }
                    if !covers_centre {
                        continue;
                    }
                    let g = need - r;
                    if best.is_none_or(|b| g < b.2) {
                        best = Some((s, need, g));
                    }
                }
                match best {
                    Some((s, need, _)) => Ok(Some((s, need))),
                    None => Err(Error::Invalid(format!(
                        "level {li}: the surface voxel {v:?} is in no sphere (the tree is not of this mesh's bounded voxelization)"
                    ))),
                }
            })
            .collect::<Result<_>>()?;
        let mut grown = vec![0.0f64; spheres.len()];
        for (s, need) in needs.into_iter().flatten() {
            let r = need * (1.0 + SLACK) + SLACK;
            grown[s as usize] = grown[s as usize].max(r);
        }
        let (mut count, mut max_g) = (0, 0.0f64);
        for (s, r) in level.spheres.iter_mut().zip(&grown) {
            if *r > s.radius {
                count += 1;
                max_g = max_g.max(r - s.radius);
                s.radius = *r;
            }
        }
        stats.grown.push(count);
        stats.max_growth.push(max_g);
    }
    if was_nested {
        for l in (1..tree.levels.len()).rev() {
            let (upper, lower) = tree.levels.split_at_mut(l);
            let parents = &mut upper[l - 1].spheres;
            for s in &lower[0].spheres {
                if let Some(p) = s.parent.and_then(|p| parents.get_mut(p as usize)) {
                    let need = dist3(&p.center, &s.center) + s.radius;
                    if need > p.radius {
                        p.radius = need * (1.0 + 1e-15);
                    }
                }
            }
        }
        stats.refitted_nesting = true;
    }
    Ok(stats)
}

/// Reads, voxelizes (bounded) and spherizes nothing: the mesh file `path` with its surface,
/// for callers that build the tree themselves.
pub fn load_mesh_bounded(
    path: &std::path::Path,
    opts: &VoxelizeOptions,
    warn: &mut dyn FnMut(&str),
) -> Result<(Voxelized, Surface)> {
    let m = super::read_mesh(path)?;
    voxelize_bounded(&m, opts, warn).map_err(|e| match e {
        Error::Invalid(msg) | Error::Format { msg, .. } => Error::format(path, msg),
        Error::Dims { dims, msg } => Error::format(path, format!("grid {dims:?}: {msg}")),
        Error::Memory(msg) => Error::format(path, format!("not enough memory: {msg}")),
        e => e,
    })
}
