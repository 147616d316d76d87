//! The values the per-voxel stages take and return, shared by both backends (the CPU twins in
//! [`crate::cpu`] and the kernels in [`crate::gpu`]): what lies outside the grid, the scale of
//! a resampling pass, the medial balls of a level and the weighted sites of a reverse EDT.
use crate::error::{Error, Result};

/// What lies outside the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Border {
    /// Everything outside the grid is background: no ball leaves the grid.
    #[default]
    Background,
    /// Only in-grid background voxels count (DGtal's convention).
    Ignore,
}

impl std::str::FromStr for Border {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "background" => Ok(Border::Background),
            "ignore" => Ok(Border::Ignore),
            _ => Err(Error::Invalid(format!(
                "border mode '{s}': expected background or ignore"
            ))),
        }
    }
}

/// Positions of sites and queries on the line, in a common unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scale {
    /// Query k sits at `qs·k`.
    pub qs: i32,
    /// Site j sits at `ps·j + po`.
    pub ps: i32,
    /// Offset of site 0.
    pub po: i32,
}

impl Scale {
    /// Sites and queries on the same grid.
    pub const UNIT: Scale = Scale {
        qs: 1,
        ps: 1,
        po: 0,
    };
}

/// A ball of a level: centre as a linear index of its grid, squared radius (open ball).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Ball {
    /// Linear index of the centre.
    pub index: u32,
    /// Squared radius: the ball is `{ q : |q − c|² < r2 }`.
    pub r2: i32,
}

/// A site for the reverse transform: linear index in the site lattice and weight.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Site {
    /// Linear index in the site lattice.
    pub index: u32,
    /// Weight: the ball `|q − c|² < weight` (the reverse EDT's squared radius).
    pub weight: i32,
}
