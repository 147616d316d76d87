//! Exact squared Euclidean distance transform, separable: `edt_first` along x (1-D distance to
//! the nearest background voxel), then `edt_pass` along y and z (lower envelope of parabolas).
//! CPU twins of `shaders/edt_first.wgsl` and `shaders/edt_pass.wgsl`.
use super::envelope::{
    envelope_unit, line_count, line_of, load_tile, store_tile, tile_count, tile_of, SharedMut, INF,
    TILE,
};
use crate::error::{Error, Result};
use crate::medial::Border;
use crate::volume::Grid;
use rayon::prelude::*;

/// Pass along axis 0 over line `l`: `out = (distance to the nearest background voxel)²`.
pub fn edt_first(d: [usize; 3], border: Border, f: &[u8], out: &mut [i32]) {
    let n = d[0];
    let out_p = SharedMut(out.as_mut_ptr());
    (0..line_count(d, 0)).into_par_iter().for_each_init(
        || vec![INF; n],
        |fwd, l| {
            let line = line_of(d, 0, l);
            // Forward: distance to the last background voxel on the left (position -1 counts in
            // background mode).
            let mut last: i32 = if border == Border::Background {
                -1
            } else {
                INF
            };
            for (i, fw) in fwd.iter_mut().enumerate() {
                let p = line.base + i;
                *fw = INF;
                if f[p] == 0 {
                    last = i as i32;
                    *fw = 0;
                } else if last != INF {
                    *fw = i as i32 - last;
                }
            }
            let mut last: i32 = if border == Border::Background {
                n as i32
            } else {
                INF
            };
            for i in (0..n).rev() {
                let p = line.base + i;
                if f[p] == 0 {
                    last = i as i32;
                }
                let mut dist = fwd[i];
                if last != INF {
                    dist = dist.min(last - i as i32);
                }
                let v = if dist == INF { INF } else { dist * dist };
                // SAFETY: lines are disjoint.
                unsafe { out_p.write(p, v) };
            }
        },
    );
}

/// Pass along `axis` (1 or 2): `out(k) = min_j (k − j)² + inp(j)` along each line, and in
/// background mode also the squared distance to the two ends of the line.
///
/// Each line is `shaders/edt_pass.wgsl`'s `main` (one envelope per line, same loops, same
/// values); only the memory layout differs: the lines are taken [`TILE`] adjacent ones at a
/// time ([`tile_of`]), copied row by row into a scratch block, transformed there, and copied
/// back, so that every cache line fetched along the strided axis is used in full.
pub fn edt_pass(d: [usize; 3], axis: usize, border: Border, inp: &[i32], out: &mut [i32]) {
    let n = d[axis];
    let out_p = SharedMut(out.as_mut_ptr());
    (0..tile_count(d, axis)).into_par_iter().for_each_init(
        || (vec![0i32; TILE * n], vec![0i32; TILE * n]),
        |(gin, gout), t| {
            let (line, w) = tile_of(d, axis, t);
            load_tile(inp, line, w, n, gin);
            for i in 0..w {
                let g = &gin[i * n..(i + 1) * n];
                let o = &mut gout[i * n..(i + 1) * n];
                envelope_unit(g, o, |_, _| {});
                if border == Border::Background {
                    for (k, v) in o.iter_mut().enumerate() {
                        let k = k as i32;
                        let e = (k + 1).min(n as i32 - k);
                        *v = (*v).min(e * e);
                    }
                }
            }
            // SAFETY: tiles are disjoint.
            unsafe { store_tile(gout, line, w, n, out_p) };
        },
    );
}

/// Squared EDT of `grid`: 0 on background, `min |p − q|²` over background `q` inside.
pub fn edt(grid: &Grid, border: Border) -> Result<Vec<i32>> {
    if border == Border::Ignore && grid.count() == grid.len() {
        return Err(Error::NoBackground);
    }
    let d = grid.dims3();
    let mut a = vec![0i32; grid.len()];
    edt_first(d, border, grid.data(), &mut a);
    let mut b = vec![0i32; grid.len()];
    for axis in 1..grid.d() {
        edt_pass(d, axis, border, &a, &mut b);
        std::mem::swap(&mut a, &mut b);
    }
    Ok(a)
}
