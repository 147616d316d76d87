//! Separable power labeling over the DT² balls: label(q) = argmin_c |q − c|² − DT²(c), ties to
//! the larger coordinate, in axis order x, y, z. CPU twin of `shaders/power_pass.wgsl`.
use super::envelope::{
    envelope_unit, line_count, line_of, load_tile, store_tile, tile_count, tile_of, SharedMut, INF,
    NONE, TILE,
};
use crate::medial::Ball;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};

/// One labeling pass along `axis`. In the first pass (`first`), the sites are the voxels with
/// `dt > 0`, valued `−dt`, labelled by their linear index; later passes take the previous
/// pass's `(val_in, lab_in)`. Writes the power of the winning site and its label.
#[allow(clippy::too_many_arguments)]
pub fn power_pass(
    d: [usize; 3],
    axis: usize,
    first: bool,
    dt: &[i32],
    val_in: &[i32],
    lab_in: &[u32],
    val_out: &mut [i32],
    lab_out: &mut [u32],
) {
    power_pass_marking(d, axis, first, dt, val_in, lab_in, val_out, lab_out, None)
}

/// [`power_pass`] that, when `marks` is given (the last pass), also marks the RDMA: bit
/// `c & 31` of word `c >> 5` is set for every site `c` that labels a voxel with a negative
/// power (as `rdma_mark`, fused; `shaders/power_pass.wgsl` with `P.mark`). Along a line, a
/// label just marked is not tested again until another one has been marked (as the kernel).
///
/// Each line is the kernel's `main` (one envelope per line, same loops and values; the
/// winner's label is looked up when the envelope emits it, as the kernel's `emit`). Along y
/// and z the lines go [`TILE`] adjacent ones at a time through scratch blocks (copied in row by
/// row, copied back the same way): a memory layout only, the values are the same.
#[allow(clippy::too_many_arguments)]
pub fn power_pass_marking(
    d: [usize; 3],
    axis: usize,
    first: bool,
    dt: &[i32],
    val_in: &[i32],
    lab_in: &[u32],
    val_out: &mut [i32],
    lab_out: &mut [u32],
    marks: Option<&[AtomicU32]>,
) {
    let n = d[axis];
    let vp = SharedMut(val_out.as_mut_ptr());
    let lp = SharedMut(lab_out.as_mut_ptr());
    let mark = |v: i32, label: u32| {
        if let Some(m) = marks {
            if v < 0 && label != NONE {
                let (w, bit) = ((label >> 5) as usize, 1u32 << (label & 31));
                if m[w].load(Ordering::Relaxed) & bit == 0 {
                    m[w].fetch_or(bit, Ordering::Relaxed);
                }
            }
        }
    };
    let site = |v: i32| if v > 0 { -v } else { INF };
    if axis == 0 {
        // The lines are contiguous: one at a time.
        (0..line_count(d, axis)).into_par_iter().for_each_init(
            || (vec![0i32; n], vec![0i32; n], vec![-1i32; n]),
            |(g, buf, winners), l| {
                let line = line_of(d, axis, l);
                let at = |j: usize| line.base + j * line.stride;
                for (j, v) in g.iter_mut().enumerate() {
                    let p = at(j);
                    *v = if first { site(dt[p]) } else { val_in[p] };
                }
                let lab = |j: usize| if first { at(j) as u32 } else { lab_in[at(j)] };
                envelope_unit(g, buf, |k, s| winners[k] = s);
                let mut last = NONE;
                for k in 0..n {
                    let s = winners[k];
                    let label = if s < 0 { NONE } else { lab(s as usize) };
                    if label != last && buf[k] < 0 {
                        mark(buf[k], label);
                        last = label;
                    }
                    // SAFETY: lines are disjoint.
                    unsafe {
                        vp.write(at(k), buf[k]);
                        lp.write(at(k), label);
                    }
                }
            },
        );
        return;
    }
    // Along y and z: TILE adjacent lines at a time, through scratch blocks (see `edt_pass`).
    (0..tile_count(d, axis)).into_par_iter().for_each_init(
        || {
            (
                vec![0i32; TILE * n],
                vec![0u32; TILE * n],
                vec![0i32; TILE * n],
                vec![0u32; TILE * n],
            )
        },
        |(gin, lin, vout, lout), t| {
            let (line, w) = tile_of(d, axis, t);
            if first {
                load_tile(dt, line, w, n, gin);
                for v in gin[..w * n].iter_mut() {
                    *v = site(*v);
                }
            } else {
                load_tile(val_in, line, w, n, gin);
                load_tile(lab_in, line, w, n, lin);
            }
            for i in 0..w {
                let g = &gin[i * n..(i + 1) * n];
                let li = &lin[i * n..(i + 1) * n];
                let vo = &mut vout[i * n..(i + 1) * n];
                let lo = &mut lout[i * n..(i + 1) * n];
                let lab = |j: usize| {
                    if first {
                        (line.base + i + j * line.stride) as u32
                    } else {
                        li[j]
                    }
                };
                envelope_unit(g, vo, |k, s| {
                    lo[k] = if s < 0 { NONE } else { lab(s as usize) };
                });
                if marks.is_some() {
                    let mut last = NONE;
                    for k in 0..n {
                        if lo[k] != last && vo[k] < 0 {
                            mark(vo[k], lo[k]);
                            last = lo[k];
                        }
                    }
                }
            }
            // SAFETY: tiles are disjoint.
            unsafe {
                store_tile(vout, line, w, n, vp);
                store_tile(lout, line, w, n, lp);
            }
        },
    );
}

/// Power labels of the DT² balls: for every voxel, `(power, label)` of its best site
/// (`(INF, NONE)` only when the grid has no site at all).
pub fn power_labels(dims: [usize; 3], d: usize, dt: &[i32]) -> (Vec<i32>, Vec<u32>) {
    let len = dt.len();
    let mut va = vec![0i32; len];
    let mut la = vec![0u32; len];
    let mut vb = vec![0i32; len];
    let mut lb = vec![0u32; len];
    power_pass(dims, 0, true, dt, &[], &[], &mut va, &mut la);
    for axis in 1..d {
        power_pass(dims, axis, false, dt, &va, &la, &mut vb, &mut lb);
        std::mem::swap(&mut va, &mut vb);
        std::mem::swap(&mut la, &mut lb);
    }
    (va, la)
}

/// [`power_labels`] and the RDMA (balls in increasing index order), marked in the last pass.
pub fn power_labels_rdma(
    dims: [usize; 3],
    d: usize,
    dt: &[i32],
) -> (Vec<i32>, Vec<u32>, Vec<Ball>) {
    let len = dt.len();
    let marks: Vec<AtomicU32> = (0..(len >> 5) + 1).map(|_| AtomicU32::new(0)).collect();
    let mut va = vec![0i32; len];
    let mut la = vec![0u32; len];
    let last = |axis: usize| (axis + 1 == d).then_some(&marks[..]);
    power_pass_marking(dims, 0, true, dt, &[], &[], &mut va, &mut la, last(0));
    if d > 1 {
        let mut vb = vec![0i32; len];
        let mut lb = vec![0u32; len];
        for axis in 1..d {
            power_pass_marking(
                dims,
                axis,
                false,
                dt,
                &va,
                &la,
                &mut vb,
                &mut lb,
                last(axis),
            );
            std::mem::swap(&mut va, &mut vb);
            std::mem::swap(&mut la, &mut lb);
        }
    }
    let mut balls = Vec::new();
    for (w, m) in marks.iter().enumerate() {
        let mut bits = m.load(Ordering::Relaxed);
        while bits != 0 {
            let i = 32 * w + bits.trailing_zeros() as usize;
            bits &= bits - 1;
            balls.push(Ball {
                index: i as u32,
                r2: dt[i],
            });
        }
    }
    (va, la, balls)
}
