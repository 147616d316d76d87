//! Exact lattice geometry of closed spheres in fixed point: centres in eighths of a voxel,
//! squared radii in 64ths, so every distance test between a sphere and a voxel centre is an
//! integer comparison. Counts the lattice points of a union over the whole lattice (also outside
//! the input grid), the error measure of every level.
use super::objects::Objects;
use rayon::prelude::*;

/// Fixed-point units per voxel of a centre coordinate.
pub const Q: i64 = 8;

/// A closed sphere `|Q·q − c|² ≤ r2` over lattice points `q`; `c` in 1/Q voxel, `r2` in 1/Q².
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FBall {
    /// Centre, 1/Q voxel units (axes beyond the dimension are 0).
    pub c: [i64; 3],
    /// Squared radius, 1/Q² units.
    pub r2: i64,
}

/// ⌊√n⌋ for n ≥ 0.
pub fn isqrt(n: i64) -> i64 {
    if n <= 0 {
        return 0;
    }
    let mut a = (n as f64).sqrt() as i64;
    while a * a > n {
        a -= 1;
    }
    while (a + 1) * (a + 1) <= n {
        a += 1;
    }
    a
}

fn div_floor(a: i64, b: i64) -> i64 {
    a.div_euclid(b)
}

fn div_ceil(a: i64, b: i64) -> i64 {
    -(-a).div_euclid(b)
}

/// Squared distance, 1/Q² units, between voxel centre `v` and fixed-point centre `c`.
pub fn dist2(v: [i64; 3], c: [i64; 3]) -> i64 {
    (0..3).map(|a| (Q * v[a] - c[a]).pow(2)).sum()
}

impl FBall {
    /// Lattice coordinates `t` along an axis with `(Q·t − c)² ≤ rem`.
    fn span(c: i64, rem: i64) -> Option<(i64, i64)> {
        if rem < 0 {
            return None;
        }
        let s = isqrt(rem);
        let (a, b) = (div_ceil(c - s, Q), div_floor(c + s, Q));
        (a <= b).then_some((a, b))
    }

    /// z range of the ball (0..=0 in fewer than three dimensions).
    pub fn z_span(&self, d: usize) -> Option<(i64, i64)> {
        if d < 3 {
            return (self.r2 >= self.c[2] * self.c[2]).then_some((0, 0));
        }
        Self::span(self.c[2], self.r2)
    }

    /// y range in plane z.
    pub fn y_span(&self, d: usize, z: i64) -> Option<(i64, i64)> {
        let rem = self.r2 - (Q * z - self.c[2]).pow(2);
        if d < 2 {
            return (rem >= self.c[1] * self.c[1]).then_some((0, 0));
        }
        Self::span(self.c[1], rem)
    }

    /// x range of row (y, z), by a square root (the tests' reference for [`plane_rows`](Self::plane_rows)).
    #[cfg(test)]
    pub fn x_span(&self, y: i64, z: i64) -> Option<(i64, i64)> {
        let rem = self.r2 - (Q * y - self.c[1]).pow(2) - (Q * z - self.c[2]).pow(2);
        Self::span(self.c[0], rem)
    }

    /// Calls `f(y, x0, x1)` for every row of plane `z` (y a multiple of `ys`) that holds
    /// lattice points of the ball, in increasing y: each row's ends stepped from the previous
    /// row's by exact integer tests (no square root per row).
    pub fn plane_rows(&self, d: usize, z: i64, ys: i64, mut f: impl FnMut(i64, i64, i64)) {
        let Some((y0, y1)) = self.y_span(d, z) else {
            return;
        };
        let cx = self.c[0];
        let rz = self.r2 - (Q * z - self.c[2]).pow(2);
        let (mut a, mut b) = (cx.div_euclid(Q), cx.div_euclid(Q));
        for y in (y0 + (-y0).rem_euclid(ys)..=y1).step_by(ys as usize) {
            let rem = rz - (Q * y - self.c[1]).pow(2);
            if rem < 0 {
                continue;
            }
            // Upper end: the last t with Q·t ≤ cx + √rem; lower: the first with Q·t ≥ cx − √rem.
            let up = |t: i64| Q * t - cx <= 0 || (Q * t - cx).pow(2) <= rem;
            let down = |t: i64| Q * t - cx >= 0 || (Q * t - cx).pow(2) <= rem;
            if up(b) {
                while up(b + 1) {
                    b += 1;
                }
            } else {
                while !up(b) {
                    b -= 1;
                }
            }
            if down(a) {
                while down(a - 1) {
                    a -= 1;
                }
            } else {
                while !down(a) {
                    a += 1;
                }
            }
            if a <= b {
                f(y, a, b);
            }
        }
    }

    /// Lattice points inside the ball that are not object voxels.
    pub fn excess(&self, obj: &Objects) -> u64 {
        self.excess_sampled(obj, 1)
    }

    /// The excess counted on every `st`-th row along y and z (times `st²`): an estimate for
    /// choosing centres (exact for `st = 1`).
    pub fn excess_sampled(&self, obj: &Objects, st: i64) -> u64 {
        self.excess_below(obj, st, u64::MAX).expect("no bound")
    }

    /// [`excess_sampled`](Self::excess_sampled), or `None` as soon as it exceeds `cap` (the
    /// count only grows row by row, so a centre worse than the best so far stops early).
    pub fn excess_below(&self, obj: &Objects, st: i64, cap: u64) -> Option<u64> {
        let mut n = 0u64;
        let Some((z0, z1)) = self.z_span(obj.d) else {
            return Some(0);
        };
        let (zs, ys, w) = strides(obj.d, st);
        let cap = cap / w;
        for z in (z0 + (-z0).rem_euclid(zs)..=z1).step_by(zs as usize) {
            match obj.plane(z) {
                Some(p) => self.plane_rows(obj.d, z, ys, |y, a, b| {
                    n += (b - a + 1) as u64 - p.count(y, a, b);
                }),
                None => self.plane_rows(obj.d, z, ys, |_, a, b| n += (b - a + 1) as u64),
            }
            if n > cap {
                return None;
            }
        }
        Some(n * w)
    }
}

/// `(lattice points, object voxels)` inside the union of `balls`, over the whole lattice.
pub fn union_counts(obj: &Objects, balls: &[FBall]) -> (u64, u64) {
    union_counts_sampled(obj, balls, 1)
}

/// The plane and row steps of a count on every `st`-th row (z in 3-D, y in 2-D and 3-D), and
/// each sampled row's weight: one rule for [`FBall::excess_sampled`] and the union counts.
fn strides(d: usize, st: i64) -> (i64, i64, u64) {
    let zs = if d == 3 { st } else { 1 };
    let ys = if d >= 2 { st } else { 1 };
    (zs, ys, (zs * ys) as u64)
}

/// [`union_counts`] on every `st`-th row along y and z (times `st²`, as
/// [`FBall::excess_sampled`]): an estimate for choosing between unions (exact for `st = 1`).
pub fn union_counts_sampled(obj: &Objects, balls: &[FBall], st: i64) -> (u64, u64) {
    let (zs, ys, w) = strides(obj.d, st);
    let spans: Vec<Option<(i64, i64)>> = balls.iter().map(|b| b.z_span(obj.d)).collect();
    let Some(zmin) = spans.iter().flatten().map(|s| s.0).min() else {
        return (0, 0);
    };
    let zmax = spans.iter().flatten().map(|s| s.1).max().expect("nonempty");
    let planes = (zmax - zmin + 1) as usize;
    // Balls by plane, as one list with an offset per plane.
    let mut at = vec![0usize; planes + 1];
    for &(a, b) in spans.iter().flatten() {
        for z in a..=b {
            at[(z - zmin) as usize + 1] += 1;
        }
    }
    for p in 0..planes {
        at[p + 1] += at[p];
    }
    let total = at[planes];
    let mut fill = at.clone();
    let mut by_plane = vec![0u32; total];
    for (i, s) in spans.iter().enumerate() {
        if let Some((a, b)) = *s {
            for z in a..=b {
                let p = (z - zmin) as usize;
                by_plane[fill[p]] = i as u32;
                fill[p] += 1;
            }
        }
    }
    let first = (-zmin).rem_euclid(zs) as usize;
    let (lat, inobj) = (first..planes)
        .into_par_iter()
        .step_by(zs as usize)
        .map_init(Scratch::default, |sc, p| {
            let z = zmin + p as i64;
            sc.count(obj, balls, &by_plane[at[p]..at[p + 1]], z, ys)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    (lat * w, inobj * w)
}

/// [`union_counts`] of two balls (every split scores its pair of halves): the rows of both
/// walked side by side, plane by plane, without sorting.
/// On every `st`-th row, as [`union_counts_sampled`] (exact for `st = 1`).
pub fn pair_counts_sampled(obj: &Objects, a: FBall, b: FBall, st: i64) -> (u64, u64) {
    let (zs, ys, w) = strides(obj.d, st);
    let (sa, sb) = (a.z_span(obj.d), b.z_span(obj.d));
    let (z0, z1) = match (sa, sb) {
        (None, None) => return (0, 0),
        (Some(s), None) | (None, Some(s)) => s,
        (Some(s), Some(t)) => (s.0.min(t.0), s.1.max(t.1)),
    };
    let plane = |rows: &mut Vec<(i64, i64, i64)>, z: i64| {
        rows.clear();
        a.plane_rows(obj.d, z, ys, |y, x0, x1| rows.push((y, x0, x1)));
        let (mut lat, mut inobj) = (0u64, 0u64);
        let words = obj.plane(z);
        let mut add = |y: i64, x0: i64, x1: i64| {
            lat += (x1 - x0 + 1) as u64;
            inobj += words.as_ref().map_or(0, |p| p.count(y, x0, x1));
        };
        let mut k = 0;
        b.plane_rows(obj.d, z, ys, |y, x0, x1| {
            while k < rows.len() && rows[k].0 < y {
                add(rows[k].0, rows[k].1, rows[k].2);
                k += 1;
            }
            if k < rows.len() && rows[k].0 == y {
                let (_, u0, u1) = rows[k];
                k += 1;
                // Overlapping or touching: one interval; apart: two.
                if x0 <= u1 + 1 && u0 <= x1 + 1 {
                    add(y, x0.min(u0), x1.max(u1));
                } else {
                    add(y, x0, x1);
                    add(y, u0, u1);
                }
            } else {
                add(y, x0, x1);
            }
        });
        for &(y, x0, x1) in &rows[k..] {
            add(y, x0, x1);
        }
        (lat, inobj)
    };
    let sum = |x: (u64, u64), y: (u64, u64)| (x.0 + y.0, x.1 + y.1);
    let z0 = z0 + (-z0).rem_euclid(zs);
    // Big pairs plane by plane on the threads; small ones (most) on this one.
    if z0 > z1 {
        return (0, 0);
    }
    let (lat, inobj) = if z1 - z0 >= 32 * zs {
        (0..=(z1 - z0) / zs)
            .into_par_iter()
            .map_init(Vec::new, |rows, i| plane(rows, z0 + i * zs))
            .reduce(|| (0, 0), sum)
    } else {
        let mut rows = Vec::new();
        (z0..=z1)
            .step_by(zs as usize)
            .map(|z| plane(&mut rows, z))
            .fold((0, 0), sum)
    };
    (lat * w, inobj * w)
}

/// Scratch of [`union_counts`] for one plane, kept from plane to plane.
#[derive(Default)]
struct Scratch {
    iv: Vec<(i64, i64, i64)>,
    start: Vec<usize>,
    put: Vec<usize>,
    sorted: Vec<(i64, i64, i64)>,
}

impl Scratch {
    /// `(lattice points, object voxels)` of plane `z` inside the union of the balls `ids`.
    fn count(
        &mut self,
        obj: &Objects,
        balls: &[FBall],
        ids: &[u32],
        z: i64,
        ys: i64,
    ) -> (u64, u64) {
        let iv = &mut self.iv;
        iv.clear();
        for &i in ids {
            balls[i as usize].plane_rows(obj.d, z, ys, |y, x0, x1| iv.push((y, x0, x1)));
        }
        // By row (a counting sort: the rows are few and known), then by start in each row.
        let Some(ylo) = iv.iter().map(|t| t.0).min() else {
            return (0, 0);
        };
        let yhi = iv.iter().map(|t| t.0).max().expect("nonempty");
        let start = &mut self.start;
        start.clear();
        start.resize((yhi - ylo + 2) as usize, 0);
        for t in iv.iter() {
            start[(t.0 - ylo + 1) as usize] += 1;
        }
        for r in 1..start.len() {
            start[r] += start[r - 1];
        }
        let put = &mut self.put;
        put.clear();
        put.extend_from_slice(start);
        let sorted = &mut self.sorted;
        sorted.clear();
        sorted.resize(iv.len(), (0, 0, 0));
        for &t in iv.iter() {
            let r = (t.0 - ylo) as usize;
            sorted[put[r]] = t;
            put[r] += 1;
        }
        for r in 0..start.len() - 1 {
            if start[r + 1] - start[r] > 1 {
                sorted[start[r]..start[r + 1]].sort_unstable_by_key(|t| t.1);
            }
        }
        let iv = &*sorted;
        let words = obj.plane(z);
        let (mut lat, mut inobj) = (0u64, 0u64);
        let mut k = 0;
        while k < iv.len() {
            let y = iv[k].0;
            let (mut a, mut b) = (iv[k].1, iv[k].2);
            k += 1;
            loop {
                if k < iv.len() && iv[k].0 == y && iv[k].1 <= b + 1 {
                    b = b.max(iv[k].2);
                    k += 1;
                    continue;
                }
                lat += (b - a + 1) as u64;
                inobj += words.as_ref().map_or(0, |p| p.count(y, a, b));
                if k < iv.len() && iv[k].0 == y {
                    a = iv[k].1;
                    b = iv[k].2;
                    k += 1;
                    continue;
                }
                break;
            }
        }
        (lat, inobj)
    }
}

/// The smallest f64 radius whose square is at least `r2 / Q²`, exactly (so every lattice point
/// the integer ball holds passes a consumer's `|q − c|² ≤ r²` in doubles, see [`covering_sqrt`]).
pub fn radius_of(r2: i64) -> f64 {
    covering_sqrt(r2.max(0) as f64 / (Q * Q) as f64)
}

/// True when the exact square of `r` is at least `t` (r ≥ 0, t ≥ 0, both doubles): `r·r` is
/// `p + e` exactly with `p` the rounded product and `e` its error (one fused multiply-add),
/// and `p − t` is exact where the two are within a factor of 2 (Sterbenz).
pub fn square_at_least(r: f64, t: f64) -> bool {
    let p = r * r;
    if p > 2.0 * t || p < 0.5 * t {
        return p >= t;
    }
    let e = r.mul_add(r, -p);
    (p - t) + e >= 0.0
}

/// The smallest double whose exact square is at least `t` (a double ≥ 0): `√t` rounded to
/// nearest can fall below the true root (√3 does), and a voxel exactly on the sphere, at squared
/// distance `t` (exact in doubles for centres on the 1/Q lattice), would then test outside.
pub fn covering_sqrt(t: f64) -> f64 {
    let mut r = t.max(0.0).sqrt();
    while !square_at_least(r, t) {
        r = f64::from_bits(r.to_bits() + 1);
    }
    r
}

/// The fixed-point ball of a real closed sphere (centre on the 1/Q lattice), with the
/// verifier's tolerance: every lattice point within `R·(1 + TOL) + TOL` is inside.
pub fn from_real(center: &[f64], radius: f64) -> FBall {
    let mut c = [0i64; 3];
    for (a, &v) in center.iter().enumerate() {
        c[a] = (v * Q as f64).round() as i64;
    }
    let rt = radius * (1.0 + crate::verify::TOL) + crate::verify::TOL;
    FBall {
        c,
        r2: (rt * rt * (Q * Q) as f64).floor() as i64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Grid;

    fn brute(obj: &Grid, balls: &[FBall], d: usize) -> (u64, u64) {
        brute_sampled(obj, balls, d, 1)
    }

    /// Lattice points and object voxels in the union on the rows (y, z) that are multiples of
    /// `st` (y and z in 3-D, y in 2-D), each row standing for `st²` (or `st`).
    fn brute_sampled(obj: &Grid, balls: &[FBall], d: usize, st: i64) -> (u64, u64) {
        let (mut lat, mut ino) = (0, 0);
        let r = 40i64;
        let zr = if d == 3 { -r..=r } else { 0..=0 };
        for z in zr.filter(|z| d < 3 || z.rem_euclid(st) == 0) {
            for y in
                (if d >= 2 { -r..=r } else { 0..=0 }).filter(|y| d < 2 || y.rem_euclid(st) == 0)
            {
                for x in -r..=r {
                    let v = [x, y, z];
                    if balls.iter().any(|b| dist2(v, b.c) <= b.r2) {
                        lat += 1;
                        let dd = obj.dims3();
                        if x >= 0
                            && y >= 0
                            && z >= 0
                            && (x as usize) < dd[0]
                            && (y as usize) < dd[1]
                            && (z as usize) < dd[2]
                        {
                            ino += obj.get(obj.index([x as usize, y as usize, z as usize])) as u64;
                        }
                    }
                }
            }
        }
        let w = [1, 1, st as u64, (st * st) as u64][d];
        (lat * w, ino * w)
    }

    /// The sampled excess with each row's ends from `x_span` (a square root per row).
    fn excess_by_spans(b: &FBall, obj: &Objects, st: i64) -> u64 {
        let mut n = 0;
        let Some((z0, z1)) = b.z_span(obj.d) else {
            return 0;
        };
        let (zs, ys) = (
            if obj.d == 3 { st } else { 1 },
            if obj.d >= 2 { st } else { 1 },
        );
        for z in (z0 + (-z0).rem_euclid(zs)..=z1).step_by(zs as usize) {
            let Some((y0, y1)) = b.y_span(obj.d, z) else {
                continue;
            };
            for y in (y0 + (-y0).rem_euclid(ys)..=y1).step_by(ys as usize) {
                if let Some((x0, x1)) = b.x_span(y, z) {
                    n += (x1 - x0 + 1) as u64 - obj.count_in_row(y, z, x0, x1);
                }
            }
        }
        n * [1, 1, st as u64, (st * st) as u64][obj.d]
    }

    #[test]
    fn stepped_row_ends_equal_square_roots() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for d in [1usize, 2, 3] {
            for _ in 0..200 {
                let dims: Vec<usize> = (0..d).map(|_| rng.gen_range(1..70)).collect();
                let n: usize = dims.iter().product();
                let data: Vec<u8> = (0..n).map(|_| rng.gen_bool(0.6) as u8).collect();
                let obj = Objects::from_grid(&Grid::from_data(&dims, data).unwrap());
                let mut c = [0i64; 3];
                for a in c.iter_mut().take(d) {
                    *a = rng.gen_range(-100..700);
                }
                // Tiny balls (no lattice point in some rows) up to balls past the grid.
                let r2 = if rng.gen_bool(0.3) {
                    rng.gen_range(0..200)
                } else {
                    rng.gen_range(0..400_000)
                };
                let b = FBall { c, r2 };
                for st in 1..5 {
                    assert_eq!(
                        b.excess_sampled(&obj, st),
                        excess_by_spans(&b, &obj, st),
                        "{b:?} st {st}"
                    );
                }
            }
        }
    }

    #[test]
    fn union_counts_equal_brute_force() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for d in [1usize, 2, 3] {
            for _ in 0..120 {
                let dims: Vec<usize> = (0..d).map(|_| rng.gen_range(1..12)).collect();
                let n: usize = dims.iter().product();
                let data: Vec<u8> = (0..n).map(|_| rng.gen_bool(0.5) as u8).collect();
                let g = Grid::from_data(&dims, data).unwrap();
                let obj = Objects::from_grid(&g);
                let balls: Vec<FBall> = (0..rng.gen_range(1..6))
                    .map(|_| {
                        let mut c = [0i64; 3];
                        for a in c.iter_mut().take(d) {
                            *a = rng.gen_range(-40..140);
                        }
                        FBall {
                            c,
                            r2: rng.gen_range(0..6000),
                        }
                    })
                    .collect();
                assert_eq!(union_counts(&obj, &balls), brute(&g, &balls, d));
                for st in 1..4 {
                    let want = brute_sampled(&g, &balls, d, st);
                    assert_eq!(union_counts_sampled(&obj, &balls, st), want, "st {st}");
                    if balls.len() >= 2 {
                        let pair = [balls[0], balls[1]];
                        let want = brute_sampled(&g, &pair, d, st);
                        let got = pair_counts_sampled(&obj, pair[0], pair[1], st);
                        assert_eq!(got, want, "pair, st {st}");
                    }
                }
                let one = balls[0];
                let (l, o) = brute(&g, &[one], d);
                assert_eq!(one.excess(&obj), l - o);
            }
        }
        // A pair over 32·st planes tall takes the parallel branch.
        let data: Vec<u8> = (0..16 * 16 * 16).map(|_| rng.gen_bool(0.5) as u8).collect();
        let g = Grid::from_data(&[16, 16, 16], data).unwrap();
        let obj = Objects::from_grid(&g);
        let (a, b) = (
            FBall {
                c: [32, 40, 24],
                r2: 34 * 34 * 64,
            },
            FBall {
                c: [48, 8, 56],
                r2: 33 * 33 * 64 + 5,
            },
        );
        for st in 1..4 {
            let want = brute_sampled(&g, &[a, b], 3, st);
            assert_eq!(
                pair_counts_sampled(&obj, a, b, st),
                want,
                "tall pair, st {st}"
            );
            assert_eq!(
                union_counts_sampled(&obj, &[a, b], st),
                want,
                "tall, st {st}"
            );
        }
        assert_eq!(
            union_counts(
                &Objects::from_grid(&Grid::new(&[3, 3, 3]).unwrap()),
                &[FBall {
                    c: [0, 0, 0],
                    r2: 64
                }]
            ),
            (7, 0)
        );
    }

    /// Exact square of a double as a rational: `r = m·2^k`, so `r² ≥ t` is checked in u128.
    fn exact_at_least(r: f64, t: f64) -> bool {
        // Far apart, the rounded product decides; close, the exponents are close and the
        // shifts below stay under 64 bits.
        let p = r * r;
        if t == 0.0 || p > 2.0 * t {
            return true;
        }
        if p < 0.5 * t {
            return false;
        }
        let (mr, kr) = parts(r);
        let (mt, kt) = parts(t);
        // r² = mr²·2^(2kr), t = mt·2^kt.
        let (a, ka) = (mr * mr, 2 * kr);
        let k = ka.min(kt);
        assert!(ka - k < 64 && kt - k < 64, "exponents {ka} {kt}");
        (a << (ka - k)) >= (mt << (kt - k))
    }

    fn parts(x: f64) -> (u128, i32) {
        let bits = x.to_bits();
        let exp = ((bits >> 52) & 0x7ff) as i32;
        let frac = (bits & ((1 << 52) - 1)) as u128;
        if exp == 0 {
            (frac, -1074)
        } else {
            (frac | (1 << 52), exp - 1075)
        }
    }

    #[test]
    fn radius_holds_the_integer_ball_exactly() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        use rand::{Rng, SeedableRng};
        let mut r2s: Vec<i64> = vec![0, 1, 2, 3, 63, 64, 65, 192, 1000, 123457, 1 << 40];
        r2s.extend((0..20000).map(|_| rng.gen_range(1..1_000_000)));
        let mut bumped = 0;
        for r2 in r2s {
            let t = r2 as f64 / 64.0;
            let r = radius_of(r2);
            assert!(exact_at_least(r, t), "r2 {r2}: {r}² < {t}");
            // The least such double: its predecessor falls short.
            if r > 0.0 {
                assert!(
                    !exact_at_least(f64::from_bits(r.to_bits() - 1), t),
                    "r2 {r2}"
                );
            }
            bumped += (r != t.sqrt()) as u32;
            let n = r2 as f64;
            let s = covering_sqrt(n);
            assert!(exact_at_least(s, n), "r2 {r2}");
            if s > 0.0 {
                assert!(
                    !exact_at_least(f64::from_bits(s.to_bits() - 1), n),
                    "r2 {r2}"
                );
            }
        }
        // √ rounded to nearest falls short for some of them (√3 among them): the test can fail.
        assert!(bumped > 0);
        assert!(covering_sqrt(3.0) > 3f64.sqrt());
    }
}
