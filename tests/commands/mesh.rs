//! Mesh input: readers (obj, stl ASCII/binary, off, ply ASCII/binary), solid voxelization
//! (parity / winding, the 3-axis vote of open meshes, conservative), and the whole path mesh →
//! grid → tree → exports in the mesh's own units.
use crate::common::hdma;
use hdma::backend::CpuBackend;
use hdma::export::{self, World};
use hdma::mesh::{self, read_mesh, voxelize, Mesh, VoxelizeOptions, Voxelized};
use hdma::tree::{build, BuildOptions};
use hdma::volume::Grid;
use std::f64::consts::PI;
use std::path::Path;

/// A closed tube of radius `r` around the closed curve `c(t)`, t ∈ [0, 1), outward faces.
fn tube(c: impl Fn(f64) -> [f64; 3], r: f64, n: usize, m: usize) -> Mesh {
    let mut mesh = Mesh::default();
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let norm = |a: [f64; 3]| {
        let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        [a[0] / l, a[1] / l, a[2] / l]
    };
    for i in 0..n {
        let t = i as f64 / n as f64;
        let p = c(t);
        let tan = norm(sub(c(t + 1e-4), c(t - 1e-4)));
        let mut up = [0.0, 0.0, 1.0];
        if tan[2].abs() > 0.9 {
            up = [1.0, 0.0, 0.0];
        }
        let b = norm(cross(tan, up));
        let nn = cross(b, tan);
        for j in 0..m {
            let a = 2.0 * PI * j as f64 / m as f64;
            let (s, co) = a.sin_cos();
            mesh.vertices.push([
                p[0] + r * (co * nn[0] + s * b[0]),
                p[1] + r * (co * nn[1] + s * b[1]),
                p[2] + r * (co * nn[2] + s * b[2]),
            ]);
        }
    }
    let id = |i: usize, j: usize| ((i % n) * m + (j % m)) as u32;
    for i in 0..n {
        for j in 0..m {
            mesh.triangles
                .push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            mesh.triangles
                .push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    mesh
}

/// A (2, 3) torus knot tube.
fn torus_knot() -> Mesh {
    tube(
        |t| {
            let a = 2.0 * PI * t;
            let r = 2.0 + (3.0 * a).cos();
            [r * (2.0 * a).cos(), r * (2.0 * a).sin(), -(3.0 * a).sin()]
        },
        0.45,
        240,
        16,
    )
}

/// A 4 × 4 × 2 box with a 1 × 1 square hole through it along z (genus 1, closed).
fn box_with_hole() -> Mesh {
    let outer = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]];
    let inner = [[1.5, 1.5], [2.5, 1.5], [2.5, 2.5], [1.5, 2.5]];
    let mut m = Mesh::default();
    // 0..4 outer bottom, 4..8 inner bottom, 8..12 outer top, 12..16 inner top.
    for z in [0.0, 2.0] {
        for p in outer.iter().chain(&inner) {
            m.vertices.push([p[0], p[1], z]);
        }
    }
    let (ob, ib, ot, it) = (0u32, 4u32, 8u32, 12u32);
    for i in 0..4u32 {
        let j = (i + 1) % 4;
        // top (normal +z) and bottom (normal −z) trapezoids
        m.triangles.push([ot + i, ot + j, it + j]);
        m.triangles.push([ot + i, it + j, it + i]);
        m.triangles.push([ob + i, ib + j, ob + j]);
        m.triangles.push([ob + i, ib + i, ib + j]);
        // outer wall (outward) and inner wall (towards the hole)
        m.triangles.push([ob + i, ob + j, ot + j]);
        m.triangles.push([ob + i, ot + j, ot + i]);
        m.triangles.push([ib + i, it + j, ib + j]);
        m.triangles.push([ib + i, it + i, it + j]);
    }
    m
}

fn inside_box_with_hole(p: [f64; 3]) -> Option<bool> {
    let e = 1e-6;
    let near = |v: f64, a: f64| (v - a).abs() < e;
    if [p[0], p[1]]
        .iter()
        .any(|&v| near(v, 0.0) || near(v, 4.0) || near(v, 1.5) || near(v, 2.5))
        || near(p[2], 0.0)
        || near(p[2], 2.0)
    {
        return None; // on a face plane: either answer is fine
    }
    let in_outer = p[0] > 0.0 && p[0] < 4.0 && p[1] > 0.0 && p[1] < 4.0 && p[2] > 0.0 && p[2] < 2.0;
    let in_hole = p[0] > 1.5 && p[0] < 2.5 && p[1] > 1.5 && p[1] < 2.5;
    Some(in_outer && !in_hole)
}

/// A UV sphere (closed, outward).
fn uv_sphere(c: [f64; 3], r: f64, stacks: usize, slices: usize) -> Mesh {
    let mut m = Mesh::default();
    m.vertices.push([c[0], c[1], c[2] + r]);
    for a in 1..stacks {
        let th = PI * a as f64 / stacks as f64;
        for b in 0..slices {
            let ph = 2.0 * PI * b as f64 / slices as f64;
            m.vertices.push([
                c[0] + r * th.sin() * ph.cos(),
                c[1] + r * th.sin() * ph.sin(),
                c[2] + r * th.cos(),
            ]);
        }
    }
    m.vertices.push([c[0], c[1], c[2] - r]);
    let ring = |a: usize, b: usize| (1 + (a - 1) * slices + b % slices) as u32;
    let s = (m.vertices.len() - 1) as u32;
    for b in 0..slices {
        m.triangles.push([0, ring(1, b), ring(1, b + 1)]);
        m.triangles
            .push([ring(stacks - 1, b), s, ring(stacks - 1, b + 1)]);
    }
    for a in 1..stacks - 1 {
        for b in 0..slices {
            m.triangles
                .push([ring(a, b), ring(a + 1, b), ring(a + 1, b + 1)]);
            m.triangles
                .push([ring(a, b), ring(a + 1, b + 1), ring(a, b + 1)]);
        }
    }
    m
}

/// A closed capsule from `a` to `b` (a tube with two hemispherical caps, as one surface):
/// built as the union-friendly UV sphere stretched along the segment.
fn capsule(a: [f64; 3], b: [f64; 3], r: f64) -> Mesh {
    // A UV sphere around the origin along z, its upper half moved by |b − a|, then rotated.
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let w = [d[0] / len, d[1] / len, d[2] / len];
    let helper = if w[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let u = cross(helper, w);
    let ul = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let u = [u[0] / ul, u[1] / ul, u[2] / ul];
    let v = cross(w, u);
    uv_sphere([0.0; 3], r, 12, 16).map(|p| {
        let z = if p[2] > 0.0 { p[2] + len } else { p[2] };
        [
            a[0] + p[0] * u[0] + p[1] * v[0] + z * w[0],
            a[1] + p[0] * u[1] + p[1] * v[1] + z * w[1],
            a[2] + p[0] * u[2] + p[1] * v[2] + z * w[2],
        ]
    })
}

fn union(parts: &[Mesh]) -> Mesh {
    let mut m = Mesh::default();
    for p in parts {
        let base = m.vertices.len() as u32;
        m.vertices.extend_from_slice(&p.vertices);
        m.triangles
            .extend(p.triangles.iter().map(|t| t.map(|i| i + base)));
    }
    m
}

/// A robot-link-like shape: three overlapping capsules (an L with a spur).
fn robot_link() -> Mesh {
    union(&[
        capsule([0.0, 0.0, 0.0], [4.0, 0.0, 0.0], 0.8),
        capsule([4.0, 0.0, 0.0], [4.0, 3.0, 1.0], 0.6),
        capsule([1.0, 0.0, 0.0], [1.0, -1.0, 2.0], 0.5),
    ])
}

fn vox(m: &Mesh, res: usize) -> (Voxelized, Vec<String>) {
    let mut warnings = Vec::new();
    let v = voxelize(
        m,
        &VoxelizeOptions {
            resolution: res,
            ..Default::default()
        },
        &mut |w| warnings.push(w.to_string()),
    )
    .unwrap();
    (v, warnings)
}

fn world_center(v: &Voxelized, i: usize) -> [f64; 3] {
    let c = v.grid.coords(i);
    v.world.point(&[c[0] as f64, c[1] as f64, c[2] as f64])
}

/// Build (CPU), verify (G1–G3) against the grid, and return the tree.
fn build_verified(grid: &Grid) -> hdma::tree::SphereTree {
    let (tree, _) = build(&mut CpuBackend, grid, &BuildOptions::default(), &mut |_| {}).unwrap();
    let rep = hdma::verify::verify(&tree, grid);
    assert!(rep.ok(), "verify: {:?}", rep.problems);
    assert!(rep.levels.iter().all(|l| l.uncovered == 0));
    tree
}

#[test]
fn torus_knot_voxelizes_builds_and_verifies() {
    let m = torus_knot();
    assert_eq!(mesh::boundary_edges(&m), 0);
    assert!(mesh::consistently_oriented(&m));
    let (v, warnings) = vox(&m, 48);
    assert!(warnings.is_empty());
    assert_eq!(v.grid.dims().iter().max(), Some(&50)); // 48 + margin
                                                       // Every voxel centre well inside the tube is in, well outside is out.
    let curve = |t: f64| {
        let a = 2.0 * PI * t;
        let r = 2.0 + (3.0 * a).cos();
        [r * (2.0 * a).cos(), r * (2.0 * a).sin(), -(3.0 * a).sin()]
    };
    let samples: Vec<[f64; 3]> = (0..4000).map(|i| curve(i as f64 / 4000.0)).collect();
    let mut checked = 0;
    for i in 0..v.grid.len() {
        let p = world_center(&v, i);
        let d = samples
            .iter()
            .map(|s| ((p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        if d < 0.3 {
            assert!(v.grid.get(i), "centre {p:?} at {d} from the axis is out");
            checked += 1;
        } else if d > 0.55 {
            assert!(!v.grid.get(i), "centre {p:?} at {d} from the axis is in");
        }
    }
    assert!(checked > 100);
    // The margin is empty.
    let d3 = v.grid.dims3();
    for i in 0..v.grid.len() {
        let c = v.grid.coords(i);
        if (0..3).any(|a| c[a] == 0 || c[a] == d3[a] - 1) {
            assert!(!v.grid.get(i));
        }
    }
    build_verified(&v.grid);
}

#[test]
fn box_with_hole_is_exact() {
    let m = box_with_hole();
    assert_eq!(mesh::boundary_edges(&m), 0);
    assert!(mesh::consistently_oriented(&m));
    // Resolution 16: voxel 0.25, centres fall on the face planes (the tie-breaking case) and
    // 13: generic positions.
    for res in [16usize, 13, 40] {
        let (v, _) = vox(&m, res);
        let mut n = 0;
        for i in 0..v.grid.len() {
            let p = world_center(&v, i);
            if let Some(want) = inside_box_with_hole(p) {
                assert_eq!(v.grid.get(i), want, "res {res}: centre {p:?}");
            }
            n += v.grid.get(i) as usize;
        }
        assert!(n > 0);
        // The hole goes through: the column at the centre is empty.
        let tree = build_verified(&v.grid);
        assert!(tree.levels.len() > 1);
    }
    // Inverted orientation gives the same solid.
    let flipped = Mesh {
        vertices: m.vertices.clone(),
        triangles: m.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect(),
    };
    assert_eq!(vox(&flipped, 13).0.grid, vox(&m, 13).0.grid);
}

#[test]
fn union_of_capsules_keeps_the_overlaps() {
    let m = robot_link();
    let (v, warnings) = vox(&m, 40);
    assert!(warnings.is_empty());
    // Inside the overlap of the first two capsules (around (4, 0, 0)) is in.
    let seg = |p: [f64; 3], a: [f64; 3], b: [f64; 3]| {
        let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
        let t = ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2])
            / (ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]))
            .clamp(0.0, 1.0);
        let q = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let caps = [
        ([0.0, 0.0, 0.0], [4.0, 0.0, 0.0], 0.8),
        ([4.0, 0.0, 0.0], [4.0, 3.0, 1.0], 0.6),
        ([1.0, 0.0, 0.0], [1.0, -1.0, 2.0], 0.5),
    ];
    let mut deep = 0;
    for i in 0..v.grid.len() {
        let p = world_center(&v, i);
        let margin = caps
            .iter()
            .map(|&(a, b, r)| seg(p, a, b) - r)
            .fold(f64::INFINITY, f64::min);
        if margin < -0.15 {
            assert!(v.grid.get(i), "centre {p:?} inside by {margin} is out");
            deep += 1;
        } else if margin > 0.05 {
            assert!(!v.grid.get(i), "centre {p:?} outside by {margin} is in");
        }
    }
    assert!(deep > 100);
    build_verified(&v.grid);
}

#[test]
fn open_mesh_warns_and_votes() {
    let closed = uv_sphere([0.0; 3], 5.0, 16, 24);
    let mut open = closed.clone();
    // Punch a hole: drop 6 triangles near the equator.
    let k = open.triangles.len() / 2;
    open.triangles.drain(k..k + 6);
    assert!(mesh::boundary_edges(&open) > 0);
    let (vc, wc) = vox(&closed, 32);
    let (vo, wo) = vox(&open, 32);
    assert!(wc.is_empty());
    assert_eq!(wo.len(), 1);
    assert!(
        wo[0].starts_with("mesh is not watertight (")
            && wo[0].ends_with("boundary edges): using a 3-axis parity vote"),
        "{}",
        wo[0]
    );
    // Nearly the same solid as the closed sphere (a hole does not empty the rows through it).
    let (a, b) = (vc.grid.count() as i64, vo.grid.count() as i64);
    let diff = vc
        .grid
        .data()
        .iter()
        .zip(vo.grid.data())
        .filter(|(x, y)| x != y)
        .count() as i64;
    assert!(diff * 50 < a, "{diff} voxels differ out of {a} ({b})");
    build_verified(&vo.grid);
}

#[test]
fn conservative_adds_the_surface() {
    let m = torus_knot();
    let (v, _) = vox(&m, 32);
    let c = voxelize(
        &m,
        &VoxelizeOptions {
            resolution: 32,
            conservative: true,
            ..Default::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(c.world, v.world);
    assert!(c.grid.count() > v.grid.count());
    for i in 0..v.grid.len() {
        assert!(!v.grid.get(i) || c.grid.get(i));
    }
    // Every vertex's voxel is taken.
    for p in &m.vertices {
        let q: Vec<usize> = (0..3)
            .map(|a| ((p[a] - c.world.origin[a]) / c.world.voxel_size).round() as usize)
            .collect();
        assert!(c.grid.get(c.grid.index([q[0], q[1], q[2]])));
    }
    // An open flat sheet has no interior but a conservative layer.
    let sheet = Mesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    let s = voxelize(
        &sheet,
        &VoxelizeOptions {
            resolution: 8,
            conservative: true,
            ..Default::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(s.grid.dims(), &[10, 10, 3]);
    // Closed cubes: the voxels whose faces touch the sheet's border count too.
    assert_eq!(s.grid.count(), 10 * 10);
    build_verified(&s.grid);
}

#[test]
fn exports_follow_a_translated_and_scaled_mesh() {
    let m = torus_knot();
    let t = |p: [f64; 3]| [100.0 + 0.01 * p[0], -50.0 + 0.01 * p[1], 7.0 + 0.01 * p[2]];
    let m2 = m.map(t);
    let (v1, _) = vox(&m, 40);
    let (v2, _) = vox(&m2, 40);
    assert_eq!(v1.grid, v2.grid, "the same grid up to the transform");
    assert!((v2.world.voxel_size - 0.01 * v1.world.voxel_size).abs() < 1e-12);
    let tree = build_verified(&v1.grid);
    let leaf = tree.levels.len() - 1;
    let s1 = export::level_spheres(&tree, leaf, &v1.world).unwrap();
    let s2 = export::level_spheres(&tree, leaf, &v2.world).unwrap();
    let h2 = v2.world.voxel_size;
    for (a, b) in s1.iter().zip(&s2) {
        let ta = t(a.center);
        let d = ((ta[0] - b.center[0]).powi(2)
            + (ta[1] - b.center[1]).powi(2)
            + (ta[2] - b.center[2]).powi(2))
        .sqrt();
        assert!(d < h2, "centre off by {d}");
        assert!((0.01 * a.radius - b.radius).abs() < h2);
    }
    // The spheres sit on the mesh, in its units: every leaf centre is inside the mesh's
    // bounding box, every root contains the whole box's centre region.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &m2.vertices {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    for s in &s2 {
        for a in 0..3 {
            assert!(s.center[a] > lo[a] - h2 && s.center[a] < hi[a] + h2);
        }
    }
    let root = export::level_spheres(&tree, 0, &v2.world).unwrap();
    for p in &m2.vertices {
        assert!(root.iter().any(|r| {
            ((p[0] - r.center[0]).powi(2)
                + (p[1] - r.center[1]).powi(2)
                + (p[2] - r.center[2]).powi(2))
            .sqrt()
                <= r.radius + 2.0 * h2
        }));
    }
    let _ = World::default();
}

// ---- readers ----

fn write_formats(m: &Mesh, dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    // OBJ with quads? Triangles, 1-based; plus negative indices for the last face.
    let mut obj = String::from("# test\no thing\n");
    for v in &m.vertices {
        obj.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2]));
    }
    obj.push_str("vn 0 0 1\nvt 0 0\n");
    let nv = m.vertices.len() as i64;
    for (k, t) in m.triangles.iter().enumerate() {
        if k % 2 == 0 {
            obj.push_str(&format!(
                "f {}/1/1 {}//1 {}\n",
                t[0] + 1,
                t[1] + 1,
                t[2] + 1
            ));
        } else {
            obj.push_str(&format!(
                "f {} {} {}\n",
                t[0] as i64 - nv,
                t[1] as i64 - nv,
                t[2] as i64 - nv
            ));
        }
    }
    let p = dir.join("m.obj");
    std::fs::write(&p, obj).unwrap();
    out.push(p);
    // ASCII STL
    let mut stl = String::from("solid m\n");
    for t in &m.triangles {
        stl.push_str("facet normal 0 0 0\nouter loop\n");
        for &i in t {
            let v = m.vertices[i as usize];
            stl.push_str(&format!(
                "vertex {} {} {}\n",
                v[0] as f32, v[1] as f32, v[2] as f32
            ));
        }
        stl.push_str("endloop\nendfacet\n");
    }
    stl.push_str("endsolid m\n");
    let p = dir.join("a.stl");
    std::fs::write(&p, stl).unwrap();
    out.push(p);
    // Binary STL
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(m.triangles.len() as u32).to_le_bytes());
    for t in &m.triangles {
        b.extend_from_slice(&[0u8; 12]);
        for &i in t {
            for a in 0..3 {
                b.extend_from_slice(&(m.vertices[i as usize][a] as f32).to_le_bytes());
            }
        }
        b.extend_from_slice(&[0u8; 2]);
    }
    let p = dir.join("b.stl");
    std::fs::write(&p, b).unwrap();
    out.push(p);
    // OFF
    let mut off = format!(
        "OFF\n# comment\n{} {} 0\n",
        m.vertices.len(),
        m.triangles.len()
    );
    for v in &m.vertices {
        off.push_str(&format!("{} {} {}\n", v[0], v[1], v[2]));
    }
    for t in &m.triangles {
        off.push_str(&format!("3 {} {} {}\n", t[0], t[1], t[2]));
    }
    let p = dir.join("m.off");
    std::fs::write(&p, off).unwrap();
    out.push(p);
    // PLY ASCII (extra vertex property, extra element)
    let mut ply = format!(
        "ply\nformat ascii 1.0\ncomment x\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face {}\nproperty list uchar int vertex_indices\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n",
        m.vertices.len(),
        m.triangles.len()
    );
    for v in &m.vertices {
        ply.push_str(&format!(
            "{} {} {} 7\n",
            v[0] as f32, v[1] as f32, v[2] as f32
        ));
    }
    for t in &m.triangles {
        ply.push_str(&format!("3 {} {} {}\n", t[0], t[1], t[2]));
    }
    ply.push_str("0 1\n");
    let p = dir.join("a.ply");
    std::fs::write(&p, ply).unwrap();
    out.push(p);
    // PLY binary little-endian (doubles, a quad split back by fan triangulation)
    let mut ply = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nelement face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        m.vertices.len(),
        m.triangles.len()
    )
    .into_bytes();
    for v in &m.vertices {
        for x in v {
            ply.extend_from_slice(&((*x as f32) as f64).to_le_bytes());
        }
    }
    for t in &m.triangles {
        ply.push(3);
        for &i in t {
            ply.extend_from_slice(&i.to_le_bytes());
        }
    }
    let p = dir.join("b.ply");
    std::fs::write(&p, ply).unwrap();
    out.push(p);
    out
}

#[test]
fn every_reader_gives_the_same_solid() {
    // f32-exact coordinates so that every format stores the same numbers.
    let m = torus_knot().map(|p| p.map(|x| x as f32 as f64));
    let dir = tempfile::tempdir().unwrap();
    let want = vox(&m, 24).0.grid;
    for p in write_formats(&m, dir.path()) {
        let r = read_mesh(&p).unwrap();
        assert_eq!(r.triangles.len(), m.triangles.len(), "{}", p.display());
        assert_eq!(mesh::boundary_edges(&r), 0, "{}", p.display());
        assert_eq!(vox(&r, 24).0.grid, want, "{}", p.display());
    }
    // Polygons are fan-triangulated.
    let p = dir.path().join("quad.obj");
    std::fs::write(
        &p,
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 3 4 5\n",
    )
    .unwrap();
    assert_eq!(
        read_mesh(&p).unwrap().triangles,
        vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]
    );
    let p = dir.path().join("quad.off");
    std::fs::write(
        &p,
        "OFF 4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 255 0 0\n",
    )
    .unwrap();
    assert_eq!(read_mesh(&p).unwrap().triangles, vec![[0, 1, 2], [0, 2, 3]]);
}

#[test]
fn malformed_meshes_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("a.obj", b"v 0 0 0\nv 1 0 0\nf 1 2 3\n".to_vec(), "out of range"),
        ("b.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n".to_vec(), "index 0"),
        ("c.obj", b"v 0 0 zero\n".to_vec(), "not a finite number"),
        ("d.obj", b"v 0 0 0\nf 1 1\n".to_vec(), "at least 3"),
        ("e.obj", b"# nothing\n".to_vec(), "no faces"),
        ("f.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -9\n".to_vec(), "out of range"),
        ("a.stl", b"garbage that is not an stl".to_vec(), "neither binary"),
        ("b.stl", b"solid x\nvertex 0 0 0\nvertex 1 0 0\n".to_vec(), "multiple of 3"),
        ("c.stl", {
            let mut b = vec![0u8; 80];
            b.extend_from_slice(&1000u32.to_le_bytes());
            b.extend_from_slice(&[0u8; 60]);
            b
        }, "neither binary"),
        ("a.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n".to_vec(), "truncated"),
        ("b.off", b"NOFF\n".to_vec(), "OFF"),
        ("c.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n".to_vec(), "out of range"),
        ("d.off", b"OFF\n99999999 1 0\n".to_vec(), "more than the file"),
        ("a.ply", b"ply\nformat ascii 1.0\nelement vertex 1\n".to_vec(), "end_header"),
        ("b.ply", b"ply\nformat binary_big_endian 1.0\nend_header\n".to_vec(), "not supported"),
        ("c.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n\x00\x00".to_vec(), "truncated"),
        ("d.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n".to_vec(), "x, y or z"),
        ("e.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n".to_vec(), "out of range"),
        ("f.ply", b"not a ply\nend_header\n".to_vec(), "magic"),
    ];
    for (name, bytes, phrase) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, &bytes).unwrap();
        let e = read_mesh(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(phrase), "{name}: {e}");
        assert_eq!(e.lines().count(), 1, "{name}: {e}");
    }
    // Voxelization limits are errors too.
    let m = box_with_hole();
    let r = voxelize(
        &m,
        &VoxelizeOptions {
            voxel_size: Some(1e-6),
            ..Default::default()
        },
        &mut |_| {},
    );
    assert!(r.is_err());
    let r = voxelize(
        &m,
        &VoxelizeOptions {
            resolution: 0,
            ..Default::default()
        },
        &mut |_| {},
    );
    assert!(r.is_err());
}

#[test]
fn cli_builds_and_verifies_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let m = box_with_hole().map(|p| [p[0] * 10.0 + 5.0, p[1] * 10.0, p[2] * 10.0 - 3.0]);
    let input = dir.path().join("frame-mesh.obj");
    std::fs::write(&input, m.to_obj()).unwrap();
    let out = dir.path().join("frame.json");
    let (i, o) = (input.to_str().unwrap(), out.to_str().unwrap());
    let r = hdma(&[
        "build",
        "--backend",
        "cpu",
        i,
        "--resolution",
        "20",
        "--out",
        o,
        "--format",
        "json",
        "--format",
        "flat",
        "--format",
        "urdf",
        "--format",
        "obj",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = hdma(&["verify", "--backend", "cpu", o, i, "--resolution", "20"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stdout));
    // The tree file records the mesh placement (voxel 2 = 40 / 20).
    let w = export::read_world(&out).unwrap();
    assert!((w.voxel_size - 2.0).abs() < 1e-12, "{w:?}");
    // Leaves in mesh units: inside the frame's box (x ∈ [5, 45], z ∈ [−3, 17]) widened by
    // one voxel (2), since the default (bounded) voxelization also takes every voxel that
    // touches the surface.
    let fl = export::flat::read_flat(&dir.path().join("frame.flat.json")).unwrap();
    assert!(!fl.is_empty());
    for s in &fl {
        assert!(
            s.origin[0] > 3.0 && s.origin[0] < 47.0 && s.origin[2] > -5.0 && s.origin[2] < 19.0
        );
        assert!(
            s.radius.is_finite() && s.radius >= 0.0,
            "radius {}",
            s.radius
        );
    }
    // Radii in mesh units: a leaf of one voxel has radius 0 (tight leaves), larger ones are
    // whole multiples of the voxel (2) or more.
    assert!(fl.iter().any(|s| s.radius >= 2.0 - 1e-9));
    // An open mesh warns on stderr.
    let mut open = uv_sphere([0.0; 3], 1.0, 8, 12);
    open.triangles.pop();
    let p = dir.path().join("open.obj");
    std::fs::write(&p, open.to_obj()).unwrap();
    let r = hdma(&[
        "build",
        "--backend",
        "cpu",
        p.to_str().unwrap(),
        "--resolution",
        "16",
    ]);
    assert!(r.status.success());
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        e.contains(
            "open.obj: mesh is not watertight (3 boundary edges): using a 3-axis parity vote"
        ),
        "{e}"
    );
    // A malformed mesh is one line naming the file, exit 2.
    let p = dir.path().join("bad.stl");
    std::fs::write(&p, b"nope").unwrap();
    let r = hdma(&["build", "--backend", "cpu", p.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        e.starts_with("hdma: error: ") && e.contains("bad.stl") && e.lines().count() == 1,
        "{e}"
    );
}
