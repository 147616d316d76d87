//! Brute-force oracles: each stage computed from its definition, voxel against voxel, to
//! check the CPU twins (which the GPU kernels are checked against) on small inputs.

use hdma::cpu::envelope::NONE;
use hdma::medial::Border;
use hdma::volume::Grid;

/// Brute force squared EDT, for tests: O(n²).
pub fn edt_brute(grid: &Grid, border: Border) -> Vec<i64> {
    let d = grid.dims3();
    let bg: Vec<[i64; 3]> = (0..grid.len())
        .filter(|&i| !grid.get(i))
        .map(|i| {
            let c = grid.coords(i);
            [c[0] as i64, c[1] as i64, c[2] as i64]
        })
        .collect();
    (0..grid.len())
        .map(|i| {
            if !grid.get(i) {
                return 0;
            }
            let c = grid.coords(i);
            let c = [c[0] as i64, c[1] as i64, c[2] as i64];
            let mut best = i64::MAX;
            for q in &bg {
                let s: i64 = (0..3).map(|a| (c[a] - q[a]).pow(2)).sum();
                best = best.min(s);
            }
            if border == Border::Background {
                for a in 0..grid.d() {
                    let e = (c[a] + 1).min(d[a] as i64 - c[a]);
                    best = best.min(e * e);
                }
            }
            best
        })
        .collect()
}

/// Brute force labels, for tests: argmin power over all sites, ties to the larger linear index
/// (the same as larger z, then y, then x).
pub fn power_labels_brute(dims: [usize; 3], dt: &[i32]) -> (Vec<i64>, Vec<u32>) {
    let sites: Vec<usize> = (0..dt.len()).filter(|&i| dt[i] > 0).collect();
    let c = |i: usize| hdma::volume::coords(dims, i);
    (0..dt.len())
        .map(|q| {
            let cq = c(q);
            let mut best = (i64::MAX, NONE);
            for &s in &sites {
                let cs = c(s);
                let d2: i64 = (0..3).map(|a| (cq[a] as i64 - cs[a] as i64).pow(2)).sum();
                let p = d2 - dt[s] as i64;
                if p <= best.0 {
                    best = (p, s as u32);
                }
            }
            best
        })
        .unzip()
}

/// Brute-force union of balls, for tests.
pub fn reverse_edt_brute(dims: &[usize], balls: &[(u32, i64)]) -> Grid {
    let mut g = Grid::new(dims).expect("dims");
    let d3 = g.dims3();
    for i in 0..g.len() {
        let q = g.coords(i);
        let inside = balls.iter().any(|&(c, r2)| {
            let c = hdma::volume::coords(d3, c as usize);
            let d2: i64 = (0..3).map(|a| (q[a] as i64 - c[a] as i64).pow(2)).sum();
            d2 < r2
        });
        g.set(i, inside);
    }
    g
}
