//! Convex polygon clipping against axis-aligned boxes (Sutherland–Hodgman), used to cut
//! triangles into their pieces inside each voxel cube ([`super::bound`] and the mesh check of
//! `hdma verify`).

/// A point or vector.
pub type P3 = [f64; 3];

/// Clips the convex polygon `poly` against the half-space `sign · (p[axis] − at) ≤ 0`
/// (`sign` = 1: keep `p[axis] ≤ at`; −1: keep `p[axis] ≥ at`). Points on the plane are kept.
pub fn clip_half(poly: &[P3], axis: usize, at: f64, sign: f64) -> Vec<P3> {
    let n = poly.len();
    let mut out = Vec::with_capacity(n + 2);
    if n == 0 {
        return out;
    }
    let f = |p: &P3| sign * (p[axis] - at);
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        let (fa, fb) = (f(&a), f(&b));
        if fa <= 0.0 {
            out.push(a);
        }
        if (fa < 0.0 && fb > 0.0) || (fa > 0.0 && fb < 0.0) {
            let t = fa / (fa - fb);
            let mut p = [
                a[0] + t * (b[0] - a[0]),
                a[1] + t * (b[1] - a[1]),
                a[2] + t * (b[2] - a[2]),
            ];
            // The crossing lies on the plane by definition.
            p[axis] = at;
            out.push(p);
        }
    }
    out
}

/// The part of the convex polygon `poly` inside the closed box `lo ..= hi` (empty when they
/// do not meet).
pub fn clip_box(poly: &[P3], lo: P3, hi: P3) -> Vec<P3> {
    let mut p = poly.to_vec();
    for a in 0..3 {
        p = clip_half(&p, a, hi[a], 1.0);
        if p.is_empty() {
            return p;
        }
        p = clip_half(&p, a, lo[a], -1.0);
        if p.is_empty() {
            return p;
        }
    }
    p
}

/// The integer voxel range `lo ..= hi` per axis whose cubes `[i − ½ − pad, i + ½ + pad]` can
/// meet the points `pts`, clamped to `0 .. dims`; `None` when empty.
pub fn voxel_range(pts: &[P3], dims: [usize; 3], pad: f64) -> Option<([usize; 3], [usize; 3])> {
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    for a in 0..3 {
        let mn = pts.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
        let mx = pts.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max);
        let l = (mn - 0.5 - pad).floor().max(0.0);
        let h = (mx + 0.5 + pad).ceil().min(dims[a] as f64 - 1.0);
        if !(l <= h) {
            return None;
        }
        lo[a] = l as usize;
        hi[a] = h as usize;
    }
    Some((lo, hi))
}

/// Euclidean distance.
pub fn dist(a: P3, b: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        let d = a[k] - b.get(k).copied().unwrap_or(0.0);
        s += d * d;
    }
    s.sqrt()
}
