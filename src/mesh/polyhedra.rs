//! Polyhedra that contain spheres: geodesic (subdivided icosahedron) polyhedra scaled so that
//! every face is at least the radius from the centre.
use super::Mesh;

/// The unit geodesic polyhedron with `subdivisions` (vertices on the unit sphere, outward
/// faces; 20·4^subdivisions faces) and the smallest distance from its centre to a face plane.
pub fn geodesic(subdivisions: usize) -> (Vec<[f64; 3]>, Vec<[u32; 3]>, f64) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let norm = |p: [f64; 3]| {
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        [p[0] / l, p[1] / l, p[2] / l]
    };
    for p in v.iter_mut() {
        *p = norm(*p);
    }
    for _ in 0..subdivisions {
        let mut cache = std::collections::HashMap::new();
        let mut mid = |a: u32, b: u32, v: &mut Vec<[f64; 3]>| -> u32 {
            *cache.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (v[a as usize], v[b as usize]);
                v.push(norm([
                    (p[0] + q[0]) / 2.0,
                    (p[1] + q[1]) / 2.0,
                    (p[2] + q[2]) / 2.0,
                ]));
                (v.len() - 1) as u32
            })
        };
        let mut nf = Vec::with_capacity(f.len() * 4);
        for t in &f {
            let ab = mid(t[0], t[1], &mut v);
            let bc = mid(t[1], t[2], &mut v);
            let ca = mid(t[2], t[0], &mut v);
            nf.extend([[t[0], ab, ca], [t[1], bc, ab], [t[2], ca, bc], [ab, bc, ca]]);
        }
        f = nf;
    }
    // Smallest distance from the centre to a face plane of the unit-vertex polyhedron.
    let mut dmin = f64::INFINITY;
    for t in &f {
        let (a, b, c3) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c3[0] - a[0], c3[1] - a[1], c3[2] - a[2]];
        let n = norm([
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ]);
        dmin = dmin.min((n[0] * a[0] + n[1] * a[1] + n[2] * a[2]).abs());
    }
    (v, f, dmin)
}

/// A geodesic polyhedron whose every face is at least `radius` from the centre (so it holds
/// the sphere), centred at `c`.
pub fn circumscribed_sphere(radius: f64, c: [f64; 3], subdivisions: usize) -> Mesh {
    let (v, f, dmin) = geodesic(subdivisions);
    // A hair over, for rounding.
    let s = radius / dmin * (1.0 + 1e-12);
    Mesh {
        vertices: v
            .iter()
            .map(|p| [c[0] + s * p[0], c[1] + s * p[1], c[2] + s * p[2]])
            .collect(),
        triangles: f,
    }
}
