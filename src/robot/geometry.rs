//! Collision geometry of a link as one triangle mesh in the link frame: meshes scaled and
//! placed by their `<origin>`, primitives as polyhedra that *contain* them (circumscribed), so
//! that bounding the polyhedron bounds the primitive.
use super::urdf::Pose;
use crate::mesh::Mesh;

/// Segments around a cylinder's axis.
pub const CYLINDER_SEGMENTS: usize = 32;
/// Subdivisions of the icosahedron of a sphere.
pub const SPHERE_SUBDIVISIONS: usize = 2;

/// The rotation of URDF's `rpy` (fixed axes x, y, z: R = Rz(y)·Ry(p)·Rx(r)), row-major.
pub fn rotation(rpy: [f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// `pose · p`.
pub fn apply(pose: &Pose, p: [f64; 3]) -> [f64; 3] {
    let r = rotation(pose.rpy);
    let mut out = pose.xyz;
    for (i, o) in out.iter_mut().enumerate() {
        *o += r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2];
    }
    out
}

/// The quaternion (w, x, y, z) of `rpy`.
pub fn quaternion(rpy: [f64; 3]) -> [f64; 4] {
    let (sr, cr) = (rpy[0] / 2.0).sin_cos();
    let (sp, cp) = (rpy[1] / 2.0).sin_cos();
    let (sy, cy) = (rpy[2] / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// An axis-aligned box of extents `size` centred at 0, outward triangles.
pub fn cuboid(size: [f64; 3]) -> Mesh {
    let h = size.map(|s| s / 2.0);
    let mut vertices = Vec::new();
    for i in 0..8 {
        vertices.push([
            if i & 1 == 0 { -h[0] } else { h[0] },
            if i & 2 == 0 { -h[1] } else { h[1] },
            if i & 4 == 0 { -h[2] } else { h[2] },
        ]);
    }
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut triangles = Vec::new();
    for q in quads {
        triangles.push([q[0], q[1], q[2]]);
        triangles.push([q[0], q[2], q[3]]);
    }
    Mesh {
        vertices,
        triangles,
    }
}

/// A prism around the z axis whose polygon circumscribes the circle of `radius` (so it holds
/// the cylinder), of height `length`, centred at 0.
pub fn cylinder(radius: f64, length: f64) -> Mesh {
    let n = CYLINDER_SEGMENTS;
    let rr = radius / (std::f64::consts::PI / n as f64).cos();
    let h = length / 2.0;
    let mut vertices = vec![[0.0, 0.0, -h], [0.0, 0.0, h]];
    for i in 0..n {
        let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
        vertices.push([rr * a.cos(), rr * a.sin(), -h]);
        vertices.push([rr * a.cos(), rr * a.sin(), h]);
    }
    let mut triangles = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        let (b0, t0, b1, t1) = (2 + 2 * i, 3 + 2 * i, 2 + 2 * j, 3 + 2 * j);
        triangles.push([0, b1 as u32, b0 as u32]);
        triangles.push([1, t0 as u32, t1 as u32]);
        triangles.push([b0 as u32, b1 as u32, t1 as u32]);
        triangles.push([b0 as u32, t1 as u32, t0 as u32]);
    }
    Mesh {
        vertices,
        triangles,
    }
}

/// A geodesic polyhedron whose every face is at least `radius` from the centre (so it holds
/// the sphere), centred at `c`.
pub fn sphere(radius: f64, c: [f64; 3]) -> Mesh {
    crate::mesh::polyhedra::circumscribed_sphere(radius, c, SPHERE_SUBDIVISIONS)
}

/// A capsule along z (cylinder of `length` between two hemispheres), as the union of a prism
/// and two polyhedra, each containing its part.
pub fn capsule(radius: f64, length: f64) -> Mesh {
    let mut m = cylinder(radius, length);
    append(&mut m, &sphere(radius, [0.0, 0.0, length / 2.0]));
    append(&mut m, &sphere(radius, [0.0, 0.0, -length / 2.0]));
    m
}

/// Appends `b`'s triangles to `a`.
pub fn append(a: &mut Mesh, b: &Mesh) {
    let off = a.vertices.len() as u32;
    a.vertices.extend_from_slice(&b.vertices);
    a.triangles
        .extend(b.triangles.iter().map(|t| t.map(|i| i + off)));
}

/// `m` scaled per axis (orientation kept outward when the scale mirrors) and placed by `pose`.
pub fn place(m: &Mesh, scale: [f64; 3], pose: &Pose) -> Mesh {
    let mut out = m.map(|p| apply(pose, [p[0] * scale[0], p[1] * scale[1], p[2] * scale[2]]));
    if scale[0] * scale[1] * scale[2] < 0.0 {
        for t in out.triangles.iter_mut() {
            t.swap(1, 2);
        }
    }
    out
}
