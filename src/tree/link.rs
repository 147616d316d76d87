//! Linking consecutive levels through the power labels: the parent of a sphere whose centre
//! voxel is `c` is the coarse level's label of `S(c) = ⌊c / f⌋` (the paper's Section 3.2).
use super::Sphere;
use crate::backend::Backend;
use crate::cpu::rdma::Ball;
use crate::error::{Error, Result};
use crate::volume::{dims3, index};

/// Index into `next_balls` of the parent of every sphere of `spheres` (centre voxels in their
/// own level's grid), through the coarse labels `next_labels` of a grid of `next_dims`.
pub(super) fn parents<B: Backend>(
    backend: &mut B,
    next_labels: &B::Labels,
    next_balls: &[Ball],
    next_dims: &[usize],
    spheres: &[Sphere],
    f: usize,
) -> Result<Vec<u32>> {
    let nd3 = dims3(next_dims);
    let points: Vec<u32> = spheres
        .iter()
        .map(|s| {
            let mut c = [0usize; 3];
            for (a, &g) in s.grid.iter().enumerate() {
                c[a] = g as usize / f;
            }
            index(nd3, c) as u32
        })
        .collect();
    let labels = backend.labels_at(next_labels, &points)?;
    labels.iter().map(|&l| ball_of(next_balls, l)).collect()
}

/// Index of the ball of a label (balls in increasing index order).
pub(super) fn ball_of(balls: &[Ball], label: u32) -> Result<u32> {
    balls
        .binary_search_by_key(&label, |b| b.index)
        .map(|i| i as u32)
        .map_err(|_| {
            Error::Gpu(format!(
                "internal: label {label} of a coarse voxel is not a medial-axis site"
            ))
        })
}
