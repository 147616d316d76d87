//! Lattice points and object voxels inside a union of closed balls with free centres
//! (`|Q·q − c|² ≤ r2`, centre in 1/Q voxel, squared radius in 1/Q²): the error count and the
//! coverage check (G1) of a fitted level. The balls are handed over as row lists
//! ([`RowLists`], made on the host by [`row_lists`], rows cut into segments of [`SEG`] points);
//! [`union_count`] walks them segment by segment, point by point, as the threads of
//! `shaders/union_count.wgsl` do, with the same i32 arithmetic.
use crate::tree::lattice::{isqrt, FBall};
use crate::volume::Grid;

/// Voxel units per 1/Q step of a centre (`crate::tree::lattice::Q`; the kernel's `FQ`).
pub const FQ: i32 = 8;

/// Points per segment of a row (the kernel's `SEG`): one thread each.
pub const SEG: usize = 64;

/// The most (row, ball) entries [`row_lists`] makes (estimated first); beyond, the host counts.
pub const MAX_ENTRIES: usize = 1 << 23;
/// The most segments [`row_lists`] makes; beyond, the host counts (64 threads each: well within
/// one dispatch).
pub const MAX_SEGMENTS: usize = 1 << 24;

/// Ints per row in [`RowLists::rows`]: `y, z, first, count`.
pub const ROW_INTS: usize = 4;
/// Ints per entry in [`RowLists::list`]: `cx, rem, rx, a, b`.
pub const ENTRY_INTS: usize = 5;

/// The rows of the lattice that some ball reaches, each with the balls that reach it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RowLists {
    /// Per row: `y, z` and its entries `first..first + count` in `list`.
    pub rows: Vec<i32>,
    /// Per (row, ball), in increasing `a` along each row: the centre's x (1/Q voxel),
    /// `rem = r2 − dy² − dz²` (what is left of the squared radius in the row, ≥ 0), `rx ≥ √rem`
    /// (so that `|dx| ≤ rx` keeps `dx²` within i32) and the x range `a..=b` of the ball's
    /// points in the row.
    pub list: Vec<i32>,
    /// Segments of at most [`SEG`] points covering each row's extent: `row, x0, x1`.
    pub segs: Vec<i32>,
}

impl RowLists {
    /// Rows listed.
    pub fn len(&self) -> usize {
        self.rows.len() / ROW_INTS
    }
    /// Segments listed.
    pub fn segments(&self) -> usize {
        self.segs.len() / 3
    }
    /// No row (no ball reaches a lattice point).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// ⌈√n⌉ for 0 ≤ n.
fn ceil_sqrt(n: i64) -> i64 {
    let r = isqrt(n);
    r + (r * r < n) as i64
}

/// The row lists of `balls` (`[cx, cy, cz, r2]`, 1/Q units; axes from `d` on are 0) in a
/// `d`-dimensional lattice, or `None` (then count on the host) when a value would not fit the
/// kernel's i32 arithmetic (centres below 2^29 and squared radii below 2^30 in magnitude) or the
/// lists would be too large ([`MAX_ENTRIES`], [`MAX_SEGMENTS`]). Balls of negative `r2` hold no
/// point.
pub fn row_lists(d: usize, balls: &[[i64; 4]]) -> Option<RowLists> {
    const LIM: i64 = 1 << 30;
    let q = FQ as i64;
    if balls
        .iter()
        .any(|b| b[3] >= LIM || b[..3].iter().any(|&c| !(-LIM / 2 < c && c < LIM / 2)))
    {
        return None;
    }
    // The lists' size, estimated from each ball's box of rows before any is made.
    let rows_of = |b: &[i64; 4]| {
        let side = 2.0 * (b[3].max(0) as f64).sqrt() / q as f64 + 2.0;
        side.powi(d.saturating_sub(1) as i32)
    };
    let estimate: f64 = balls.iter().filter(|b| b[3] >= 0).map(rows_of).sum();
    if estimate > MAX_ENTRIES as f64 {
        return None;
    }
    // (row, ball) pairs with the ball's exact x range in the row: every row (y, z) that holds
    // lattice points of the ball, from the host count's own row stepping.
    let mut pairs: Vec<(i32, i32, u32, i32, i32)> = Vec::new();
    for (i, b) in balls.iter().enumerate() {
        let f = FBall {
            c: [b[0], b[1], b[2]],
            r2: b[3],
        };
        let Some((z0, z1)) = f.z_span(d) else {
            continue;
        };
        for z in z0..=z1 {
            f.plane_rows(d, z, 1, |y, a, e| {
                pairs.push((z as i32, y as i32, i as u32, a as i32, e as i32))
            });
        }
    }
    pairs.sort_unstable();
    let mut out = RowLists::default();
    let mut row_entries: Vec<[i32; ENTRY_INTS]> = Vec::new();
    for row in pairs.chunk_by(|a, b| (a.0, a.1) == (b.0, b.1)) {
        let (z, y) = (row[0].0 as i64, row[0].1 as i64);
        row_entries.clear();
        for &(_, _, i, a, e) in row {
            let b = balls[i as usize];
            let (dy, dz) = (q * y - b[1], q * z - b[2]);
            let rem = b[3] - dy * dy - dz * dz;
            row_entries.push([b[0] as i32, rem as i32, ceil_sqrt(rem) as i32, a, e]);
        }
        row_entries.sort_unstable_by_key(|e| (e[3], e[4]));
        // Segments over the merged ranges of the row's balls only (not the gaps between).
        let mut k = 0;
        while k < row_entries.len() {
            let (lo, mut hi) = (row_entries[k][3], row_entries[k][4]);
            k += 1;
            while k < row_entries.len() && row_entries[k][3] <= hi.saturating_add(1) {
                hi = hi.max(row_entries[k][4]);
                k += 1;
            }
            let mut x0 = lo;
            while x0 <= hi {
                let x1 = (x0 as i64 + SEG as i64 - 1).min(hi as i64) as i32;
                out.segs.extend([out.len() as i32, x0, x1]);
                x0 = x1.saturating_add(1);
                if x1 == i32::MAX {
                    break;
                }
            }
            if out.segments() > MAX_SEGMENTS {
                return None;
            }
        }
        out.rows.extend([
            y as i32,
            z as i32,
            (out.list.len() / ENTRY_INTS) as i32,
            row.len() as i32,
        ]);
        out.list.extend(row_entries.iter().flatten());
    }
    Some(out)
}

/// Segment `s`: `(lattice points, object voxels)` inside the union among its points (the
/// kernel's workgroup `s`, one thread per point). `object` is the grid's occupancy, x fastest;
/// points outside the grid count as lattice points and never as object voxels.
pub fn union_count_segment(object: &[u8], dims: [usize; 3], r: &RowLists, s: usize) -> (u32, u32) {
    let (row, x0, x1) = (r.segs[3 * s] as usize, r.segs[3 * s + 1], r.segs[3 * s + 2]);
    let (y, z) = (r.rows[ROW_INTS * row], r.rows[ROW_INTS * row + 1]);
    let (first, n) = (
        r.rows[ROW_INTS * row + 2] as usize,
        r.rows[ROW_INTS * row + 3] as usize,
    );
    let (mut lat, mut inobj) = (0u32, 0u32);
    for x in x0..=x1 {
        let mut inside = false;
        // Entries in increasing start: none after the first that starts past x holds it.
        for j in first..first + n {
            let e = &r.list[ENTRY_INTS * j..ENTRY_INTS * (j + 1)];
            if e[3] > x {
                break;
            }
            let dx = (FQ * x - e[0]).abs();
            if x <= e[4] && dx <= e[2] && dx * dx <= e[1] {
                inside = true;
                break;
            }
        }
        if !inside {
            continue;
        }
        lat += 1;
        let in_grid = x >= 0 && (x as usize) < dims[0];
        if in_grid && y >= 0 && (y as usize) < dims[1] && z >= 0 && (z as usize) < dims[2] {
            let v = x as usize + dims[0] * (y as usize + dims[1] * z as usize);
            inobj += (object[v] != 0) as u32;
        }
    }
    (lat, inobj)
}

/// `(lattice points, object voxels)` inside the union of the balls of `r` (every segment of
/// [`union_count_segment`], summed).
pub fn union_count(object: &Grid, r: &RowLists) -> (u64, u64) {
    let dims = crate::volume::dims3(object.dims());
    (0..r.segments())
        .map(|s| union_count_segment(object.data(), dims, r, s))
        .fold((0, 0), |a, b| (a.0 + b.0 as u64, a.1 + b.1 as u64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tree::lattice::{union_counts, FBall, Q};
    use crate::tree::objects::Objects;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_kernel_constant_is_the_lattice_step() {
        assert_eq!(FQ as i64, Q);
        let src = include_str!("../../shaders/union_count.wgsl");
        assert!(
            src.contains(&format!("const FQ: i32 = {FQ};")),
            "shaders/union_count.wgsl"
        );
        assert!(
            src.contains(&format!("const SEG: u32 = {SEG}u;")),
            "shaders/union_count.wgsl"
        );
    }

    /// Brute force over a box around every ball.
    fn brute(g: &Grid, balls: &[[i64; 4]]) -> (u64, u64) {
        let d = g.dims().len();
        let dims = crate::volume::dims3(g.dims());
        let q = Q;
        let mut pts = std::collections::HashSet::new();
        for b in balls.iter().filter(|b| b[3] >= 0) {
            let r = ceil_sqrt(b[3]) / q + 1;
            let c: Vec<i64> = (0..3).map(|a| b[a].div_euclid(q)).collect();
            let rng = |a: usize| if a < d { c[a] - r..=c[a] + r } else { 0..=0 };
            for z in rng(2) {
                for y in rng(1) {
                    for x in rng(0) {
                        let p = [x, y, z];
                        let e: i64 = (0..3).map(|a| (q * p[a] - b[a]).pow(2)).sum();
                        if e <= b[3] {
                            pts.insert(p);
                        }
                    }
                }
            }
        }
        let inobj = pts
            .iter()
            .filter(|p| (0..3).all(|a| p[a] >= 0 && (p[a] as usize) < dims[a]))
            .filter(|p| {
                g.data()[p[0] as usize + dims[0] * (p[1] as usize + dims[1] * p[2] as usize)] != 0
            })
            .count();
        (pts.len() as u64, inobj as u64)
    }

    #[test]
    fn counts_equal_brute_force_and_the_host_count() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(0x05ee_d0c0);
        let mut nonzero = 0;
        for case in 0..300 {
            let d = 1 + case % 3;
            let mut dims: Vec<usize> = (0..d).map(|_| rng.gen_range(1..14)).collect();
            if case % 10 == 0 && d == 1 {
                // Rows of many segments.
                dims[0] = rng.gen_range(1000..2600);
            }
            let n: usize = dims.iter().product();
            let data: Vec<u8> = (0..n).map(|_| rng.gen_bool(0.5) as u8).collect();
            let g = Grid::from_data(&dims, data).unwrap();
            let balls: Vec<[i64; 4]> = (0..rng.gen_range(0..6))
                .map(|_| {
                    let mut b = [0i64; 4];
                    for (a, v) in b.iter_mut().enumerate().take(d) {
                        *v = rng.gen_range(-3 * Q..(dims[a] as i64 + 3) * Q);
                    }
                    let r = if case % 10 == 0 && d == 1 {
                        1400 * Q
                    } else {
                        6 * Q
                    };
                    b[3] = rng.gen_range(-1..r.pow(2));
                    b
                })
                .collect();
            let r = row_lists(d, &balls).unwrap();
            let got = union_count(&g, &r);
            assert_eq!(
                got,
                brute(&g, &balls),
                "case {case}: dims {dims:?}, balls {balls:?}"
            );
            let obj = Objects::from_grid(&g);
            let fb: Vec<FBall> = balls
                .iter()
                .filter(|b| b[3] >= 0)
                .map(|b| FBall {
                    c: [b[0], b[1], b[2]],
                    r2: b[3],
                })
                .collect();
            assert_eq!(got, union_counts(&obj, &fb), "case {case}: host count");
            nonzero += (got.1 > 0 && got.0 > got.1) as usize;
        }
        assert!(
            nonzero > 50,
            "the cases hold excess and object voxels: {nonzero}"
        );
    }

    #[test]
    fn segments_skip_the_gaps_between_balls() {
        let far = [[-(1 << 29) + 8, 0, 0, 0], [(1 << 29) - 8, 0, 0, 0]];
        let r = row_lists(1, &far).unwrap();
        assert_eq!(r.segments(), 2);
        let g = Grid::from_data(&[17], vec![1; 17]).unwrap();
        assert_eq!(union_count(&g, &r), (2, 0));
        // Touching ranges merge into one segment.
        let r = row_lists(1, &[[0, 0, 0, 64], [16, 0, 0, 64]]).unwrap();
        assert_eq!(r.segments(), 1);
        assert_eq!(
            union_count(&g, &r),
            (5, 4),
            "x = -1..=3, of which 0..=3 in the grid"
        );
    }

    #[test]
    fn values_beyond_i32_are_left_to_the_host() {
        assert!(row_lists(3, &[[i64::MIN, 0, 0, 0]]).is_none());
        assert!(row_lists(3, &[[0, i64::MIN, 0, 0]]).is_none());
        assert!(
            row_lists(3, &[[0, 0, 0, 1 << 29]]).is_none(),
            "too many rows"
        );
        assert!(row_lists(3, &[[0, 0, 0, 1 << 30]]).is_none());
        assert!(row_lists(3, &[[1 << 29, 0, 0, 4]]).is_none());
        assert!(row_lists(3, &[[(1 << 29) - 1, 0, 0, 64]]).is_some());
    }
}
