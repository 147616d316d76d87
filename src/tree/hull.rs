//! Which voxels of a set can be the farthest from some centre: only vertices of the set's
//! convex hull can (the squared distance is strictly convex, so on a segment or a face its
//! largest value is at a corner and nowhere else). The test here is exact and conservative: a
//! voxel is dropped only when it is not a vertex of the 2-D hull of the voxels in one of its
//! three axis planes, which proves it is not a vertex of the 3-D hull either.

/// Strict vertices of the 2-D convex hull of `p` (distinct points): their positions in `p`.
/// Andrew's monotone chain with exact integer cross products; collinear points are not
/// vertices.
fn hull_2d(p: &[(i64, i64)]) -> Vec<usize> {
    if p.len() <= 2 {
        return (0..p.len()).collect();
    }
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_unstable_by_key(|&i| p[i]);
    let cross = |o: usize, a: usize, b: usize| {
        let (o, a, b) = (p[o], p[a], p[b]);
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<usize> = Vec::with_capacity(2 * p.len());
    // Lower chain left to right, then upper chain right to left.
    for pass in 0..2 {
        let start = hull.len();
        for t in 0..order.len() {
            let i = if pass == 0 {
                order[t]
            } else {
                order[order.len() - 1 - t]
            };
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], i) <= 0
            {
                hull.pop();
            }
            hull.push(i);
        }
        // The chain's last point is the next chain's first.
        hull.pop();
    }
    hull.sort_unstable();
    hull.dedup();
    hull
}

/// For each of `pts` (distinct voxels), whether it may be a vertex of their convex hull:
/// `false` only for voxels proven not to be (not a vertex of the hull of the voxels in its z, y
/// or x plane, taken in turn among the voxels still kept).
pub fn may_be_vertex(pts: &[[i32; 3]]) -> Vec<bool> {
    let mut keep = vec![true; pts.len()];
    if pts.len() <= 4 {
        return keep;
    }
    for axis in [2usize, 1, 0] {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let mut alive: Vec<usize> = (0..pts.len()).filter(|&i| keep[i]).collect();
        alive.sort_unstable_by_key(|&i| pts[i][axis]);
        let mut plane: Vec<(i64, i64)> = Vec::new();
        for group in alive.chunk_by(|&a, &b| pts[a][axis] == pts[b][axis]) {
            if group.len() <= 2 {
                continue;
            }
            plane.clear();
            plane.extend(group.iter().map(|&i| (pts[i][u] as i64, pts[i][v] as i64)));
            let mut vertex = vec![false; group.len()];
            for k in hull_2d(&plane) {
                vertex[k] = true;
            }
            for (k, &i) in group.iter().enumerate() {
                keep[i] = vertex[k];
            }
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn d2(p: [i32; 3], c: [i64; 3]) -> i64 {
        (0..3).map(|a| (8 * p[a] as i64 - c[a]).pow(2)).sum()
    }

    /// The first voxel at the largest distance from every centre is kept, on random sets
    /// (row ends of random blobs, as the fits hold them, and scattered points), in 1-D to 3-D.
    #[test]
    fn the_farthest_voxel_is_always_kept() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut dropped = 0usize;
        for case in 0..400 {
            let d = 1 + case % 3;
            let ext = [
                rng.gen_range(1..20),
                rng.gen_range(1..20),
                rng.gen_range(1..20),
            ];
            let mut pts: Vec<[i32; 3]> = Vec::new();
            let ball = case % 2 == 0;
            let (c, r) = (
                [
                    ext[0] as f64 / 2.0,
                    ext[1] as f64 / 2.0,
                    ext[2] as f64 / 2.0,
                ],
                rng.gen_range(1.0..12.0f64),
            );
            for z in 0..if d == 3 { ext[2] } else { 1 } {
                for y in 0..if d >= 2 { ext[1] } else { 1 } {
                    let xs: Vec<i32> = (0..ext[0])
                        .filter(|&x| {
                            if ball {
                                let q = [x as f64, y as f64, z as f64];
                                (0..3).map(|a| (q[a] - c[a]).powi(2)).sum::<f64>() <= r * r
                            } else {
                                rng.gen_bool(0.3)
                            }
                        })
                        .collect();
                    if let (Some(&a), Some(&b)) = (xs.first(), xs.last()) {
                        pts.push([a, y, z]);
                        if b != a {
                            pts.push([b, y, z]);
                        }
                        // Scattered sets also keep inner points of a row.
                        if !ball && xs.len() > 2 {
                            pts.push([xs[xs.len() / 2], y, z]);
                        }
                    }
                }
            }
            pts.sort();
            pts.dedup();
            let keep = may_be_vertex(&pts);
            dropped += keep.iter().filter(|&&k| !k).count();
            for _ in 0..40 {
                let c: [i64; 3] = std::array::from_fn(|a| {
                    if a < d {
                        rng.gen_range(-80..8 * ext[a] as i64 + 80)
                    } else {
                        0
                    }
                });
                let m = pts.iter().map(|&p| d2(p, c)).max();
                let first = pts.iter().position(|&p| Some(d2(p, c)) == m);
                if let Some(f) = first {
                    assert!(
                        keep[f],
                        "case {case}: the farthest voxel {:?} dropped",
                        pts[f]
                    );
                }
            }
        }
        // The filter must drop something, or this test could not fail.
        assert!(dropped > 1000, "dropped {dropped}");
    }

    #[test]
    fn hull_2d_drops_inner_and_collinear_points() {
        let p = [(0, 0), (2, 0), (1, 0), (2, 2), (0, 2), (1, 1), (1, 2)];
        assert_eq!(hull_2d(&p), vec![0, 1, 3, 4]);
    }
}
