//! Built-in generated objects, so the tool has inputs without any file.
//!
//! A spec is `NAME[:SIZE[:SEED]]`; SIZE is `N` (a cube, or an N×N square for the 2-D shapes),
//! `AxB` (2-D) or `AxBxC` (3-D), default 64. Voxel `i` has its centre at `i`; the grid centre
//! is `(n − 1) / 2` on each axis and `m` is the smallest extent.
//!
//! - `ball`: |p − c| ≤ 0.45·m (a disk on a 2-D grid).
//! - `ellipsoid`: semi-axes 0.45, 0.3, 0.2 of the extents.
//! - `torus`: 3-D only, in the xy plane, major radius 0.3·m, minor 0.12·m.
//! - `box`: the grid less a margin of 10% of each extent (at least one voxel from 3 voxels on).
//! - `balls`: union of 12 balls of radii 0.08·m to 0.2·m inside the grid, placed by a fixed
//!   seed (reproducible across versions: a built-in SplitMix64), or `balls:SIZE:SEED`.
//! - `disk`: 2-D, radius 0.45·m. `ring`: 2-D annulus, radii 0.25·m to 0.45·m.
use crate::error::{Error, Result};
use crate::volume::{check_dims, Grid};

/// The names [`parse_shape`] accepts.
pub fn shape_names() -> &'static [&'static str] {
    &["ball", "ellipsoid", "torus", "box", "balls", "disk", "ring"]
}

/// The extent used when a spec gives no size.
pub const DEFAULT_SIZE: usize = 64;
/// The seed of `balls` when the spec gives none.
pub const DEFAULT_SEED: u64 = 0x4844_4d41;
/// Number of balls in `balls`.
const NBALLS: usize = 12;

/// Builds the grid described by `spec` (`NAME[:SIZE[:SEED]]`, see the module docs).
pub fn parse_shape(spec: &str) -> Result<Grid> {
    let mut parts = spec.trim().split(':');
    let name = parts.next().unwrap_or("").trim().to_ascii_lowercase();
    let size = parts.next();
    let seed = parts.next();
    if parts.next().is_some() {
        return Err(invalid(
            spec,
            "too many ':' fields (expected NAME:SIZE or balls:SIZE:SEED)",
        ));
    }
    if !shape_names().contains(&name.as_str()) {
        return Err(invalid(spec, &format!("unknown shape '{name}'")));
    }
    let planar = matches!(name.as_str(), "disk" | "ring");
    let dims = match size {
        None => vec![DEFAULT_SIZE; if planar { 2 } else { 3 }],
        Some(s) => parse_size(spec, s, if planar { 2 } else { 3 })?,
    };
    check_dims(&dims).map_err(|e| invalid(spec, &e.to_string()))?;
    let seed = match seed {
        None => DEFAULT_SEED,
        Some(_) if name != "balls" => {
            return Err(invalid(spec, "only 'balls' takes a seed (balls:SIZE:SEED)"))
        }
        Some(s) => s
            .trim()
            .parse::<u64>()
            .map_err(|_| invalid(spec, &format!("seed '{s}' is not a non-negative integer")))?,
    };
    let d = dims.len();
    if planar && d != 2 {
        return Err(invalid(spec, &format!("'{name}' is 2-D: give N or AxB")));
    }
    if name == "torus" && d != 3 {
        return Err(invalid(spec, "'torus' is 3-D: give N or AxBxC"));
    }
    let n = [
        dims[0],
        dims.get(1).copied().unwrap_or(1),
        dims.get(2).copied().unwrap_or(1),
    ];
    let c = n.map(|k| (k as f64 - 1.0) / 2.0);
    let m = dims.iter().copied().min().unwrap_or(1) as f64;
    let rel = |p: [usize; 3]| [0, 1, 2].map(|i| p[i] as f64 - c[i]);
    let grid = match name.as_str() {
        "ball" | "disk" => {
            let r2 = (0.45 * m).powi(2);
            Grid::from_fn(&dims, |p| norm2(rel(p)) <= r2)?
        }
        "ring" => {
            let (lo, hi) = ((0.25 * m).powi(2), (0.45 * m).powi(2));
            Grid::from_fn(&dims, |p| {
                let q = norm2(rel(p));
                lo <= q && q <= hi
            })?
        }
        "ellipsoid" => {
            let a = [0.45, 0.3, 0.2];
            Grid::from_fn(&dims, |p| {
                let q = rel(p);
                (0..d)
                    .map(|i| (q[i] / (a[i] * n[i] as f64)).powi(2))
                    .sum::<f64>()
                    <= 1.0
            })?
        }
        "torus" => {
            let (big, small) = (0.3 * m, 0.12 * m);
            Grid::from_fn(&dims, |p| {
                let q = rel(p);
                let ring = (q[0] * q[0] + q[1] * q[1]).sqrt() - big;
                ring * ring + q[2] * q[2] <= small * small
            })?
        }
        "box" => {
            let margin = n.map(|k| {
                if k >= 3 {
                    ((k as f64 * 0.1).round() as usize).max(1)
                } else {
                    0
                }
            });
            Grid::from_fn(&dims, |p| {
                (0..d).all(|i| p[i] >= margin[i] && p[i] + margin[i] < n[i])
            })?
        }
        _ => {
            let balls = random_balls(n, d, m, seed);
            Grid::from_fn(&dims, |p| {
                balls.iter().any(|(ctr, r2)| {
                    (0..d).map(|i| (p[i] as f64 - ctr[i]).powi(2)).sum::<f64>() <= *r2
                })
            })?
        }
    };
    if grid.count() == 0 {
        return Err(invalid(
            spec,
            "the shape has no voxel at this size; use a larger size",
        ));
    }
    Ok(grid)
}

/// `NBALLS` balls `(centre, r²)` inside the grid, from a SplitMix64 stream seeded by `seed`.
fn random_balls(n: [usize; 3], d: usize, m: f64, seed: u64) -> Vec<([f64; 3], f64)> {
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..NBALLS)
        .map(|_| {
            let r = m * (0.08 + 0.12 * next());
            let mut ctr = [0.0; 3];
            for i in 0..d {
                let hi = n[i] as f64 - 1.0;
                let (lo, up) = if hi >= 2.0 * r {
                    (r, hi - r)
                } else {
                    (hi / 2.0, hi / 2.0)
                };
                ctr[i] = lo + (up - lo) * next();
            }
            (ctr, r * r)
        })
        .collect()
}

fn norm2(q: [f64; 3]) -> f64 {
    q[0] * q[0] + q[1] * q[1] + q[2] * q[2]
}

/// Parses `N`, `AxB` or `AxBxC`; a single `N` means `cube_axes` equal extents.
fn parse_size(spec: &str, s: &str, cube_axes: usize) -> Result<Vec<usize>> {
    let fields: Vec<&str> = s.trim().split(['x', 'X']).collect();
    if fields.len() > 3 {
        return Err(invalid(spec, &format!("size '{s}' has more than 3 axes")));
    }
    let mut dims = Vec::with_capacity(3);
    for f in &fields {
        let v = f
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&v| v > 0)
            .ok_or_else(|| {
                invalid(
                    spec,
                    &format!("size '{s}' is not N, AxB or AxBxC with positive integers"),
                )
            })?;
        dims.push(v);
    }
    if dims.len() == 1 {
        dims = vec![dims[0]; cube_axes];
    }
    Ok(dims)
}

fn invalid(spec: &str, msg: &str) -> Error {
    Error::Invalid(format!(
        "shape '{spec}': {msg} (shapes: {}; spec NAME:SIZE with SIZE = N, AxB or AxBxC, e.g. ball:64, disk:128x96, balls:64:7)",
        shape_names().join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shape_builds() {
        for name in shape_names() {
            let size = if matches!(*name, "disk" | "ring") {
                "40x30"
            } else {
                "24x20x16"
            };
            let g = parse_shape(&format!("{name}:{size}")).unwrap();
            assert!(g.count() > 0 && g.count() < g.len(), "{name}");
        }
        assert_eq!(parse_shape("ball").unwrap().dims(), &[64, 64, 64]);
        assert_eq!(parse_shape("disk:9").unwrap().dims(), &[9, 9]);
        assert_eq!(parse_shape("ball:9x7").unwrap().dims(), &[9, 7]);
    }

    #[test]
    fn ball_is_symmetric_and_box_exact() {
        let g = parse_shape("ball:21").unwrap();
        let d = g.dims3();
        for i in 0..g.len() {
            let [x, y, z] = g.coords(i);
            assert_eq!(g.get(i), g.get(g.index([d[0] - 1 - x, y, z])));
            assert_eq!(g.get(i), g.get(g.index([y, x, z])));
        }
        assert_eq!(parse_shape("box:10").unwrap().count(), 8 * 8 * 8);
    }

    #[test]
    fn balls_reproducible() {
        let a = parse_shape("balls:32").unwrap();
        assert_eq!(a, parse_shape("balls:32").unwrap());
        assert_eq!(a, parse_shape(&format!("balls:32:{DEFAULT_SEED}")).unwrap());
        assert_ne!(a, parse_shape("balls:32:1").unwrap());
    }

    #[test]
    fn bad_specs() {
        for spec in [
            "blob:10",
            "ball:0",
            "ball:ax3",
            "torus:10x10",
            "disk:4x4x4",
            "ball:8:1",
            "ball:1x2x3x4",
            "ball:5000",
            "ring:1",
        ] {
            match parse_shape(spec) {
                Err(Error::Invalid(m)) => assert!(m.contains("ellipsoid, torus"), "{spec}: {m}"),
                other => panic!("{spec}: {other:?}"),
            }
        }
    }
}
