//! One level's spheres as polyhedra in a Wavefront `.obj` (for MeshLab, Blender). Every
//! polyhedron *contains* its sphere (it is scaled so that each face plane is at least the
//! radius from the centre, with a margin that absorbs the printed rounding), so what a viewer
//! shows bounds what the tree bounds. Coordinates are printed with just enough decimals (a
//! hundred-thousandth of the smallest radius), which keeps files small.
use super::{io_err, WorldSphere};
use crate::error::Result;
use std::io::Write;
use std::path::Path;

/// Latitude bands of each UV sphere.
pub const STACKS: usize = 8;
/// Longitude segments of each UV sphere.
pub const SLICES: usize = 12;

/// Default subdivisions of the icosahedron of [`write_obj_detail`] (80 faces per sphere).
pub const DEFAULT_DETAIL: usize = 1;
/// Relative margin of the printed polyhedra over the exact circumscribed ones.
const MARGIN: f64 = 1e-4;

/// Decimals that print every coordinate within `MARGIN / 20` of the smallest radius.
fn decimals(spheres: &[WorldSphere]) -> usize {
    let rmin = spheres
        .iter()
        .map(|s| s.radius)
        .filter(|r| *r > 0.0)
        .fold(f64::INFINITY, f64::min);
    if !rmin.is_finite() {
        return 6;
    }
    ((-(rmin * MARGIN / 20.0).log10()).ceil().max(0.0) as usize).min(15)
}

fn fmt(v: f64, d: usize) -> String {
    let s = format!("{v:.d$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// Writes every sphere as a geodesic polyhedron with `detail` subdivisions of the icosahedron
/// (0: 20 faces, 1: 80, 2: 320, 3: 1280), one `o sphere_i` object each, outward triangles,
/// each containing its sphere; `path` names the file in errors.
pub fn write_obj_detail(
    w: &mut dyn Write,
    path: &Path,
    spheres: &[WorldSphere],
    detail: usize,
) -> Result<()> {
    if detail > 4 {
        return Err(crate::error::Error::Invalid(format!(
            "--obj-detail {detail}: expected 0 to 4"
        )));
    }
    let (v, f, dmin) = crate::mesh::polyhedra::geodesic(detail);
    let d = decimals(spheres);
    let mut s = String::with_capacity(spheres.len() * (v.len() * 30 + f.len() * 16) + 64);
    s.push_str(&format!(
        "# hdma sphere-tree level: {} spheres as geodesic polyhedra ({} faces each) that contain them\n",
        spheres.len(),
        f.len()
    ));
    // A sphere of radius 0 (a leaf of one voxel) gets the smallest positive radius of the
    // level: a polyhedron that holds its point and that the printed digits resolve.
    let rmin = spheres
        .iter()
        .map(|s| s.radius)
        .filter(|r| *r > 0.0)
        .fold(f64::INFINITY, f64::min);
    let rmin = if rmin.is_finite() { rmin } else { 1e-3 };
    for (i, sp) in spheres.iter().enumerate() {
        let base = 1 + i * v.len();
        let r = if sp.radius > 0.0 { sp.radius } else { rmin };
        let k = r / dmin * (1.0 + MARGIN);
        s.push_str(&format!("o sphere_{i}\n"));
        for p in &v {
            s.push_str(&format!(
                "v {} {} {}\n",
                fmt(sp.center[0] + k * p[0], d),
                fmt(sp.center[1] + k * p[1], d),
                fmt(sp.center[2] + k * p[2], d)
            ));
        }
        for t in &f {
            s.push_str(&format!(
                "f {} {} {}\n",
                base + t[0] as usize,
                base + t[1] as usize,
                base + t[2] as usize
            ));
        }
    }
    w.write_all(s.as_bytes()).map_err(io_err(path))
}

/// Writes every sphere as a UV sphere (`STACKS` × `SLICES`, one `o sphere_i` object each,
/// outward triangles) that contains it; `path` names the file in errors.
pub fn write_obj(w: &mut dyn Write, path: &Path, spheres: &[WorldSphere]) -> Result<()> {
    let mut s = String::with_capacity(spheres.len() * 4000 + 64);
    s.push_str("# hdma sphere-tree level: UV spheres that contain the spheres\n");
    let per = 2 + (STACKS - 1) * SLICES;
    // The UV polyhedron with vertices on the unit sphere is convex; its nearest face planes
    // (the polar caps' and the bands') are at least cos(π/STACKS)·cos(π/SLICES) from the
    // centre, so scaling by the inverse contains the sphere.
    let grow = 1.0
        / ((std::f64::consts::PI / STACKS as f64).cos()
            * (std::f64::consts::PI / SLICES as f64).cos())
        * (1.0 + MARGIN);
    let dd = decimals(spheres);
    for (i, sp) in spheres.iter().enumerate() {
        let base = 1 + i * per;
        let [cx, cy, cz] = sp.center;
        let r = sp.radius * grow;
        s.push_str(&format!("o sphere_{i}\n"));
        let v3 =
            |x: f64, y: f64, z: f64| format!("v {} {} {}\n", fmt(x, dd), fmt(y, dd), fmt(z, dd));
        s.push_str(&v3(cx, cy, cz + r));
        for a in 1..STACKS {
            let th = std::f64::consts::PI * a as f64 / STACKS as f64;
            for b in 0..SLICES {
                let ph = 2.0 * std::f64::consts::PI * b as f64 / SLICES as f64;
                s.push_str(&v3(
                    cx + r * th.sin() * ph.cos(),
                    cy + r * th.sin() * ph.sin(),
                    cz + r * th.cos(),
                ));
            }
        }
        s.push_str(&v3(cx, cy, cz - r));
        let ring = |a: usize, b: usize| base + 1 + (a - 1) * SLICES + (b % SLICES);
        let south = base + per - 1;
        for b in 0..SLICES {
            s.push_str(&format!("f {} {} {}\n", base, ring(1, b), ring(1, b + 1)));
        }
        for a in 1..STACKS - 1 {
            for b in 0..SLICES {
                let (p, q, r2, t) = (
                    ring(a, b),
                    ring(a + 1, b),
                    ring(a + 1, b + 1),
                    ring(a, b + 1),
                );
                s.push_str(&format!("f {p} {q} {r2}\nf {p} {r2} {t}\n"));
            }
        }
        for b in 0..SLICES {
            s.push_str(&format!(
                "f {} {} {}\n",
                ring(STACKS - 1, b),
                south,
                ring(STACKS - 1, b + 1)
            ));
        }
    }
    w.write_all(s.as_bytes()).map_err(io_err(path))
}
