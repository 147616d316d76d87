//! From power labels to the balls they name.
use crate::error::{Error, Result};
use crate::medial::Ball;

/// Index of the ball of a label (balls in increasing index order).
pub(super) fn ball_of(balls: &[Ball], label: u32) -> Result<u32> {
    balls
        .binary_search_by_key(&label, |b| b.index)
        .map(|i| i as u32)
        .map_err(|_| {
            Error::internal(
                "linking",
                format!("label {label} of a coarse voxel is not a medial-axis site"),
            )
        })
}
