//! One level's spheres as UV-sphere meshes in a Wavefront `.obj` (for MeshLab, Blender).
use super::{io_err, WorldSphere};
use crate::error::Result;
use std::io::Write;
use std::path::Path;

/// Latitude bands of each UV sphere.
pub const STACKS: usize = 8;
/// Longitude segments of each UV sphere.
pub const SLICES: usize = 12;

/// Writes every sphere as a UV sphere (`STACKS` × `SLICES`, one `o sphere_i` object each,
/// outward triangles); `path` names the file in errors.
pub fn write_obj(w: &mut dyn Write, path: &Path, spheres: &[WorldSphere]) -> Result<()> {
    let mut s = String::with_capacity(spheres.len() * 4000 + 64);
    s.push_str("# hdma sphere-tree level: UV spheres\n");
    let per = 2 + (STACKS - 1) * SLICES;
    for (i, sp) in spheres.iter().enumerate() {
        let base = 1 + i * per;
        let [cx, cy, cz] = sp.center;
        let r = sp.radius;
        s.push_str(&format!("o sphere_{i}\n"));
        s.push_str(&format!("v {} {} {}\n", cx, cy, cz + r));
        for a in 1..STACKS {
            let th = std::f64::consts::PI * a as f64 / STACKS as f64;
            for b in 0..SLICES {
                let ph = 2.0 * std::f64::consts::PI * b as f64 / SLICES as f64;
                s.push_str(&format!(
                    "v {} {} {}\n",
                    cx + r * th.sin() * ph.cos(),
                    cy + r * th.sin() * ph.sin(),
                    cz + r * th.cos()
                ));
            }
        }
        s.push_str(&format!("v {} {} {}\n", cx, cy, cz - r));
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
