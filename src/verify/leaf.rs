//! The exact radius a leaf must carry, recomputed from its `r2`.

/// Whether `n` is a sum of `d` squares of integers (`d` of 1 to 3; `n` below 2⁵²).
fn sum_of_squares(n: i64, d: usize) -> bool {
    let isqrt = |m: i64| -> i64 {
        let mut r = (m.max(0) as f64).sqrt() as i64;
        while r * r > m {
            r -= 1;
        }
        while (r + 1) * (r + 1) <= m {
            r += 1;
        }
        r
    };
    match d {
        1 => isqrt(n).pow(2) == n,
        2 => (0..=isqrt(n / 2)).any(|a| {
            let b = n - a * a;
            isqrt(b).pow(2) == b
        }),
        _ => {
            // Legendre: n is a sum of three squares iff it is not 4^a (8b + 7).
            let mut m = n;
            while m > 0 && m % 4 == 0 {
                m /= 4;
            }
            m % 8 != 7
        }
    }
}

/// The radius a leaf of open discrete ball `r2` must carry: `√max{|a|² < r2}` over lattice
/// vectors `a` of `d` axes (0.5 for a single voxel), recomputed here; `None` when no such
/// radius is found within a bounded search (not a real leaf).
pub fn leaf_radius(r2: i64, d: usize) -> Option<f64> {
    if r2 < 1 {
        return None;
    }
    let mut n = r2 - 1;
    // Gaps between sums of two or three squares are short; 4096 steps is far more than any.
    for _ in 0..4096 {
        if n == 0 {
            return Some(0.5);
        }
        if sum_of_squares(n, d) {
            return Some((n as f64).sqrt());
        }
        n -= 1;
    }
    None
}
