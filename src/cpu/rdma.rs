//! Reduced discrete medial axis: site c belongs iff some voxel p has label(p) = c and
//! σ_c(p) < 0. CPU twins of `shaders/rdma_mark.wgsl` and `shaders/rdma_compact.wgsl`.
use super::envelope::NONE;
use crate::medial::Ball;

/// Marks the site of every voxel that lies strictly inside its site's ball.
pub fn rdma_mark(val: &[i32], lab: &[u32], mark: &mut [u32]) {
    for p in 0..val.len() {
        if val[p] < 0 && lab[p] != NONE {
            mark[lab[p] as usize] = 1;
        }
    }
}

/// The marked sites with their squared radius `dt`, in increasing index order.
pub fn rdma_compact(mark: &[u32], dt: &[i32]) -> Vec<Ball> {
    (0..mark.len())
        .filter(|&i| mark[i] != 0)
        .map(|i| Ball {
            index: i as u32,
            r2: dt[i],
        })
        .collect()
}

/// The RDMA from labels.
pub fn rdma(dt: &[i32], val: &[i32], lab: &[u32]) -> Vec<Ball> {
    let mut mark = vec![0u32; dt.len()];
    rdma_mark(val, lab, &mut mark);
    rdma_compact(&mark, dt)
}
