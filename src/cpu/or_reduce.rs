//! OR pyramid: voxel v' of level L−1 is inside iff any voxel of its f^d block is.
//! CPU twin of `shaders/or_reduce.wgsl`.
use crate::error::Result;
use crate::volume::{dims3, Grid};
use rayon::prelude::*;

/// Extents of the next coarser level: `ceil(n / f)` per axis.
pub fn reduced_dims(dims: &[usize], f: usize) -> Vec<usize> {
    dims.iter().map(|&n| n.div_ceil(f)).collect()
}

/// `F_{L−1} = OR(F_L)` with factor `f`.
pub fn or_reduce(fine: &Grid, f: usize) -> Result<Grid> {
    let cd = reduced_dims(fine.dims(), f);
    let c3 = dims3(&cd);
    let d3 = fine.dims3();
    let mut out = Grid::new(&cd)?;
    let src = fine.data();
    out.data_mut()
        .par_iter_mut()
        .enumerate()
        .for_each(|(i, o)| {
            let v = crate::volume::coords(c3, i);
            let lo = [v[0] * f, v[1] * f, v[2] * f];
            let hi = [
                (lo[0] + f).min(d3[0]),
                (lo[1] + f).min(d3[1]),
                (lo[2] + f).min(d3[2]),
            ];
            let mut any = 0u8;
            'outer: for z in lo[2]..hi[2] {
                for y in lo[1]..hi[1] {
                    for x in lo[0]..hi[0] {
                        if src[x + d3[0] * (y + d3[1] * z)] != 0 {
                            any = 1;
                            break 'outer;
                        }
                    }
                }
            }
            *o = any;
        });
    Ok(out)
}
