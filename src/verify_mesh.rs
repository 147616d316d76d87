//! The mesh check of `hdma verify TREE.json MESH`: is every point of every triangle inside
//! some sphere of every level?
//!
//! The test is provably conservative: each triangle is cut into its convex pieces inside the
//! unit cubes of the tree's voxel grid (the mesh is placed with the `origin` and `voxel_size`
//! the tree file records); a piece is proven covered when one sphere contains all of its
//! vertices (a ball is convex, so it then contains the whole piece). A piece no single sphere
//! holds is halved across its longest side and each half tried again, down to `max_depth`
//! halvings; what is left unproven is reported (area and count). The containment test is
//! `|p − c| ≤ R` in f64 with no tolerance: the clipped vertices carry rounding errors of about
//! 1e-15 voxel, far below the 1e-9 relative slack the bounded builder leaves.
//!
//! Independent of the builder: it reads only the tree file's centres and radii and the mesh.
use crate::mesh::clip::{clip_box, clip_half, dist, voxel_range, P3};
use crate::mesh::Mesh;
use crate::tree::SphereTree;
use rayon::prelude::*;

/// Halvings of a piece before it counts as unproven.
pub const DEFAULT_DEPTH: u32 = 8;

/// The mesh check of one level.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshLevelReport {
    /// Spheres of the level.
    pub spheres: usize,
    /// Pieces (triangle ∩ voxel cube) tested.
    pub pieces: usize,
    /// Pieces with some part that no sphere was proven to hold.
    pub unproven_pieces: usize,
    /// Area of the unproven parts, in percent of the mesh's area.
    pub unproven_area_percent: f64,
}

/// The mesh check of every level (root first).
#[derive(Clone, Debug, PartialEq)]
pub struct MeshReport {
    /// The check of every level, root first.
    pub levels: Vec<MeshLevelReport>,
    /// The mesh's area, in voxels².
    pub area: f64,
}

impl MeshReport {
    /// Whether every level provably holds the whole mesh.
    pub fn bounded(&self) -> bool {
        self.levels.iter().all(|l| l.unproven_pieces == 0)
    }
}

fn sub(a: P3, b: P3) -> P3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Area of a planar convex polygon.
fn area(p: &[P3]) -> f64 {
    let mut s = [0.0; 3];
    for i in 1..p.len().saturating_sub(1) {
        let (a, b) = (sub(p[i], p[0]), sub(p[i + 1], p[0]));
        s[0] += a[1] * b[2] - a[2] * b[1];
        s[1] += a[2] * b[0] - a[0] * b[2];
        s[2] += a[0] * b[1] - a[1] * b[0];
    }
    0.5 * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt()
}

struct Index {
    spheres: Vec<(P3, f64)>,
    buckets: crate::mesh::bound::Buckets,
}

impl Index {
    fn holds(&self, piece: &[P3]) -> bool {
        self.buckets.at(piece[0]).iter().any(|&s| {
            let (c, r) = self.spheres[s as usize];
            piece.iter().all(|p| dist(*p, &c) <= r)
        })
    }
    /// Unproven area of `piece` after at most `depth` halvings.
    fn unproven(&self, piece: &[P3], depth: u32) -> f64 {
        if piece.len() < 3 || self.holds(piece) {
            return 0.0;
        }
        if depth == 0 {
            return area(piece).max(f64::MIN_POSITIVE);
        }
        let mut ax = 0;
        let mut ext = [0.0f64; 3];
        let mut mid = [0.0f64; 3];
        for a in 0..3 {
            let lo = piece.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
            let hi = piece.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max);
            ext[a] = hi - lo;
            mid[a] = 0.5 * (lo + hi);
            if ext[a] > ext[ax] {
                ax = a;
            }
        }
        if ext[ax] <= 0.0 {
            return area(piece);
        }
        let a = clip_half(piece, ax, mid[ax], 1.0);
        let b = clip_half(piece, ax, mid[ax], -1.0);
        self.unproven(&a, depth - 1) + self.unproven(&b, depth - 1)
    }
}

/// Checks `mesh`, given in the tree's voxel-index space (see
/// [`crate::mesh::bound::to_voxel_space`]), against every level of `tree`.
pub fn verify_mesh(tree: &SphereTree, mesh: &Mesh, max_depth: u32) -> MeshReport {
    let tris: Vec<[P3; 3]> = mesh
        .triangles
        .iter()
        .filter(|t| t.iter().all(|&i| (i as usize) < mesh.vertices.len()))
        .map(|t| t.map(|i| mesh.vertices[i as usize]))
        .collect();
    let total: f64 = tris.iter().map(|t| area(t)).sum();
    // Pieces over a grid that holds the whole mesh (its own box, from voxel 0 of the tree's
    // space, which every mesh built by hdma lies within).
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for t in &tris {
        for p in t {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
    }
    let off: [f64; 3] = lo.map(|v| {
        if v.is_finite() {
            (v.floor() - 1.0).min(0.0)
        } else {
            0.0
        }
    });
    let dims: [usize; 3] =
        std::array::from_fn(|a| ((hi[a] - off[a]).max(0.0).ceil() as usize + 2).max(1));
    let mut levels = Vec::new();
    for level in &tree.levels {
        let spheres: Vec<(P3, f64)> = level
            .spheres
            .iter()
            .map(|s| {
                let c: P3 =
                    std::array::from_fn(|a| s.center.get(a).copied().unwrap_or(0.0) - off[a]);
                (c, if s.radius.is_finite() { s.radius } else { -1.0 })
            })
            .collect();
        let index = Index {
            buckets: crate::mesh::bound::Buckets::new(&spheres, dims, 1e-6),
            spheres,
        };
        let per: Vec<(usize, usize, f64)> = tris
            .par_iter()
            .map(|t| {
                let t: [P3; 3] = t.map(|p| [p[0] - off[0], p[1] - off[1], p[2] - off[2]]);
                let (mut pieces, mut bad, mut a) = (0, 0, 0.0);
                let Some((lo, hi)) = voxel_range(&t, dims, 0.0) else {
                    return (0, 0, 0.0);
                };
                for z in lo[2]..=hi[2] {
                    for y in lo[1]..=hi[1] {
                        for x in lo[0]..=hi[0] {
                            let c = [x as f64, y as f64, z as f64];
                            let p = clip_box(
                                &t,
                                [c[0] - 0.5, c[1] - 0.5, c[2] - 0.5],
                                [c[0] + 0.5, c[1] + 0.5, c[2] + 0.5],
                            );
                            if p.is_empty() {
                                continue;
                            }
                            pieces += 1;
                            let u = index.unproven(&p, max_depth);
                            if u > 0.0 {
                                bad += 1;
                                a += u;
                            }
                        }
                    }
                }
                (pieces, bad, a)
            })
            .collect();
        let pieces = per.iter().map(|p| p.0).sum();
        let unproven_pieces = per.iter().map(|p| p.1).sum();
        let ua: f64 = per.iter().map(|p| p.2).sum();
        levels.push(MeshLevelReport {
            spheres: level.spheres.len(),
            pieces,
            unproven_pieces,
            unproven_area_percent: 100.0 * ua / total.max(f64::MIN_POSITIVE),
        });
    }
    MeshReport {
        levels,
        area: total,
    }
}
