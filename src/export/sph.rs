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
use super::{io_err, World};
use crate::error::{Error, Result};
use crate::tree::{Algorithm, SphereTree};
use std::io::{BufRead, Write};
use std::path::Path;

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

/// Writes `t` in the toolkit's layout (padding slots `0 0 0 -1 0`); `path` names the file in
/// errors.
pub fn write_sph(w: &mut dyn Write, path: &Path, t: &SphTree) -> Result<()> {
    t.node_count()?;
    let e = io_err(path);
    let nlev = t.levels.len();
    writeln!(w, "{} {}", nlev, t.branch).map_err(&e)?;
    let mut row: u64 = 1;
    for (i, level) in t.levels.iter().enumerate() {
        let margin = ROUND_MARGIN * (nlev - i) as f64;
        let mut next = level.iter().peekable();
        for slot in 0..row {
            match next.peek() {
                Some((s, n)) if *s == slot => {
                    let r = ((n.radius + margin) * 1e6).ceil() / 1e6;
                    writeln!(
                        w,
                        "{:.6} {:.6} {:.6} {:.6} {:.6}",
                        n.center[0], n.center[1], n.center[2], r, n.occupancy
                    )
                    .map_err(&e)?;
                    next.next();
                }
                _ => w
                    .write_all(b"0.000000 0.000000 0.000000 -1.000000 0.000000\n")
                    .map_err(&e)?,
            }
        }
        row = row.saturating_mul(t.branch as u64);
    }
    Ok(())
}

/// Reads a `.sph` file the way the toolkit's `loadSphereTree` does (blank lines skipped, lines
/// of 4, 5 or 9 numbers, the 9-number form's auxiliary sphere ignored); slots with a radius
/// ≤ 0 are empty. Malformed input is one error naming the file.
pub fn read_sph(path: &Path) -> Result<SphTree> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    parse_sph(path, &bytes)
}

/// Parses the bytes of a `.sph` file; `path` only names it in errors.
pub fn parse_sph(path: &Path, bytes: &[u8]) -> Result<SphTree> {
    let bad = |m: String| Error::format(path, m);
    let mut lines = bytes.lines().enumerate();
    let mut next_line = || -> Result<Option<(usize, String)>> {
        for (i, l) in lines.by_ref() {
            let l = l.map_err(io_err(path))?;
            if !l.trim().is_empty() {
                return Ok(Some((i + 1, l)));
            }
        }
        Ok(None)
    };
    let (_, header) =
        next_line()?.ok_or_else(|| bad("empty file: expected a header 'LEVELS BRANCH'".into()))?;
    let h: Vec<&str> = header.split_whitespace().collect();
    let (levels, branch) = match h.as_slice() {
        [l, b] => match (l.parse::<usize>(), b.parse::<usize>()) {
            (Ok(l), Ok(b)) if l >= 1 && b >= 1 => (l, b),
            _ => {
                return Err(bad(format!(
                    "header '{header}': expected two positive integers LEVELS BRANCH"
                )))
            }
        },
        _ => return Err(bad(format!("header '{header}': expected 'LEVELS BRANCH'"))),
    };
    node_count(levels, branch).map_err(|e| bad(e.to_string()))?;
    let mut out = SphTree {
        branch,
        levels: Vec::with_capacity(levels),
    };
    let mut row: u64 = 1;
    for li in 0..levels {
        let mut level = Vec::new();
        for slot in 0..row {
            let (no, l) = next_line()?.ok_or_else(|| {
                bad(format!(
                    "truncated: level {li} needs {row} nodes, the file ends at slot {slot}"
                ))
            })?;
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|t| t.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| bad(format!("line {no}: '{}': expected numbers", l.trim())))?;
            if v.len() < 4 || v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!(
                    "line {no}: '{}': expected 'x y z r [occupancy]'",
                    l.trim()
                )));
            }
            if v[3] > 0.0 {
                level.push((
                    slot,
                    SphNode {
                        center: [v[0], v[1], v[2]],
                        radius: v[3],
                        occupancy: if v.len() == 5 { v[4] } else { 0.0 },
                    },
                ));
            }
        }
        out.levels.push(level);
        row = row.saturating_mul(branch as u64);
    }
    Ok(out)
}

/// The branching factor of [`to_sph_fixed`] by default (the spheretree toolkit's own).
pub const DEFAULT_BRANCH: usize = 8;
/// The levels of [`to_sph_fixed`] by default (the toolkit's own depth 3).
pub const DEFAULT_LEVELS: usize = 3;

/// A complete `branch`-ary `.sph` tree of exactly `levels` levels, as the toolkit's own
/// programs write them (its default: branch 8, 3 levels). The deepest level is the finest
/// level of `tree` with at most `branch^(levels−1)` spheres; the levels above group those
/// spheres spatially (sorted along the longest axis of their centres, cut into at most
/// `branch` balanced chunks), each node a sphere centred at its leaves' centroid that contains
/// its children (so every level covers what the deepest one does, and every parent contains
/// its children: G1 and G2 hold in the file).
pub fn to_sph_fixed(
    tree: &SphereTree,
    world: &World,
    branch: usize,
    levels: usize,
) -> Result<SphTree> {
    world.check()?;
    if branch == 0 {
        return Err(Error::Invalid("--branch 0: expected at least 1".into()));
    }
    if levels == 0 {
        return Err(Error::Invalid(
            "--sph-levels 0: keep at least one level".into(),
        ));
    }
    node_count(levels, branch)?;
    let cap = (0..levels - 1).fold(1u64, |c, _| c.saturating_mul(branch as u64));
    let Some(l) = tree
        .levels
        .iter()
        .rposition(|l| !l.spheres.is_empty() && l.spheres.len() as u64 <= cap)
    else {
        return Err(Error::Invalid(format!(
            "even the root level has {} spheres, more than the {cap} slots of a {levels}-level {branch}-ary .sph; raise --sph-levels or --branch",
            tree.levels.first().map_or(0, |l| l.spheres.len())
        )));
    };
    let leaves: Vec<([f64; 3], f64)> = tree.levels[l]
        .spheres
        .iter()
        .map(|s| (world.point(&s.center), world.length(s.radius)))
        .collect();
    let mut out = SphTree {
        branch,
        levels: vec![Vec::new(); levels],
    };
    let items: Vec<usize> = (0..leaves.len()).collect();
    fixed_node(&leaves, items, 0, 0, levels, branch, &mut out);
    for lv in out.levels.iter_mut() {
        lv.sort_by_key(|e| e.0);
    }
    Ok(out)
}

/// Writes the node holding `items` at (`depth`, `slot`) and its subtree; returns its sphere
/// and leaf count.
fn fixed_node(
    leaves: &[([f64; 3], f64)],
    mut items: Vec<usize>,
    depth: usize,
    slot: u64,
    levels: usize,
    branch: usize,
    out: &mut SphTree,
) -> ([f64; 3], f64, u64) {
    let node = if depth + 1 == levels {
        // One leaf per slot at the deepest level (the capacity guarantees it).
        let (c, r) = leaves[items[0]];
        (c, r, 1)
    } else {
        let n = items.len();
        let g = branch.min(n).max(1);
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &i in &items {
            for a in 0..3 {
                lo[a] = lo[a].min(leaves[i].0[a]);
                hi[a] = hi[a].max(leaves[i].0[a]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        items.sort_by(|&a, &b| {
            leaves[a].0[axis]
                .total_cmp(&leaves[b].0[axis])
                .then(a.cmp(&b))
        });
        let mut kids = Vec::with_capacity(g);
        for j in 0..g {
            let chunk = items[j * n / g..(j + 1) * n / g].to_vec();
            kids.push(fixed_node(
                leaves,
                chunk,
                depth + 1,
                slot * branch as u64 + j as u64,
                levels,
                branch,
                out,
            ));
        }
        let mut c = [0.0; 3];
        for &i in &items {
            for a in 0..3 {
                c[a] += leaves[i].0[a] / n as f64;
            }
        }
        let r = kids
            .iter()
            .map(|k| dist(&c, &k.0) + k.1)
            .fold(0.0, f64::max);
        (c, r, kids.iter().map(|k| k.2).sum())
    };
    out.levels[depth].push((
        slot,
        SphNode {
            center: node.0,
            radius: node.1,
            occupancy: node.2 as f64,
        },
    ));
    node
}
