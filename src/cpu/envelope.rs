//! The 1-D lower envelope of parabolas shared by every separable pass (EDT, power labeling,
//! reverse EDT, error resampling). `shaders/envelope.wgsl` (prepended to the line kernels with `shaders/params.wgsl`) holds the same routine, line for line.
//!
//! Along one line, site `j` (0 ≤ j < n_in, value `g[j]`, [`INF`] = no site) sits at position
//! `P_j = ps·j + po`; query `k` (0 ≤ k < n_out) sits at `X_k = qs·k`. The envelope gives
//! `min_j (X_k − P_j)² + g[j]` and, among minimal sites, the one with the LARGER `j` (DGtal's
//! tie rule). The stack lives in the output line itself, packed as `s | t << 16` (both < 2¹⁶):
//! entry q is only read at queries k ≥ q, and k = q is read before it is overwritten.
use crate::medial::Scale;

/// No site / infinite distance.
pub const INF: i32 = i32::MAX;
/// No label.
pub const NONE: u32 = u32::MAX;

/// `ceil(a / b)` for `b > 0`, with truncating division as in WGSL.
#[inline]
pub fn ceil_div(a: i32, b: i32) -> i32 {
    if a >= 0 {
        (a + b - 1) / b
    } else {
        -((-a) / b)
    }
}

/// Power of query `k` for site `j` with value `g`.
#[inline]
pub fn power(sc: Scale, k: i32, j: i32, g: i32) -> i32 {
    let d = sc.qs * k - (sc.ps * j + sc.po);
    d * d + g
}

/// First query index from which site `u` beats or ties site `i < u`.
#[inline]
pub fn separator(sc: Scale, i: i32, gi: i32, u: i32, gu: i32) -> i32 {
    let pi = sc.ps * i + sc.po;
    let pu = sc.ps * u + sc.po;
    let num = pu * pu - pi * pi + gu - gi;
    let den = 2 * sc.qs * (pu - pi);
    ceil_div(num, den)
}

/// Phase 1 of the envelope: builds, in `stack`, the sites that own a part of the `n_out`
/// queries, from left to right, packed `s | t << 16` (site `s` owns the queries from `t` up to
/// the next entry's `t`, the last one up to `n_out − 1`; the first entry has `t = 0`). Returns
/// the number of entries (at most the number of sites, so `stack` may hold `min(n_in, n_out)`
/// entries or more). `shaders/envelope.wgsl::envelope_stack` is the same loop.
#[inline]
pub fn envelope_stack(
    sc: Scale,
    n_in: usize,
    n_out: usize,
    g: &impl Fn(usize) -> i32,
    stack: &mut [i32],
) -> usize {
    let mut nq: usize = 0;
    // The top entry: site, start, value (valid when nq > 0), re-read only after a pop.
    let (mut ts, mut tt, mut tg) = (0i32, 0i32, 0i32);
    for j in 0..n_in {
        let gj = g(j);
        if gj == INF {
            continue;
        }
        let ju = j as i32;
        while nq > 0 {
            if power(sc, tt, ju, gj) <= power(sc, tt, ts, tg) {
                nq -= 1;
                if nq > 0 {
                    let e = stack[nq - 1];
                    (ts, tt) = (e & 0xFFFF, e >> 16);
                    tg = g(ts as usize);
                }
            } else {
                break;
            }
        }
        if nq == 0 {
            stack[0] = ju;
            nq = 1;
            (ts, tt, tg) = (ju, 0, gj);
        } else {
            let w = separator(sc, ts, tg, ju, gj);
            if (w as usize) < n_out {
                stack[nq] = ju | (w << 16);
                nq += 1;
                (ts, tt, tg) = (ju, w, gj);
            }
        }
    }
    nq
}

/// Lower envelope along one line. `g(j)` gives site values, `out_v` receives the envelope
/// value at each query and doubles as the stack; `emit(k, j)` is told the winning site of each
/// query (`j = -1` when the line has no site) after `out_v[k]` is written.
pub fn envelope_line(
    sc: Scale,
    n_in: usize,
    g: impl Fn(usize) -> i32,
    out_v: &mut [i32],
    mut emit: impl FnMut(usize, i32),
) {
    let n_out = out_v.len();
    // Phase 1: the stack of sites that own a part of the line, from left to right.
    let nq = envelope_stack(sc, n_in, n_out, &g, out_v);
    // Phase 2: from right to left, each query takes the site whose region holds it.
    if nq == 0 {
        for k in 0..n_out {
            out_v[k] = INF;
            emit(k, -1);
        }
        return;
    }
    // The current entry is re-read only when q moves (entry q − 1 < k is still intact).
    let mut q = nq - 1;
    let e = out_v[q];
    let (mut s, mut t) = (e & 0xFFFF, e >> 16);
    let mut gs = g(s as usize);
    for k in (0..n_out).rev() {
        out_v[k] = power(sc, k as i32, s, gs);
        emit(k, s);
        if k as i32 == t && q > 0 {
            q -= 1;
            let e = out_v[q];
            (s, t) = (e & 0xFFFF, e >> 16);
            gs = g(s as usize);
        }
    }
}

/// [`envelope_line`] at [`Scale::UNIT`] with the sites in a slice (`g.len()` sites): the same
/// two phases, the same stack (packed `s | t << 16` in `out_v`), the same integer arithmetic
/// and comparisons, so the same values and winners bit for bit; only specialised so that the
/// compiler sees plain loads instead of calls through a closure (the passes along one line of
/// `edt_pass`, `power_pass`).
#[inline]
pub fn envelope_unit(g: &[i32], out_v: &mut [i32], mut emit: impl FnMut(usize, i32)) {
    let n_out = out_v.len();
    let stack = &mut *out_v;
    let mut nq: usize = 0;
    let (mut ts, mut tt, mut tg) = (0i32, 0i32, 0i32);
    // Phase 1 (`envelope_stack` at unit scale).
    for (j, &gj) in g.iter().enumerate() {
        if gj == INF {
            continue;
        }
        let ju = j as i32;
        while nq > 0 {
            let (dj, ds) = (tt - ju, tt - ts);
            if dj * dj + gj <= ds * ds + tg {
                nq -= 1;
                if nq > 0 {
                    let e = stack[nq - 1];
                    (ts, tt) = (e & 0xFFFF, e >> 16);
                    tg = g[ts as usize];
                }
            } else {
                break;
            }
        }
        if nq == 0 {
            stack[0] = ju;
            nq = 1;
            (ts, tt, tg) = (ju, 0, gj);
        } else {
            let w = ceil_div(ju * ju - ts * ts + gj - tg, 2 * (ju - ts));
            if (w as usize) < n_out {
                stack[nq] = ju | (w << 16);
                nq += 1;
                (ts, tt, tg) = (ju, w, gj);
            }
        }
    }
    // Phase 2, as in `envelope_line`.
    if nq == 0 {
        for k in 0..n_out {
            out_v[k] = INF;
            emit(k, -1);
        }
        return;
    }
    let mut q = nq - 1;
    let e = out_v[q];
    let (mut s, mut t) = (e & 0xFFFF, e >> 16);
    let mut gs = g[s as usize];
    for k in (0..n_out).rev() {
        let d = k as i32 - s;
        out_v[k] = d * d + gs;
        emit(k, s);
        if k as i32 == t && q > 0 {
            q -= 1;
            let e = out_v[q];
            (s, t) = (e & 0xFFFF, e >> 16);
            gs = g[s as usize];
        }
    }
}

/// The queries `k` of `[a, b]` (`a ≤ b`) with `power(sc, k, s, gs) < 0`, as `(lo, hi)` with
/// `lo > hi` when there is none. The power is a convex parabola in `k`, so these form one
/// interval around the integer minimum; a float estimate of its ends is corrected with exact
/// integer tests (so the result does not depend on the float rounding).
/// `shaders/envelope.wgsl::inside_interval` is the same code.
#[inline]
pub fn inside_interval(sc: Scale, a: i32, b: i32, s: i32, gs: i32) -> (i32, i32) {
    if gs >= 0 {
        return (1, 0);
    }
    let p = sc.ps * s + sc.po;
    // Integer minimum of (qs·k − p)² over [a, b].
    let mut km = (p / sc.qs).clamp(a, b);
    if km < b && power(sc, km + 1, s, gs) < power(sc, km, s, gs) {
        km += 1;
    }
    if power(sc, km, s, gs) >= 0 {
        return (1, 0);
    }
    let r = ((-gs) as f32).sqrt();
    let mut hi = (((p as f32) + r) / sc.qs as f32).floor() as i32;
    hi = hi.clamp(km, b);
    while hi < b && power(sc, hi + 1, s, gs) < 0 {
        hi += 1;
    }
    while power(sc, hi, s, gs) >= 0 {
        hi -= 1;
    }
    let mut lo = (((p as f32) - r) / sc.qs as f32).ceil() as i32;
    lo = lo.clamp(a, km);
    while lo > a && power(sc, lo - 1, s, gs) < 0 {
        lo -= 1;
    }
    while power(sc, lo, s, gs) >= 0 {
        lo += 1;
    }
    (lo, hi)
}

/// One line of a separable pass over a 3-D (padded) grid: start offset and stride.
#[derive(Clone, Copy, Debug)]
pub struct Line {
    /// Linear index of the line's first voxel.
    pub base: usize,
    /// Distance between consecutive voxels of the line, in linear indices.
    pub stride: usize,
}

/// Number of lines along `axis` in a grid of extents `d`.
pub fn line_count(d: [usize; 3], axis: usize) -> usize {
    d.iter()
        .enumerate()
        .filter(|&(a, _)| a != axis)
        .map(|(_, &n)| n)
        .product()
}

/// Line number `l` along `axis` in a grid of extents `d` (lines numbered over the other axes,
/// lower axis fastest), as `line_of` in `shaders/params.wgsl`.
pub fn line_of(d: [usize; 3], axis: usize, l: usize) -> Line {
    match axis {
        0 => Line {
            base: l * d[0],
            stride: 1,
        },
        1 => {
            let x = l % d[0];
            let z = l / d[0];
            Line {
                base: x + d[0] * d[1] * z,
                stride: d[0],
            }
        }
        _ => Line {
            base: l,
            stride: d[0] * d[1],
        },
    }
}

/// Lines per tile in the CPU twins' passes along y and z: the lines of a tile are adjacent in
/// x, so each row of the tile is `TILE` contiguous elements (one 64-byte cache line of `i32`).
pub const TILE: usize = 16;

/// Number of tiles along `axis` (1 or 2): runs of up to [`TILE`] lines with consecutive x.
pub fn tile_count(d: [usize; 3], axis: usize) -> usize {
    d[0].div_ceil(TILE) * (line_count(d, axis) / d[0].max(1))
}

/// Tile `t` along `axis` (1 or 2): its first line (the others follow at `base + 1, base + 2,
/// ...`, same stride) and its width (≤ [`TILE`]). The lines of all tiles are exactly the lines
/// of [`line_of`], each once.
pub fn tile_of(d: [usize; 3], axis: usize, t: usize) -> (Line, usize) {
    let per_row = d[0].div_ceil(TILE);
    let (xt, r) = (t % per_row, t / per_row);
    let x0 = xt * TILE;
    (line_of(d, axis, r * d[0] + x0), (d[0] - x0).min(TILE))
}

/// Copies the `w` lines of a tile (first line `line`, `n` elements each) from `src` into
/// `dst`, line after line (`dst[i·n + j]` = element `j` of line `i`), reading each row of the
/// tile contiguously.
#[inline]
pub fn load_tile<T: Copy>(src: &[T], line: Line, w: usize, n: usize, dst: &mut [T]) {
    for j in 0..n {
        let row = &src[line.base + j * line.stride..][..w];
        for (i, &v) in row.iter().enumerate() {
            dst[i * n + j] = v;
        }
    }
}

/// The inverse of [`load_tile`]: writes `src` (line after line) back to the tile's elements.
///
/// # Safety
/// The tile's elements are in bounds of `dst` and no other thread writes them concurrently.
#[inline]
pub(crate) unsafe fn store_tile<T: Copy>(
    src: &[T],
    line: Line,
    w: usize,
    n: usize,
    dst: SharedMut<T>,
) {
    for k in 0..n {
        let o = line.base + k * line.stride;
        for i in 0..w {
            dst.write(o + i, src[i * n + k]);
        }
    }
}

/// A raw pointer that may be shared across threads; every user writes disjoint elements.
#[derive(Clone, Copy)]
pub(crate) struct SharedMut<T>(pub *mut T);
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

impl<T: Copy> SharedMut<T> {
    /// # Safety
    /// `i` in bounds and no other thread touches element `i` concurrently.
    #[inline]
    pub unsafe fn write(self, i: usize, v: T) {
        *self.0.add(i) = v;
    }
}
