//! Complete `branch`-ary trees of a fixed depth, as the toolkit's own programs write them.
use super::*;

/// The branch of [`to_sph_fixed`] by default (the toolkit's own 8).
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
