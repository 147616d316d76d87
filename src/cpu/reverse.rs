//! Reverse EDT (union of arbitrary balls) and its resampled form used for the error at the
//! finest grid: sites on a (coarse) lattice, weight W, query q inside iff
//! `min_c |X_q − P_c|² − W_c < 0`. Separable, one axis at a time; each pass may move its axis
//! from the site lattice to the query lattice (`Scale`). CPU twins of
//! `shaders/ball_scatter.wgsl`, `shaders/reverse_pass.wgsl`, `shaders/inside.wgsl` and
//! `shaders/hamming_pass.wgsl` ([`hamming`] is the reference the fused [`hamming_counts`] is
//! tested against).
use super::envelope::{
    envelope_line, envelope_stack, inside_interval, line_count, line_of, SharedMut, INF,
};
use crate::error::{Error, Result};
use crate::medial::Scale;
use crate::medial::Site;
use crate::volume::Grid;
use rayon::prelude::*;

/// The largest weight the kernels accept: keeps every separator inside `i32` (see
/// [`crate::volume::MAX_AXIS`]).
pub const MAX_WEIGHT: i64 = 1 << 28;

/// Checks that a weight is in the supported range.
pub fn check_weight(w: i64) -> Result<i32> {
    if w <= 0 || w > MAX_WEIGHT {
        return Err(Error::Overflow(format!(
            "ball weight {w} outside 1..={MAX_WEIGHT} (the kernels' 32-bit range)"
        )));
    }
    Ok(w as i32)
}

/// Initial values: `−W` at each site (the largest weight when several share a voxel), INF
/// elsewhere.
pub fn ball_scatter(len: usize, sites: &[Site], out: &mut [i32]) {
    debug_assert_eq!(out.len(), len);
    out.iter_mut().for_each(|v| *v = INF);
    for s in sites {
        let v = &mut out[s.index as usize];
        *v = (*v).min(-s.weight);
    }
}

/// One pass along `axis`: the input has extents `din`, the output `dout` (equal except along
/// `axis`); `out(k) = min_j (qs·k − ps·j − po)² + inp(j)` along each line.
pub fn reverse_pass(
    din: [usize; 3],
    dout: [usize; 3],
    axis: usize,
    sc: Scale,
    inp: &[i32],
    out: &mut [i32],
) {
    let n_in = din[axis];
    let n_out = dout[axis];
    let op = SharedMut(out.as_mut_ptr());
    (0..line_count(dout, axis)).into_par_iter().for_each_init(
        || vec![0i32; n_out],
        |buf, l| {
            let li = line_of(din, axis, l);
            let lo = line_of(dout, axis, l);
            envelope_line(sc, n_in, |j| inp[li.base + j * li.stride], buf, |_, _| {});
            for (k, &v) in buf.iter().enumerate() {
                // SAFETY: lines are disjoint.
                unsafe { op.write(lo.base + k * lo.stride, v) };
            }
        },
    );
}

/// Runs the passes from the site lattice `dsite` (with `d` axes) to the query lattice `dq`.
/// Site j along an axis sits at `ps·j + po`, query k at `qs·k`.
pub fn reverse_values(
    dsite: [usize; 3],
    dq: [usize; 3],
    d: usize,
    sc: Scale,
    sites: &[Site],
) -> Vec<i32> {
    reverse_partial(dsite, dq, d, sc, sites).0
}

/// The scatter and the first `axes` passes of [`reverse_values`]: values and their extents
/// (site extents on the axes not yet passed).
fn reverse_partial(
    dsite: [usize; 3],
    dq: [usize; 3],
    axes: usize,
    sc: Scale,
    sites: &[Site],
) -> (Vec<i32>, [usize; 3]) {
    let mut cur_dims = dsite;
    let mut cur = vec![0i32; dsite.iter().product()];
    ball_scatter(cur.len(), sites, &mut cur);
    for axis in 0..axes {
        let mut nd = cur_dims;
        nd[axis] = dq[axis];
        let mut next = vec![0i32; nd.iter().product()];
        reverse_pass(cur_dims, nd, axis, sc, &cur, &mut next);
        cur = next;
        cur_dims = nd;
    }
    (cur, cur_dims)
}

/// Inside test of the reverse transform (CPU twin of `shaders/inside.wgsl`).
pub fn inside(val: &[i32], out: &mut [u8]) {
    out.par_iter_mut()
        .zip(val.par_iter())
        .for_each(|(o, &v)| *o = (v < 0) as u8);
}

/// The union of open balls `{ q : |q − c|² < r2 }` centred on the grid `dims`, clipped to it.
pub fn reverse_edt(dims: &[usize], balls: &[(u32, i64)]) -> Result<Grid> {
    let mut g = Grid::new(dims)?;
    let d3 = g.dims3();
    let sites = balls
        .iter()
        .map(|&(index, r2)| {
            Ok(Site {
                index,
                weight: check_weight(r2)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let val = reverse_values(d3, d3, dims.len(), Scale::UNIT, &sites);
    inside(&val, g.data_mut());
    Ok(g)
}

/// Counts, over the query grid, voxels inside the union that are not object voxels
/// (`extra`) and object voxels outside it (`missed`).
pub fn hamming(val: &[i32], object: &[u8]) -> (u64, u64) {
    val.par_iter()
        .zip(object.par_iter())
        .map(|(&v, &o)| {
            let inside = v < 0;
            ((inside && o == 0) as u64, (!inside && o != 0) as u64)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

/// The object's voxels packed 32 to a word along `axis`, word-major: bit `k & 31` of word
/// `(k >> 5)·lines + l` is voxel `k` of line `l` (lines numbered as [`line_of`]). CPU twin of
/// `shaders/object_bits.wgsl` (one thread per word there).
pub fn object_bits(d: [usize; 3], axis: usize, object: &[u8]) -> Vec<u32> {
    let n = d[axis];
    let lines = line_count(d, axis);
    let nw = n.div_ceil(32);
    let mut bits = vec![0u32; nw * lines];
    // The kernel's words (one thread each) row by row: row w holds word w of every line. When
    // the lines run along the last axis, line l starts at voxel l, so a row reads each plane
    // k in order instead of gathering across planes.
    if lines == 0 {
        return bits;
    }
    // Planes along the last axis: `Some(plane size)` when line l starts at voxel l.
    let consecutive = match axis {
        2 => Some(d[0] * d[1]),
        1 if d[2] == 1 => Some(d[0]),
        _ => None,
    };
    // Rows are split into runs of lines, so that there is parallel work even for few words.
    const RUN: usize = 4096;
    bits.par_chunks_mut(lines).enumerate().for_each(|(w, row)| {
        row.par_chunks_mut(RUN).enumerate().for_each(|(r, part)| {
            let l0 = r * RUN;
            for b in 0..32 {
                let k = 32 * w + b;
                if k >= n {
                    break;
                }
                if let Some(stride) = consecutive {
                    let plane = &object[k * stride + l0..k * stride + l0 + part.len()];
                    for (o, &v) in part.iter_mut().zip(plane) {
                        *o |= ((v != 0) as u32) << b;
                    }
                } else {
                    for (i, o) in part.iter_mut().enumerate() {
                        let line = line_of(d, axis, l0 + i);
                        *o |= ((object[line.base + k * line.stride] != 0) as u32) << b;
                    }
                }
            }
        });
    });
    bits
}

/// Object voxels among the queries `a..=b` (`a ≤ b`) of line `l` of the packed `bits`.
#[inline]
pub fn bit_count(bits: &[u32], lines: usize, l: usize, a: usize, b: usize) -> u32 {
    let mut c = 0;
    for w in (a >> 5)..=(b >> 5) {
        let mut word = bits[w * lines + l];
        if w == a >> 5 {
            word &= u32::MAX << (a & 31);
        }
        if w == b >> 5 {
            word &= u32::MAX >> (31 - (b & 31));
        }
        c += word.count_ones();
    }
    c
}

/// The last reverse pass (along `axis`, input extents `din`, output `dout`) fused with the
/// Hamming counts: instead of writing `out(k)`, every line counts the queries inside the union
/// (`out(k) < 0`) that are not object voxels (`extra`) and the object voxels outside it
/// (`missed`), region by region of its envelope ([`inside_interval`]), with the object's
/// packed `bits` along `axis` ([`object_bits`]). Equal to [`reverse_pass`] then [`hamming`].
/// CPU twin of `shaders/hamming_pass.wgsl`.
pub fn hamming_pass(
    din: [usize; 3],
    dout: [usize; 3],
    axis: usize,
    sc: Scale,
    inp: &[i32],
    bits: &[u32],
) -> (u64, u64) {
    let n_in = din[axis];
    let n_out = dout[axis];
    let lines = line_count(dout, axis);
    (0..lines)
        .into_par_iter()
        .map_init(
            || vec![0i32; n_in.max(1)],
            |stack, l| {
                let li = line_of(din, axis, l);
                let g = |j: usize| inp[li.base + j * li.stride];
                let nq = envelope_stack(sc, n_in, n_out, &g, stack);
                let all = bit_count(bits, lines, l, 0, n_out - 1);
                let (mut extra, mut inside_obj) = (0u32, 0u32);
                let mut hi_q = n_out as i32 - 1;
                for q in (0..nq).rev() {
                    let e = stack[q];
                    let (s, t) = (e & 0xFFFF, e >> 16);
                    let (lo, hi) = inside_interval(sc, t, hi_q, s, g(s as usize));
                    if lo <= hi {
                        let o = bit_count(bits, lines, l, lo as usize, hi as usize);
                        extra += (hi - lo + 1) as u32 - o;
                        inside_obj += o;
                    }
                    hi_q = t - 1;
                }
                (extra as u64, (all - inside_obj) as u64)
            },
        )
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

/// Hamming counts `(extra, missed)` of the resampled union against `object` (extents `dq`):
/// reverse passes over the first `d − 1` axes, then [`hamming_pass`] along the last.
pub fn hamming_counts(
    dsite: [usize; 3],
    dq: [usize; 3],
    d: usize,
    sc: Scale,
    sites: &[Site],
    object: &[u8],
) -> (u64, u64) {
    let (cur, cur_dims) = reverse_partial(dsite, dq, d - 1, sc, sites);
    let axis = d - 1;
    let bits = object_bits(dq, axis, object);
    hamming_pass(cur_dims, dq, axis, sc, &cur, &bits)
}
