//! The fused stages of the CPU twin (hamming counts from the envelope regions, RDMA marked in
//! the last labeling pass) against the unfused reference path, on random cases.
use hdma::cpu::reverse::{hamming, hamming_counts, reverse_values};
use hdma::medial::Scale;
use hdma::medial::Site;
use hdma::volume::dims3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn hamming_counts_equal_values_then_count() {
    let mut rng = StdRng::seed_from_u64(0x4a11);
    for case in 0..600 {
        let s = 1 + case % 5;
        let d = rng.gen_range(1..=3);
        let dq: Vec<usize> = (0..d)
            .map(|_| rng.gen_range(1..=if d == 1 { 300 } else { 40 }))
            .collect();
        let dsite: Vec<usize> = dq.iter().map(|&n| n.div_ceil(s)).collect();
        let (q3, s3) = (dims3(&dq), dims3(&dsite));
        let nsite: usize = dsite.iter().product();
        let nq: usize = dq.iter().product();
        let k = rng.gen_range(0..=12);
        let wmax = (4 * s * s * 60) as i32;
        let sites: Vec<Site> = (0..k)
            .map(|_| Site {
                index: rng.gen_range(0..nsite) as u32,
                weight: rng.gen_range(1..=wmax),
            })
            .collect();
        let sc = if case % 7 == 0 {
            Scale::UNIT
        } else {
            Scale {
                qs: 2,
                ps: 2 * s as i32,
                po: s as i32 - 1,
            }
        };
        let (s3, sc) = if sc == Scale::UNIT {
            (q3, sc)
        } else {
            (s3, sc)
        };
        let sites: Vec<Site> = if sc == Scale::UNIT {
            sites
                .into_iter()
                .map(|t| Site {
                    index: t.index % nq as u32,
                    ..t
                })
                .collect()
        } else {
            sites
        };
        let p = rng.gen_range(0.0..1.0);
        let object: Vec<u8> = (0..nq).map(|_| rng.gen_bool(p) as u8).collect();
        let val = reverse_values(s3, q3, d, sc, &sites);
        assert_eq!(
            hamming_counts(s3, q3, d, sc, &sites, &object),
            hamming(&val, &object),
            "case {case}: s {s}, dims {dq:?}, sites {sites:?}"
        );
    }
}

#[test]
fn rdma_marked_in_the_last_pass_equals_rdma() {
    use hdma::cpu::edt::edt;
    use hdma::cpu::power::{power_labels, power_labels_rdma};
    use hdma::cpu::rdma::rdma;
    use hdma::medial::Border;
    let mut rng = StdRng::seed_from_u64(0x7d3a);
    for case in 0..300 {
        let d = rng.gen_range(1..=3);
        let dims: Vec<usize> = (0..d).map(|_| rng.gen_range(1..=24)).collect();
        let mut g = hdma::volume::Grid::new(&dims).unwrap();
        let p = rng.gen_range(0.3..1.0);
        for i in 0..g.len() {
            g.set(i, rng.gen_bool(p));
        }
        let dt = edt(&g, Border::Background).unwrap();
        let (val, lab) = power_labels(g.dims3(), d, &dt);
        let (v2, l2, balls) = power_labels_rdma(g.dims3(), d, &dt);
        assert!(val == v2 && lab == l2, "case {case}: labels");
        assert_eq!(balls, rdma(&dt, &val, &lab), "case {case} dims {dims:?}");
    }
}

#[test]
fn object_bits_pack_every_axis_like_the_kernel() {
    use hdma::cpu::envelope::line_of;
    use hdma::cpu::reverse::object_bits;
    let mut rng = StdRng::seed_from_u64(0x0b17);
    // Shapes with more than one run of 4096 lines per word row, and odd sizes.
    for dims in [
        [70, 80, 40],
        [1, 1, 33],
        [65, 3, 1],
        [5, 7, 64],
        [100, 50, 1],
    ] {
        let n: usize = dims.iter().product();
        let object: Vec<u8> = (0..n).map(|_| rng.gen_bool(0.5) as u8).collect();
        for axis in 0..3 {
            let bits = object_bits(dims, axis, &object);
            let len = dims[axis];
            let lines = n / len;
            assert_eq!(bits.len(), len.div_ceil(32) * lines);
            for l in 0..lines {
                let line = line_of(dims, axis, l);
                for k in 0..len {
                    let bit = bits[(k >> 5) * lines + l] >> (k & 31) & 1;
                    assert_eq!(
                        bit as u8,
                        object[line.base + k * line.stride],
                        "{dims:?} axis {axis} line {l} k {k}"
                    );
                }
            }
        }
    }
}
