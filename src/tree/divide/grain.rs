//! The pieces a level is divided in. A coarse level's sets are big and few: its Lloyd rounds
//! and moves need not move leaf sets one by one (54 000 of them at bunny-256, each scanned
//! against every sibling in every round), only groups of them: the leaf sets whose centroids
//! share a cell of a grid of cubes 2^j voxels on a side, the coarsest grid that still gives the
//! level enough pieces ([`RULE`]). The grids of the finer levels are finer, their cells inside
//! the coarser cells, so a level's sets are whole pieces of every finer level too. Fits stay
//! exact: a piece keeps every voxel of its leaf sets that can be farthest from a centre.
use crate::tree::fit::Unit;
use rayon::prelude::*;

/// How many pieces a level of `k` spheres is divided in, at least: `k · per_sphere` and
/// `min_pieces` (the leaf sets themselves when there are not more of them than that).
#[derive(Clone, Copy)]
pub(super) struct Rule {
    pub per_sphere: usize,
    pub min_pieces: usize,
}

/// Measured on the 17 volgallery shapes at 256³ (not hairball) against the leaf sets at every
/// level: excess ×0.99 / ×0.99 / ×0.96 / ×1.015 at 8 / 64 / 512 / 4096 spheres (geometric
/// means; shape by shape ×0.85 to ×1.23, either way), 0.81× the build time. Within ±1 % with
/// 2048 to 16 384 pieces at least or 128 to 512 per sphere; 1024 and 128: 1–2 % looser.
pub(super) const RULE: Rule = Rule {
    per_sphere: 256,
    min_pieces: 4096,
};

/// The pieces of one level: the leaf sets themselves, or groups of them.
pub(super) struct Grain {
    /// The grid: cells of `2^j` voxels (`None`: the leaf sets themselves).
    grid: Option<u32>,
    /// The groups (`None`: the leaf sets).
    list: Option<Vec<Unit>>,
    /// Each group's leaf sets, ascending.
    members: Vec<Vec<u32>>,
    /// Each leaf set's group (empty for the leaf sets themselves).
    piece_of: Vec<u32>,
}

/// A leaf set's cell in the grid of `2^j` voxels: its centroid (floored) shifted right.
fn cell(u: &Unit, j: u32) -> [i64; 3] {
    std::array::from_fn(|a| u.sum[a].div_euclid(u.count.max(1) as i64) >> j)
}

/// The leaf sets grouped by cell, each group's members ascending, groups in the order of their
/// first member.
fn groups(leaves: &[Unit], j: u32) -> Vec<Vec<u32>> {
    let mut keyed: Vec<([i64; 3], u32)> = leaves
        .iter()
        .enumerate()
        .map(|(i, u)| (cell(u, j), i as u32))
        .collect();
    keyed.par_sort_unstable();
    let mut out: Vec<Vec<u32>> = Vec::new();
    for (i, &(k, id)) in keyed.iter().enumerate() {
        if i == 0 || keyed[i - 1].0 != k {
            out.push(Vec::new());
        }
        out.last_mut().expect("a group").push(id);
    }
    out.sort_unstable_by_key(|g| g[0]);
    out
}

/// How many cells of the grid of `2^j` voxels hold a leaf set's centroid.
fn cells(leaves: &[Unit], j: u32) -> usize {
    let mut keys: Vec<[i64; 3]> = leaves.iter().map(|u| cell(u, j)).collect();
    keys.par_sort_unstable();
    keys.dedup();
    keys.len()
}

/// The grid (of `2^j` voxels) a level of `k` spheres is divided on: the coarsest with enough
/// cells; `None`: the leaf sets themselves (no grid groups any).
pub(super) fn grid_for(leaves: &[Unit], k: usize, rule: Rule) -> Option<u32> {
    let need = k.saturating_mul(rule.per_sphere).max(rule.min_pieces);
    if leaves.len() <= need {
        return None;
    }
    let mut best = None;
    // (Cells 2^30 voxels on a side hold every lattice point of a volume.)
    for j in 1..31 {
        let n = cells(leaves, j);
        if n < need {
            break;
        }
        if n < leaves.len() {
            best = Some(j);
        }
    }
    best
}

impl Grain {
    /// The pieces of the grid `grid` ([`grid_for`]).
    pub(super) fn new(leaves: &[Unit], grid: Option<u32>) -> Grain {
        let Some(j) = grid else {
            return Grain {
                grid,
                list: None,
                members: Vec::new(),
                piece_of: Vec::new(),
            };
        };
        let members = groups(leaves, j);
        let list: Vec<Unit> = members
            .par_iter()
            .map(|ids| Unit::group_of(leaves, ids))
            .collect();
        let mut piece_of = vec![0u32; leaves.len()];
        for (p, ids) in members.iter().enumerate() {
            for &l in ids {
                piece_of[l as usize] = p as u32;
            }
        }
        Grain {
            grid,
            list: Some(list),
            members,
            piece_of,
        }
    }

    /// The pieces for a level of `k` spheres.
    #[cfg(test)]
    pub(super) fn for_level(leaves: &[Unit], k: usize, rule: Rule) -> Grain {
        Grain::new(leaves, grid_for(leaves, k, rule))
    }

    /// Its grid.
    pub(super) fn grid(&self) -> Option<u32> {
        self.grid
    }

    /// How many groups (`None`: the leaf sets themselves).
    #[cfg(test)]
    pub(super) fn groups(&self) -> Option<usize> {
        self.list.as_ref().map(Vec::len)
    }

    /// The units the level is divided in.
    pub(super) fn units<'a>(&'a self, leaves: &'a [Unit]) -> &'a [Unit] {
        self.list.as_deref().unwrap_or(leaves)
    }

    /// The leaf sets of the pieces `ids`, ascending.
    pub(super) fn leaves_of(&self, ids: &[u32]) -> Vec<u32> {
        let mut out: Vec<u32> = if self.list.is_none() {
            ids.to_vec()
        } else {
            ids.iter()
                .flat_map(|&p| self.members[p as usize].iter().copied())
                .collect()
        };
        out.sort_unstable();
        out
    }

    /// The pieces the leaf sets `leaf` fall in (each piece whole: they are unions of pieces of
    /// this grain), ascending.
    pub(super) fn pieces_of(&self, leaf: &[u32]) -> Vec<u32> {
        let mut out: Vec<u32> = if self.list.is_none() {
            leaf.to_vec()
        } else {
            leaf.iter().map(|&l| self.piece_of[l as usize]).collect()
        };
        out.sort_unstable();
        out.dedup();
        out
    }
}
