//! Bounds on every field of a tree file, checked before anything is rasterized.
use super::*;

/// The bounds every field of a tree must keep before anything is rasterized: each problem
/// names the level, the sphere and the field. Empty when the tree can be checked.
pub(super) fn field_problems(
    tree: &SphereTree,
    grid: &Grid,
    opts: &VerifyOptions,
) -> (Vec<String>, Vec<String>) {
    let mut p = Vec::new();
    let mut soft = Vec::new();
    let d = grid.d();
    let n = grid.dims().iter().copied().max().unwrap_or(1);
    let reach = (MAX_REACH * n + 8) as f64;
    let max_r2 = (reach * reach) as i64;
    if tree.version != 1 {
        soft.push(format!("version {}: only version 1 is known", tree.version));
    }
    if tree.factor < 2 || tree.factor > n.max(2) * 2 {
        soft.push(format!(
            "factor {}: expected 2 to {} for this grid",
            tree.factor,
            n.max(2) * 2
        ));
    }
    let object = grid.count() as u64;
    if tree.object_voxels != object {
        soft.push(format!(
            "object_voxels: the file claims {}, the input has {object}",
            tree.object_voxels
        ));
    }
    if tree.levels.len() > MAX_LEVELS {
        p.push(format!(
            "{} levels: at most {MAX_LEVELS} are accepted",
            tree.levels.len()
        ));
        return (p, soft);
    }
    let claimed = finest_is_leaves(tree);
    let last = tree.levels.len().saturating_sub(1);
    for (li, level) in tree.levels.iter().enumerate() {
        let scale_ok = level.scale >= 1
            && level.scale <= (2 * n as u64).max(2).saturating_mul(tree.factor as u64);
        if !scale_ok {
            p.push(format!("level {li}: scale {} out of range", level.scale));
            continue;
        }
        let want: Vec<usize> = grid
            .dims()
            .iter()
            .map(|&x| x.div_ceil(level.scale as usize))
            .collect();
        if level.dims != want {
            p.push(format!(
                "level {li}: dims {:?}, expected {want:?} for scale {}",
                level.dims, level.scale
            ));
            continue;
        }
        if level.spheres.is_empty() {
            p.push(format!("level {li}: no sphere"));
        }
        // A budget's tree keeps every level within it (the leaves only when they fit).
        if let Some(k) = tree.max_spheres.filter(|&k| level.spheres.len() > k) {
            soft.push(format!(
                "level {li}: {} spheres, over the file's max_spheres {k}",
                level.spheres.len()
            ));
        }
        if level.spheres.len() as u64 > 2 * object + 64 {
            p.push(format!(
                "level {li}: {} spheres, more than the {object} object voxels allow (2 × {object} + 64)",
                level.spheres.len()
            ));
            continue;
        }
        if !level.error_percent.is_finite() || level.error_percent < 0.0 {
            soft.push(format!(
                "level {li}: error_percent {} is not a percentage",
                level.error_percent
            ));
        }
        let leaves = li == last && claimed;
        // The work of counting a level: one row per lattice row a sphere crosses. Real trees
        // stay below 4 rows per grid voxel (leaves of bunny-64, Al.100, Torus_Knot-64);
        // radii inflated to the bound would make it quadratic in the grid.
        let rows: f64 = level
            .spheres
            .iter()
            .map(|s| {
                let r = if s.radius.is_finite() {
                    s.radius.clamp(0.0, reach)
                } else {
                    reach
                };
                (2.0 * r + 3.0).powi(d.saturating_sub(1) as i32)
            })
            .sum();
        let most = MAX_ROWS_PER_VOXEL * grid.len() as f64 + 65536.0;
        if rows > most {
            p.push(format!(
                "level {li}: the spheres cross {rows:.0} lattice rows, more than {MAX_ROWS_PER_VOXEL} per grid voxel (radii far too large for this grid)"
            ));
            continue;
        }
        for (si, s) in level.spheres.iter().enumerate() {
            let at = format!("level {li} sphere {si}");
            if s.center.len() != d {
                p.push(format!(
                    "{at}: center has {} axes, the grid {d}",
                    s.center.len()
                ));
                continue;
            }
            for (a, &c) in s.center.iter().enumerate() {
                let hi = grid.dims()[a] as f64 + reach;
                if !c.is_finite() || c < -reach || c > hi {
                    p.push(format!(
                        "{at}: center[{a}] = {c} lies outside the grid's reach [{}, {hi}]",
                        -reach
                    ));
                }
            }
            if !s.radius.is_finite() || s.radius < 0.0 || s.radius > reach {
                p.push(format!(
                    "{at}: radius {} out of range (0, {reach}]",
                    s.radius
                ));
            } else if s.radius == 0.0 {
                // Bounded, so the checks below still run (and say what it breaks).
                soft.push(format!("{at}: radius 0 out of range (0, {reach}]"));
            }
            if s.grid.len() != d
                || s.grid
                    .iter()
                    .zip(&level.dims)
                    .any(|(&g, &e)| g as usize >= e)
            {
                p.push(format!(
                    "{at}: grid {:?} outside the level's grid {:?}",
                    s.grid, level.dims
                ));
            }
            if s.r2 < 0 || s.r2 > max_r2 {
                p.push(format!("{at}: r2 {} out of range [0, {max_r2}]", s.r2));
                continue;
            }
            if let Some(ps) = &s.dag_parents {
                let above = if li == 0 {
                    0
                } else {
                    tree.levels[li - 1].spheres.len()
                };
                if ps.len() > above || ps.iter().any(|&q| q as usize >= above) {
                    soft.push(format!("{at}: dag_parents out of range"));
                }
            }
            if leaves {
                // A leaf is the open ball |q − grid|² < r2 around an object voxel, and its
                // radius holds exactly that ball's lattice points.
                if s.r2 < 1 {
                    soft.push(format!(
                        "{at}: leaf r2 {} (a leaf holds its voxel: r2 ≥ 1)",
                        s.r2
                    ));
                    continue;
                }
                let inside = s.grid.len() == d
                    && s.grid
                        .iter()
                        .zip(grid.dims())
                        .all(|(&g, &e)| (g as usize) < e);
                if inside {
                    let d3 = grid.dims3();
                    let g: Vec<usize> = (0..3)
                        .map(|a| if a < d { s.grid[a] as usize } else { 0 })
                        .collect();
                    if !grid.get(g[0] + d3[0] * (g[1] + d3[1] * g[2])) {
                        soft.push(format!(
                            "{at}: leaf grid {:?} is not an object voxel",
                            s.grid
                        ));
                    }
                }
                let tol = 1e-9 * (1.0 + s.radius.abs());
                match leaf_radius(s.r2, d) {
                    Some(r) if s.radius >= r - tol && s.radius <= r + opts.leaf_growth + tol => {}
                    Some(r) => soft.push(format!(
                        "{at}: radius {} does not match r2 {} (its lattice points need radius {r})",
                        s.radius, s.r2
                    )),
                    None => soft.push(format!("{at}: r2 {} has no leaf radius", s.r2)),
                }
            }
        }
    }
    (p, soft)
}
