//! The `.sph` format of the Bradshaw/O'Sullivan spheretree toolkit (`SphereTree::saveSphereTree`
//! / `loadSphereTree`): a header line `LEVELS BRANCH`, then the nodes of a complete
//! `BRANCH`-ary tree in breadth-first order (level 0 has 1 node, level i has BRANCH^i; the
//! children of node n are nodes n·BRANCH + 1 … n·BRANCH + BRANCH), one line `x y z r occupancy`
//! per node written with `%f`. Empty slots are `0 0 0 -1 0` (the toolkit's readers treat a
//! radius ≤ 0 as no sphere). The occupancy column is written but not read by the toolkit; we
//! write the number of leaves (spheres of the deepest level) under the node.
//!
//! hdma trees branch freely, so [`to_sph`] regroups children: when a node has more than B
//! children, intermediate nodes are inserted (their level appears between the two levels
//! for every node), each a sphere containing its group: centred at the group's centroid
//! and as small as that centre allows, moved towards the parent's centre when needed so that
//! the parent still contains it in extended trees (G2). Coverage (G1) holds at every level
//! because every sphere contains the spheres below it.
//!
//! Values are printed with 6 decimals like the toolkit; radii are rounded up with a margin
//! that grows towards the root (4·10⁻⁶ per level below), so containment survives the
//! rounding of the centres.
use super::World;
use crate::error::{Error, Result};
use crate::tree::{Algorithm, SphereTree};

mod fixed;
mod text;

pub use fixed::{to_sph_fixed, DEFAULT_BRANCH, DEFAULT_LEVELS};
pub use text::{parse_sph, read_sph, write_sph};

/// The most lines (nodes) a `.sph` file may get.
pub const MAX_NODES: u64 = 10_000_000;
/// Radius margin per level below a node that absorbs the 6-decimal rounding.
pub const ROUND_MARGIN: f64 = 4e-6;

/// One real sphere of a `.sph` tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphNode {
    /// Centre (world units).
    pub center: [f64; 3],
    /// Radius (world units, > 0).
    pub radius: f64,
    /// The occupancy column.
    pub occupancy: f64,
}

/// A complete B-ary sphere tree stored sparsely: per level, the occupied slots in increasing
/// order (slot j of level i is node `(B^i − 1)/(B − 1) + j` of the file).
#[derive(Clone, Debug, PartialEq)]
pub struct SphTree {
    /// The branching factor B (≥ 1).
    pub branch: usize,
    /// Per level (root first), the occupied slots and their spheres.
    pub levels: Vec<Vec<(u64, SphNode)>>,
}

impl SphTree {
    /// Number of node lines of the file: `Σ B^i` over the levels.
    pub fn node_count(&self) -> Result<u64> {
        node_count(self.levels.len(), self.branch)
    }
    /// The parent slot (in the previous level) of slot `slot`.
    pub fn parent_slot(&self, slot: u64) -> u64 {
        slot / self.branch as u64
    }
}

/// `Σ_{i<levels} branch^i`, or an error naming the size when above [`MAX_NODES`].
pub fn node_count(levels: usize, branch: usize) -> Result<u64> {
    let mut total: u64 = 0;
    let mut row: u64 = 1;
    for i in 0..levels {
        total = total.saturating_add(row);
        if total > MAX_NODES {
            return Err(Error::Invalid(format!(
                ".sph stores a complete {branch}-ary tree: {levels} levels of branch {branch} need more than {MAX_NODES} lines (exceeded at level {i}); pass another --branch or fewer --sph-levels"
            )));
        }
        row = row.saturating_mul(branch as u64);
    }
    Ok(total)
}

/// A generic tree node while regrouping.
#[derive(Clone, Debug)]
struct Node {
    center: [f64; 3],
    radius: f64,
    children: Vec<usize>,
    leaves: u64,
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Smallest sphere centred at `c` holding the spheres `items`.
fn enclosing_radius(nodes: &[Node], items: &[usize], c: &[f64; 3]) -> f64 {
    items
        .iter()
        .map(|&i| dist(c, &nodes[i].center) + nodes[i].radius)
        .fold(0.0, f64::max)
}

/// The first `keep` levels of `tree` (all when `None`) as generic nodes: returns the nodes, the
/// root and, per transition between consecutive levels, nothing else (children lists carry
/// the structure). A synthetic root encloses several root spheres.
fn generic(tree: &SphereTree, keep: usize, world: &World) -> Result<(Vec<Node>, usize, usize)> {
    let mut nodes = Vec::new();
    let mut first = Vec::with_capacity(keep);
    for (li, l) in tree.levels.iter().take(keep).enumerate() {
        first.push(nodes.len());
        for s in &l.spheres {
            nodes.push(Node {
                center: world.point(&s.center),
                radius: world.length(s.radius),
                children: Vec::new(),
                leaves: 0,
            });
        }
        if li > 0 {
            let np = tree.levels[li - 1].spheres.len();
            for (i, s) in l.spheres.iter().enumerate() {
                let p = s
                    .parent
                    .map(|p| p as usize)
                    .filter(|&p| p < np)
                    .ok_or_else(|| {
                        Error::Invalid(format!(
                            "level {li} sphere {i}: missing or out-of-range parent"
                        ))
                    })?;
                let id = first[li] + i;
                nodes[first[li - 1] + p].children.push(id);
            }
        }
    }
    let mut depth = keep;
    let nroots = tree.levels.first().map(|l| l.spheres.len()).unwrap_or(0);
    if nroots == 0 {
        return Err(Error::Invalid("the tree's root level is empty".into()));
    }
    let root = if nroots == 1 {
        0
    } else {
        let items: Vec<usize> = (0..nroots).collect();
        let c = centroid(&nodes, &items);
        let r = enclosing_radius(&nodes, &items, &c);
        nodes.push(Node {
            center: c,
            radius: r,
            children: items,
            leaves: 0,
        });
        depth += 1;
        nodes.len() - 1
    };
    // Leaf counts (deepest level only), children after parents in `nodes` except the root.
    let last = first[keep - 1];
    for n in nodes
        .iter_mut()
        .take(tree.levels[keep - 1].spheres.len() + last)
        .skip(last)
    {
        n.leaves = 1;
    }
    for i in (0..last).rev() {
        let sum = nodes[i].children.iter().map(|&c| nodes[c].leaves).sum();
        nodes[i].leaves = sum;
    }
    if root != 0 {
        nodes[root].leaves = nodes[root].children.iter().map(|&c| nodes[c].leaves).sum();
    }
    Ok((nodes, root, depth))
}

fn centroid(nodes: &[Node], items: &[usize]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for &i in items {
        for (ca, v) in c.iter_mut().zip(nodes[i].center) {
            *ca += v;
        }
    }
    for v in &mut c {
        *v /= items.len().max(1) as f64;
    }
    c
}

/// Smallest `t ≥ 1` with `b^t ≥ k`.
fn steps(k: usize, b: usize) -> usize {
    if b <= 1 {
        return k.max(1);
    }
    let mut t = 1;
    let mut cap = b;
    while cap < k {
        cap = cap.saturating_mul(b);
        t += 1;
    }
    t
}

/// Per transition below each generic depth, the largest child count.
fn max_children(nodes: &[Node], root: usize, depth: usize) -> Vec<usize> {
    let mut k = vec![0usize; depth.saturating_sub(1)];
    let mut row = vec![root];
    for kd in k.iter_mut() {
        let mut next = Vec::new();
        for &n in &row {
            *kd = (*kd).max(nodes[n].children.len());
            next.extend_from_slice(&nodes[n].children);
        }
        row = next;
    }
    k
}

/// Number of `.sph` levels with branch `b`.
fn sph_levels(k: &[usize], b: usize) -> usize {
    1 + k.iter().map(|&k| steps(k, b)).sum::<usize>()
}

/// Options of [`to_sph`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SphOptions {
    /// Branching factor; default: the largest child count, lowered (but not below 2) until the
    /// file has at most [`MAX_NODES`] lines.
    pub branch: Option<usize>,
    /// Keep only the coarsest this many levels of the tree.
    pub levels: Option<usize>,
}

/// Regroups `tree` into a complete B-ary tree in world units (see the module docs).
pub fn to_sph(tree: &SphereTree, world: &World, opts: &SphOptions) -> Result<SphTree> {
    world.check()?;
    if tree.levels.is_empty() {
        return Err(Error::Invalid("the tree has no level".into()));
    }
    let keep = match opts.levels {
        Some(0) => {
            return Err(Error::Invalid(
                "--sph-levels 0: keep at least one level".into(),
            ))
        }
        Some(n) => n.min(tree.levels.len()),
        None => tree.levels.len(),
    };
    match to_sph_levels(tree, world, opts, keep) {
        Err(Error::Invalid(m)) if opts.levels.is_none() && opts.branch.is_none() => {
            // Suggest the most levels that fit.
            let fit = (1..keep)
                .rev()
                .find(|&n| to_sph_levels(tree, world, opts, n).is_ok());
            Err(Error::Invalid(match fit {
                Some(n) => format!("{m} (--sph-levels {n} fits with the default branch)"),
                None => m,
            }))
        }
        r => r,
    }
}

fn to_sph_levels(
    tree: &SphereTree,
    world: &World,
    opts: &SphOptions,
    keep: usize,
) -> Result<SphTree> {
    let (nodes, root, depth) = generic(tree, keep, world)?;
    let k = max_children(&nodes, root, depth);
    let kmax = k.iter().copied().max().unwrap_or(1).max(1);
    let branch = match opts.branch {
        Some(0) | Some(1) if kmax > 1 => {
            return Err(Error::Invalid(
                "--branch: the tree branches, so B must be at least 2".into(),
            ))
        }
        Some(0) => 1,
        Some(b) => {
            node_count(sph_levels(&k, b), b)?;
            b
        }
        None => {
            let mut pick = None;
            for b in (2.min(kmax)..=kmax).rev() {
                if node_count(sph_levels(&k, b), b).is_ok() {
                    pick = Some(b);
                    break;
                }
            }
            match pick {
                Some(b) => b,
                None => {
                    // Nothing fits: report the error of branch 2.
                    node_count(sph_levels(&k, 2), 2)?;
                    2
                }
            }
        }
    };
    let nlev = sph_levels(&k, branch);
    let nest = tree.algorithm == Algorithm::Extended;
    let mut out = SphTree {
        branch,
        levels: vec![Vec::new(); nlev],
    };
    // The deepest generic depth gets no further transition.
    let tsteps: Vec<usize> = k.iter().map(|&k| steps(k, branch)).collect();
    let mut b = Builder {
        nodes,
        out: &mut out,
        tsteps,
        branch: branch as u64,
        nest,
    };
    let r = b.nodes[root].clone();
    b.push(0, 0, r.center, r.radius, r.leaves);
    b.place(root, 0, 0, 0);
    for l in out.levels.iter_mut() {
        l.sort_by_key(|e| e.0);
    }
    Ok(out)
}

struct Builder<'a> {
    nodes: Vec<Node>,
    out: &'a mut SphTree,
    tsteps: Vec<usize>,
    branch: u64,
    nest: bool,
}

impl Builder<'_> {
    fn push(&mut self, depth: usize, slot: u64, center: [f64; 3], radius: f64, leaves: u64) {
        self.out.levels[depth].push((
            slot,
            SphNode {
                center,
                radius,
                occupancy: leaves as f64,
            },
        ));
    }

    /// Places the subtree of generic node `n`, already written at (`depth`, `slot`), whose
    /// generic depth is `gd`.
    fn place(&mut self, n: usize, gd: usize, depth: usize, slot: u64) {
        if gd >= self.tsteps.len() {
            return;
        }
        let t = self.tsteps[gd];
        let items = self.nodes[n].children.clone();
        let parent = (self.nodes[n].center, self.nodes[n].radius);
        self.group(items, t, gd, depth, slot, parent);
    }

    fn group(
        &mut self,
        mut items: Vec<usize>,
        t: usize,
        gd: usize,
        depth: usize,
        slot: u64,
        parent: ([f64; 3], f64),
    ) {
        if items.is_empty() {
            return;
        }
        if t <= 1 {
            for (j, &c) in items.iter().enumerate() {
                let s = slot * self.branch + j as u64;
                let nd = self.nodes[c].clone();
                self.push(depth + 1, s, nd.center, nd.radius, nd.leaves);
                self.place(c, gd + 1, depth + 1, s);
            }
            return;
        }
        // Spatial split: sort along the longest axis of the centres, cut into ≤ B chunks.
        let g = (self.branch as usize).min(items.len());
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &i in &items {
            for a in 0..3 {
                lo[a] = lo[a].min(self.nodes[i].center[a]);
                hi[a] = hi[a].max(self.nodes[i].center[a]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        items.sort_by(|&a, &b| self.nodes[a].center[axis].total_cmp(&self.nodes[b].center[axis]));
        let n = items.len();
        for j in 0..g {
            let chunk: Vec<usize> = items[j * n / g..(j + 1) * n / g].to_vec();
            let (c, r) = self.intermediate(&chunk, parent);
            let leaves = chunk.iter().map(|&i| self.nodes[i].leaves).sum();
            let s = slot * self.branch + j as u64;
            self.push(depth + 1, s, c, r, leaves);
            self.group(chunk, t - 1, gd, depth + 1, s, (c, r));
        }
    }

    /// A sphere holding the spheres `chunk`: centred at their centroid, or moved towards the
    /// parent's centre until the parent contains it (extended trees).
    fn intermediate(&self, chunk: &[usize], parent: ([f64; 3], f64)) -> ([f64; 3], f64) {
        let c0 = centroid(&self.nodes, chunk);
        let (cp, rp) = parent;
        let at = |lam: f64| {
            let c = [
                c0[0] + lam * (cp[0] - c0[0]),
                c0[1] + lam * (cp[1] - c0[1]),
                c0[2] + lam * (cp[2] - c0[2]),
            ];
            (c, enclosing_radius(&self.nodes, chunk, &c))
        };
        if !self.nest {
            return at(0.0);
        }
        for lam in [0.0, 0.125, 0.25, 0.5, 0.75] {
            let (c, r) = at(lam);
            if dist(&c, &cp) + r <= rp {
                return (c, r);
            }
        }
        at(1.0)
    }
}
