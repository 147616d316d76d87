//! The options of a tree build, shared by `build`, `batch` and `robot`.
use anyhow::Result;
use clap::Args;
use hdma::medial::Border;
use hdma::tree::{Algorithm, BuildOptions};

/// The options of a tree build, shared by `build` and `batch`.
#[derive(Args, Clone)]
pub struct TreeArgs {
    /// tight (default): levels fitted to the object, exact coverage and path coverage;
    /// extended, reversible: the paper's trees.
    #[arg(long, default_value = "tight")]
    pub algorithm: Algorithm,
    /// Pyramid factor (≥ 2).
    #[arg(long, default_value_t = 2)]
    pub factor: usize,
    /// background: outside the grid is background; ignore: only in-grid background counts.
    #[arg(long, default_value = "background")]
    pub border: Border,
    /// Also count the leaves' error and refuse the tree unless they reconstruct the input
    /// exactly (0 by construction; adds 15–20 % to a build; `hdma verify` checks it
    /// independently).
    #[arg(long)]
    pub check_leaves: bool,
    /// Tight tree: every parent sphere contains each child sphere (G2), not only its voxels.
    #[arg(long)]
    pub nested: bool,
    /// At most K spheres: the levels of at most K spheres and, as the finest level, the best
    /// set of at most K spheres (tight tree: K where the object has enough leaves, unless fewer
    /// hold less excess; paper trees: the best cut of the tree); flat, urdf and obj exports take
    /// that level.
    #[arg(long, value_name = "K")]
    pub max_spheres: Option<usize>,
    /// Tight tree: spheres per level grow by this factor (1, B, B², …; a level no tighter
    /// than a coarser one is left out) [default: 8].
    #[arg(long, value_name = "B")]
    pub branch: Option<usize>,
}

impl TreeArgs {
    /// Refuses, before any input is read, options the build would refuse after it.
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(anyhow::Error::new(hdma::Error::Invalid(m)));
        if self.factor < 2 {
            return bad(format!(
                "factor {}: the pyramid needs a factor of at least 2",
                self.factor
            ));
        }
        if let Some(b) = self.branch {
            if b < 2 {
                return bad(format!(
                    "--branch {b}: a level needs at least 2 children per sphere"
                ));
            }
            if self.algorithm != Algorithm::Tight {
                return bad(format!(
                    "--branch {b} applies to the tight tree: the {} tree's levels follow the \
                     pyramid (--factor)",
                    format!("{:?}", self.algorithm).to_lowercase()
                ));
            }
        }
        if self.max_spheres == Some(0) {
            return bad("--max-spheres 0: a level needs at least one sphere".into());
        }
        Ok(())
    }

    // `..Default::default()` keeps options added to BuildOptions later at their defaults.
    #[allow(clippy::needless_update)]
    pub fn options(&self, dag: bool) -> BuildOptions {
        BuildOptions {
            algorithm: self.algorithm,
            factor: self.factor,
            border: self.border,
            dag,
            check_leaves: self.check_leaves,
            nested: self.nested,
            max_spheres: self.max_spheres,
            branch: self.branch.unwrap_or(BuildOptions::default().branch),
            ..Default::default()
        }
    }
}
