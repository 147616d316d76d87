//! Solid voxelization of triangle meshes.
//!
//! The grid covers the mesh's bounding box plus a one-voxel margin; voxel `i` has its centre
//! at `origin + voxel_size · i`. A voxel is inside when its centre is, decided along a ray
//! along +x through each row of centres:
//! - closed, consistently oriented meshes: the signed count of crossings (non-zero winding),
//!   which is the ray parity for a simple closed surface and keeps the overlaps of a union of
//!   closed parts (e.g. capsules) inside;
//! - other closed meshes: the parity of the crossings;
//! - meshes that are not watertight (edges used by an odd number of triangles): a majority
//!   vote of the parities along x, y and z, with a warning.
//!
//! Ties are exact: a centre on an edge or vertex of the projection counts for the triangle
//! that a fixed infinitesimal shift of the centre enters (edge functions computed with a
//! canonical endpoint order), so a watertight mesh is crossed exactly once per sheet.
//! `conservative` adds every voxel whose closed cube touches a triangle (separating axes).
use super::Mesh;
use crate::error::{Error, Result};
use crate::export::World;
use crate::volume::{check_dims, Grid};
use std::collections::HashMap;

/// Options of [`voxelize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoxelizeOptions {
    /// Voxels along the longest side of the bounding box (when `voxel_size` is not given).
    pub resolution: usize,
    /// Voxel edge length in mesh units; overrides `resolution`.
    pub voxel_size: Option<f64>,
    /// Also mark every voxel whose cube touches a triangle.
    pub conservative: bool,
}

impl Default for VoxelizeOptions {
    fn default() -> Self {
        VoxelizeOptions {
            resolution: 64,
            voxel_size: None,
            conservative: false,
        }
    }
}

/// A voxelized mesh.
#[derive(Clone, Debug)]
pub struct Voxelized {
    /// The object (3-D).
    pub grid: Grid,
    /// Voxel-index space → mesh coordinates.
    pub world: World,
    /// Edges used by an odd number of triangles (0 for a closed mesh).
    pub boundary_edges: usize,
}

/// Whether every edge is used as often in one direction as in the other (consistently
/// oriented closed surfaces, unions of them included).
pub fn consistently_oriented(mesh: &Mesh) -> bool {
    let mut count: HashMap<(u32, u32), i64> = HashMap::new();
    for t in &mesh.triangles {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *count.entry((a.min(b), a.max(b))).or_insert(0) += if a < b { 1 } else { -1 };
        }
    }
    count.values().all(|&c| c == 0)
}

/// Number of edges used by an odd number of triangles (degenerate triangles ignored).
pub fn boundary_edges(mesh: &Mesh) -> usize {
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &mesh.triangles {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    count.values().filter(|&&c| c % 2 == 1).count()
}

/// Voxelizes `mesh` (see the module docs); `warn` hears the non-watertight warning.
pub fn voxelize(
    mesh: &Mesh,
    opts: &VoxelizeOptions,
    warn: &mut dyn FnMut(&str),
) -> Result<Voxelized> {
    let nv = mesh.vertices.len();
    if mesh.triangles.is_empty() {
        return Err(Error::Invalid("the mesh has no faces".into()));
    }
    if mesh.triangles.iter().flatten().any(|&i| i as usize >= nv) {
        return Err(Error::Invalid("a triangle index is out of range".into()));
    }
    if mesh.vertices.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::Invalid("a vertex coordinate is not finite".into()));
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for t in &mesh.triangles {
        for &i in t {
            let v = mesh.vertices[i as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
    }
    let ext: Vec<f64> = (0..3).map(|a| hi[a] - lo[a]).collect();
    let longest = ext.iter().cloned().fold(0.0, f64::max);
    let h = match opts.voxel_size {
        Some(s) if s.is_finite() && s > 0.0 => s,
        Some(s) => {
            return Err(Error::Invalid(format!(
                "VoxelizeOptions::voxel_size {s}: expected a positive number"
            )))
        }
        None => {
            if opts.resolution == 0 {
                return Err(Error::Invalid(
                    "VoxelizeOptions::resolution 0: expected at least 1 voxel".into(),
                ));
            }
            if longest <= 0.0 {
                return Err(Error::Invalid(
                    "the mesh is a single point: give VoxelizeOptions::voxel_size".into(),
                ));
            }
            longest / opts.resolution as f64
        }
    };
    // n voxels over each extent (centred), plus one voxel of margin on each side.
    let mut dims = [0usize; 3];
    let mut origin = [0.0; 3];
    for a in 0..3 {
        let n = (ext[a] / h).ceil().max(1.0);
        if n > 1e6 {
            return Err(Error::Invalid(format!(
                "the mesh spans {n} voxels along axis {a}: use a larger VoxelizeOptions::voxel_size or smaller VoxelizeOptions::resolution"
            )));
        }
        let n = n as usize;
        let pad = (n as f64 * h - ext[a]) / 2.0;
        origin[a] = lo[a] - pad + h / 2.0 - h;
        dims[a] = n + 2;
    }
    check_dims(&dims)?;
    let world = World {
        origin,
        voxel_size: h,
    };
    // Vertices in voxel-index space: centres at integers.
    let q: Vec<[f64; 3]> = mesh
        .vertices
        .iter()
        .map(|v| {
            [
                (v[0] - origin[0]) / h,
                (v[1] - origin[1]) / h,
                (v[2] - origin[2]) / h,
            ]
        })
        .collect();
    let tris: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .copied()
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    let open = boundary_edges(mesh);
    let winding = open == 0 && consistently_oriented(mesh);
    let n = dims[0] * dims[1] * dims[2];
    // The grid and the builds after it, checked before the grid is taken.
    crate::limits::check_host(
        &format!("voxelizing at {}x{}x{} voxels", dims[0], dims[1], dims[2]),
        n as u64,
    )?;
    let mut data = Vec::new();
    data.try_reserve_exact(n).map_err(|_| {
        Error::Memory(format!(
            "voxelizing at {}x{}x{} voxels needs {n} bytes",
            dims[0], dims[1], dims[2]
        ))
    })?;
    data.resize(n, 0u8);
    if open == 0 {
        let px = parity(&q, &tris, dims, 0, winding);
        for (d, p) in data.iter_mut().zip(px) {
            *d = p as u8;
        }
    } else {
        warn(&format!(
            "mesh is not watertight ({open} boundary edges): using a 3-axis parity vote"
        ));
        let p: Vec<Vec<bool>> = (0..3).map(|a| parity(&q, &tris, dims, a, false)).collect();
        for i in 0..n {
            data[i] = ((p[0][i] as u8 + p[1][i] as u8 + p[2][i] as u8) >= 2) as u8;
        }
    }
    if opts.conservative {
        for t in &tris {
            mark_touched(
                &mut data,
                dims,
                [q[t[0] as usize], q[t[1] as usize], q[t[2] as usize]],
            );
        }
    }
    let grid = Grid::from_data(&dims, data)?;
    Ok(Voxelized {
        grid,
        world,
        boundary_edges: open,
    })
}

/// Exact orientation with a canonical endpoint order so that a shared edge gives exactly
/// opposite values to its two triangles: `orient(p, q, x)` = cross(q − p, x − p).
fn edge(p: [f64; 2], q: [f64; 2], x: [f64; 2]) -> f64 {
    let swap = (q[0], q[1]) < (p[0], p[1]);
    let (a, b) = if swap { (q, p) } else { (p, q) };
    let v = (b[0] - a[0]) * (x[1] - a[1]) - (b[1] - a[1]) * (x[0] - a[0]);
    if swap {
        -v
    } else {
        v
    }
}

/// Whether a zero edge value counts as inside: the point shifted by (−δ, 1), δ → 0+, is on the
/// left of p → q.
fn tie_inside(p: [f64; 2], q: [f64; 2]) -> bool {
    let dx = q[0] - p[0];
    let dy = q[1] - p[1];
    // cross(q − p, (−δ, 1)) = dx + δ·dy
    dx > 0.0 || (dx == 0.0 && dy > 0.0)
}

/// Inside/outside of every voxel centre by the crossings along `axis`: their parity, or with
/// `winding` their signed count (non-zero winding: overlapping closed parts stay inside).
fn parity(
    q: &[[f64; 3]],
    tris: &[[u32; 3]],
    dims: [usize; 3],
    axis: usize,
    winding: bool,
) -> Vec<bool> {
    let (u, v) = match axis {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let (nu, nv, na) = (dims[u], dims[v], dims[axis]);
    // Bin the triangles by the rows (u, v) their projected bounding box covers.
    let mut rows: Vec<Vec<u32>> = vec![Vec::new(); nu * nv];
    for (ti, t) in tris.iter().enumerate() {
        let p = t.map(|i| q[i as usize]);
        let umin = p
            .iter()
            .map(|x| x[u])
            .fold(f64::INFINITY, f64::min)
            .ceil()
            .max(0.0);
        let umax = p
            .iter()
            .map(|x| x[u])
            .fold(f64::NEG_INFINITY, f64::max)
            .floor()
            .min(nu as f64 - 1.0);
        let vmin = p
            .iter()
            .map(|x| x[v])
            .fold(f64::INFINITY, f64::min)
            .ceil()
            .max(0.0);
        let vmax = p
            .iter()
            .map(|x| x[v])
            .fold(f64::NEG_INFINITY, f64::max)
            .floor()
            .min(nv as f64 - 1.0);
        if umin > umax || vmin > vmax {
            continue;
        }
        for j in umin as usize..=umax as usize {
            for k in vmin as usize..=vmax as usize {
                rows[j + nu * k].push(ti as u32);
            }
        }
    }
    let mut out = vec![false; dims[0] * dims[1] * dims[2]];
    let mut hits: Vec<(f64, i32)> = Vec::new();
    for k in 0..nv {
        for j in 0..nu {
            hits.clear();
            let x = [j as f64, k as f64];
            for &ti in &rows[j + nu * k] {
                let t = tris[ti as usize];
                let p3 = t.map(|i| q[i as usize]);
                let mut p = p3.map(|w| [w[u], w[v]]);
                let mut a = p3.map(|w| w[axis]);
                // Counter-clockwise in (u, v); skip triangles parallel to the ray.
                let area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1])
                    - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
                if area == 0.0 {
                    continue;
                }
                let sign = if area < 0.0 {
                    p.swap(1, 2);
                    a.swap(1, 2);
                    -1
                } else {
                    1
                };
                let w0 = edge(p[1], p[2], x);
                let w1 = edge(p[2], p[0], x);
                let w2 = edge(p[0], p[1], x);
                let ok =
                    |w: f64, s: [f64; 2], e: [f64; 2]| w > 0.0 || (w == 0.0 && tie_inside(s, e));
                if ok(w0, p[1], p[2]) && ok(w1, p[2], p[0]) && ok(w2, p[0], p[1]) {
                    let s = w0 + w1 + w2;
                    if s > 0.0 {
                        hits.push(((w0 * a[0] + w1 * a[1] + w2 * a[2]) / s, sign));
                    }
                }
            }
            if hits.is_empty() {
                continue;
            }
            hits.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (mut h, mut wind) = (0, 0i32);
            for i in 0..na {
                let xi = i as f64;
                while h < hits.len() && hits[h].0 < xi {
                    wind += hits[h].1;
                    h += 1;
                }
                if (winding && wind != 0) || (!winding && h % 2 == 1) {
                    let mut c = [0usize; 3];
                    c[axis] = i;
                    c[u] = j;
                    c[v] = k;
                    out[c[0] + dims[0] * (c[1] + dims[1] * c[2])] = true;
                }
            }
        }
    }
    out
}

/// Marks every voxel whose cube (centre at integers, half-size ½) overlaps triangle `t`
/// (separating-axis test of Akenine-Möller).
fn mark_touched(data: &mut [u8], dims: [usize; 3], t: [[f64; 3]; 3]) {
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    for a in 0..3 {
        let mn = t.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
        let mx = t.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max);
        let l = (mn - 0.5).ceil().max(0.0);
        let h = (mx + 0.5).floor().min(dims[a] as f64 - 1.0);
        if l > h {
            return;
        }
        lo[a] = l as usize;
        hi[a] = h as usize;
    }
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                let c = [x as f64, y as f64, z as f64];
                if tri_box_overlap(c, 0.5, &t) {
                    data[x + dims[0] * (y + dims[1] * z)] = 1;
                }
            }
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Whether the cube of centre `c` and half-size `h` overlaps triangle `t` (closed sets).
pub(crate) fn tri_box_overlap(c: [f64; 3], h: f64, t: &[[f64; 3]; 3]) -> bool {
    let v = [sub(t[0], c), sub(t[1], c), sub(t[2], c)];
    let e = [sub(v[1], v[0]), sub(v[2], v[1]), sub(v[0], v[2])];
    let sep = |axis: [f64; 3]| -> bool {
        let r = h * (axis[0].abs() + axis[1].abs() + axis[2].abs());
        let p = v.map(|w| dot(w, axis));
        let mn = p.iter().cloned().fold(f64::INFINITY, f64::min);
        let mx = p.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        mn > r || mx < -r
    };
    // The 9 edge × box-axis cross products, the 3 box axes, the triangle normal.
    let units = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for ei in e {
        for u in units {
            if sep(cross(ei, u)) {
                return false;
            }
        }
    }
    for u in units {
        if sep(u) {
            return false;
        }
    }
    !sep(cross(e[0], e[1]))
}
