//! GPU vs CPU, bit for bit, per stage. These tests need a wgpu adapter (lavapipe will do:
//! `apt-get install mesa-vulkan-drivers`); without one they FAIL, unless
//! `HDMA_SKIP_GPU_TESTS=1`. Random cases use a fresh seed per test, printed on failure;
//! `HDMA_SEED=n` replays one.
use hdma::backend::{Backend, CpuBackend};
use hdma::gpu::{AdapterOptions, GpuBackend, GpuContext};
use hdma::medial::Border;
use hdma::medial::Scale;
use hdma::medial::Site;
use hdma::volume::Grid;
use hdma::Error;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::sync::Arc;

// ---- harness -----------------------------------------------------------------------------

use crate::common;
use common::{gpu_context as context, gpu_or_skip};

/// A fresh seed (or `HDMA_SEED`), printed so that a failure can be replayed.
fn rng(test: &str) -> (StdRng, u64) {
    let seed = common::seed();
    eprintln!("{test}: seed {seed} (replay with HDMA_SEED={seed})");
    (StdRng::seed_from_u64(seed), seed)
}

/// A random object: a union of random balls and boxes plus some noise.
fn random_shape(rng: &mut StdRng, dims: &[usize]) -> Grid {
    let d3 = hdma::volume::dims3(dims);
    let nb = rng.gen_range(1..6);
    let balls: Vec<([f64; 3], f64)> = (0..nb)
        .map(|_| {
            let c = [0, 1, 2].map(|a| rng.gen_range(0.0..d3[a] as f64));
            let r = rng.gen_range(0.5..(d3.iter().copied().max().unwrap_or(1) as f64 / 2.0 + 1.0));
            (c, r)
        })
        .collect();
    let boxes: Vec<([usize; 3], [usize; 3])> = (0..rng.gen_range(0..3))
        .map(|_| {
            let lo = [0, 1, 2].map(|a| rng.gen_range(0..d3[a]));
            let hi = [0, 1, 2].map(|a| rng.gen_range(lo[a]..d3[a]) + 1);
            (lo, hi)
        })
        .collect();
    let noise = rng.gen_range(0.0..0.05);
    let noise_seed: u64 = rng.gen();
    let mut nr = StdRng::seed_from_u64(noise_seed);
    let mut g = Grid::from_fn(dims, |c| {
        balls
            .iter()
            .any(|(bc, r)| (0..3).map(|a| (c[a] as f64 - bc[a]).powi(2)).sum::<f64>() < r * r)
            || boxes
                .iter()
                .any(|(lo, hi)| (0..3).all(|a| c[a] >= lo[a] && c[a] < hi[a]))
    })
    .expect("grid");
    for i in 0..g.len() {
        if nr.gen::<f64>() < noise {
            let v = g.get(i);
            g.set(i, !v);
        }
    }
    g
}

fn random_dims(rng: &mut StdRng, d: usize, max: usize) -> Vec<usize> {
    (0..d).map(|_| rng.gen_range(1..=max)).collect()
}

/// Shapes every stage is checked on: fixed odd sizes, empty, full, and random ones.
fn cases(rng: &mut StdRng) -> Vec<Grid> {
    let mut v = Vec::new();
    for dims in [
        vec![1, 1, 1],
        vec![1, 9, 1],
        vec![11, 1, 1],
        vec![1, 1, 6],
        vec![7, 13, 5],
        vec![13],
        vec![1, 1],
        vec![5, 17],
    ] {
        v.push(Grid::new(&dims).expect("empty"));
        v.push(Grid::from_fn(&dims, |_| true).expect("full"));
        v.push(random_shape(rng, &dims));
    }
    for _ in 0..6 {
        let dims = random_dims(rng, 2, 60);
        v.push(random_shape(rng, &dims));
    }
    for _ in 0..6 {
        let dims = random_dims(rng, 3, 24);
        v.push(random_shape(rng, &dims));
    }
    v.push(random_shape(rng, &[37, 29, 31]));
    v
}

fn compare_medial(gpu: &mut GpuBackend, g: &Grid, border: Border, what: &str) {
    let mut cpu = CpuBackend;
    let cf = cpu.upload(g).expect("cpu upload");
    let gf = gpu.upload(g).expect("gpu upload");
    assert_eq!(
        gpu.download(&gf).expect("download"),
        *g,
        "{what}: upload/download"
    );
    let c = cpu.medial_axis(&cf, border);
    let r = gpu.medial_axis(&gf, border);
    let ce = cpu.edt(&cf, border);
    let re = gpu.edt(&gf, border);
    match (c, r) {
        (Ok((cl, cb)), Ok((gl, gb))) => {
            let (ce, re) = (ce.expect("cpu edt"), re.expect("gpu edt"));
            assert!(
                ce == re,
                "{what}: edt differs at {:?}",
                first_diff(&ce, &re)
            );
            let gdt = gpu.read_dt(&gl).expect("read dt");
            assert!(
                cpu.read_dt(&cl).unwrap() == gdt,
                "{what}: medial-axis DT² differs"
            );
            let (cv, cl2) = cpu.read_labels(&cl).unwrap();
            let (gv, gl2) = gpu.read_labels(&gl).expect("read labels");
            assert!(
                cv == gv,
                "{what}: power values differ at {:?}",
                first_diff(&cv, &gv)
            );
            assert!(
                cl2 == gl2,
                "{what}: labels differ at {:?}",
                first_diff(&cl2, &gl2)
            );
            assert!(
                cb == gb,
                "{what}: RDMA differs ({} CPU balls, {} GPU)",
                cb.len(),
                gb.len()
            );
            // Gathered labels at a few points.
            let pts: Vec<u32> = (0..g.len() as u32).step_by(1 + g.len() / 50).collect();
            assert_eq!(
                cpu.labels_at(&cl, &pts).unwrap(),
                gpu.labels_at(&gl, &pts).expect("labels_at"),
                "{what}: labels_at"
            );
            assert!(
                gpu.labels_at(&gl, &[g.len() as u32]).is_err(),
                "{what}: OOB label query"
            );
        }
        (Err(Error::NoBackground), Err(Error::NoBackground)) => {
            assert!(matches!(ce, Err(Error::NoBackground)), "{what}: cpu edt");
            assert!(
                matches!(re, Err(Error::NoBackground)),
                "{what}: gpu edt {re:?}"
            );
        }
        (c, r) => panic!(
            "{what}: CPU {:?} vs GPU {:?}",
            c.map(|x| x.1.len()),
            r.map(|x| x.1.len())
        ),
    }
}

fn first_diff<T: PartialEq + std::fmt::Debug + Copy>(a: &[T], b: &[T]) -> Option<(usize, T, T)> {
    if a.len() != b.len() {
        return None;
    }
    (0..a.len())
        .find(|&i| a[i] != b[i])
        .map(|i| (i, a[i], b[i]))
}

// ---- tests -------------------------------------------------------------------------------

#[test]
fn describe_names_the_adapter() {
    let Some(g) = gpu_or_skip() else { return };
    let d = g.describe();
    let lim = g.context().limits();
    eprintln!(
        "adapter: {d}; chunk {} elements; max {} voxels; {} storage buffers per stage, \
         binding {} B, buffer {} B",
        g.chunk_elements(),
        g.max_voxels(),
        lim.max_storage_buffers_per_shader_stage,
        lim.max_storage_buffer_binding_size,
        lim.max_buffer_size
    );
    assert!(!d.is_empty());
}

#[test]
fn medial_axis_matches_cpu_both_borders() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let (mut rng, seed) = rng("medial_axis_matches_cpu_both_borders");
    for g in cases(&mut rng) {
        for border in [Border::Background, Border::Ignore] {
            let what = format!(
                "seed {seed}, dims {:?}, {} inside, {border:?}",
                g.dims(),
                g.count()
            );
            compare_medial(&mut gpu, &g, border, &what);
        }
    }
}

#[test]
fn full_object_in_ignore_mode_is_no_background_on_both() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let g = Grid::from_fn(&[7, 13, 5], |_| true).unwrap();
    let f = gpu.upload(&g).unwrap();
    assert!(matches!(
        gpu.edt(&f, Border::Ignore),
        Err(Error::NoBackground)
    ));
    assert!(matches!(
        gpu.medial_axis(&f, Border::Ignore),
        Err(Error::NoBackground)
    ));
    let mut cpu = CpuBackend;
    assert!(matches!(
        cpu.medial_axis(&g, Border::Ignore),
        Err(Error::NoBackground)
    ));
    // Background mode is fine on a full grid.
    assert!(gpu.medial_axis(&f, Border::Background).is_ok());
}

#[test]
fn chunked_buffers_match_cpu() {
    // Force tiny chunks so every per-voxel buffer spans several bindings.
    let Some(mut gpu) = gpu_or_skip() else { return };
    gpu.set_chunk_elements(1024).expect("chunk");
    let (mut rng, seed) = rng("chunked_buffers_match_cpu");
    for dims in [vec![21, 17, 9], vec![70, 55], vec![9, 8, 31]] {
        let g = random_shape(&mut rng, &dims);
        for border in [Border::Background, Border::Ignore] {
            let what = format!("chunked, seed {seed}, dims {dims:?}, {border:?}");
            compare_medial(&mut gpu, &g, border, &what);
        }
        let mut cpu = CpuBackend;
        for f in [2, 3] {
            let gf = gpu.upload(&g).unwrap();
            let r = gpu.or_reduce(&gf, f).unwrap();
            assert_eq!(
                gpu.download(&r).unwrap(),
                cpu.or_reduce(&g, f).unwrap(),
                "or {f}"
            );
        }
        let sites = random_sites(&mut rng, g.len(), 20, 40);
        let u = gpu.union_of_balls(&dims, &sites).unwrap();
        assert_eq!(
            gpu.download(&u).unwrap(),
            cpu.union_of_balls(&dims, &sites).unwrap()
        );
        let gf = gpu.upload(&g).unwrap();
        let ds: Vec<usize> = dims.iter().map(|&n| n.div_ceil(2)).collect();
        let ns: usize = ds.iter().product();
        let sites = random_sites(&mut rng, ns, 10, 30);
        let sc = Scale {
            qs: 2,
            ps: 4,
            po: 1,
        };
        assert_eq!(
            gpu.hamming(&gf, &ds, sc, &sites).unwrap(),
            cpu.hamming(&g, &ds, sc, &sites).unwrap(),
            "chunked hamming, seed {seed}"
        );
    }
    assert!(gpu.set_chunk_elements(1000).is_err());
}

#[test]
fn or_reduce_matches_cpu() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let (mut rng, seed) = rng("or_reduce_matches_cpu");
    let mut cpu = CpuBackend;
    for g in cases(&mut rng) {
        let gf = gpu.upload(&g).unwrap();
        for f in [2, 3, 4] {
            let r = gpu.or_reduce(&gf, f).unwrap();
            let c = cpu.or_reduce(&g, f).unwrap();
            assert_eq!(gpu.field_dims(&r), c.dims().to_vec());
            assert_eq!(
                gpu.download(&r).unwrap(),
                c,
                "seed {seed}, dims {:?}, f {f}",
                g.dims()
            );
        }
    }
}

fn random_sites(rng: &mut StdRng, n: usize, count: usize, wmax: i32) -> Vec<Site> {
    (0..rng.gen_range(0..=count))
        .map(|_| Site {
            index: rng.gen_range(0..n as u32),
            weight: rng.gen_range(1..=wmax),
        })
        .collect()
}

#[test]
fn union_of_balls_matches_cpu_and_brute_force() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let (mut rng, seed) = rng("union_of_balls_matches_cpu_and_brute_force");
    let mut cpu = CpuBackend;
    let mut all = vec![
        vec![1, 1, 1],
        vec![1, 12, 1],
        vec![12, 1, 1],
        vec![7, 13, 5],
        vec![17],
    ];
    for _ in 0..5 {
        all.push(random_dims(&mut rng, 2, 50));
        all.push(random_dims(&mut rng, 3, 20));
    }
    for dims in all {
        let n: usize = dims.iter().product();
        let sites = random_sites(&mut rng, n, 25, 60);
        let what = format!("seed {seed}, dims {dims:?}, {} sites", sites.len());
        let u = gpu.union_of_balls(&dims, &sites).unwrap();
        let ug = gpu.download(&u).unwrap();
        assert_eq!(ug, cpu.union_of_balls(&dims, &sites).unwrap(), "{what}");
        let balls: Vec<(u32, i64)> = sites.iter().map(|s| (s.index, s.weight as i64)).collect();
        assert_eq!(
            ug,
            crate::common::brute::reverse_edt_brute(&dims, &balls),
            "{what}: brute"
        );
    }
    assert!(gpu
        .union_of_balls(
            &[4, 4],
            &[Site {
                index: 16,
                weight: 1
            }]
        )
        .is_err());
}

#[test]
fn union_count_matches_cpu() {
    use hdma::cpu::union_count::{row_lists, union_count};
    let Some(mut gpu) = gpu_or_skip() else { return };
    let (mut rng, seed) = rng("union_count_matches_cpu");
    // (Off by default: the host counts faster, see `GpuBackend::set_device_counts`.)
    assert!(!gpu.device_counts());
    let empty = gpu.upload(&Grid::new(&[3]).unwrap()).unwrap();
    assert_eq!(gpu.union_count(&empty, &[[0, 0, 0, 4]]).unwrap(), None);
    gpu.set_device_counts(true);
    let mut grids = cases(&mut rng);
    // Rows of many segments, past the grid's ends too.
    grids.push(random_shape(&mut rng, &[3000]));
    grids.push(random_shape(&mut rng, &[2100, 3]));
    let mut dense = 0;
    for g in grids {
        let gf = gpu.upload(&g).unwrap();
        let d = g.dims().len();
        let ext = g.dims().iter().copied().max().unwrap_or(1) as i64;
        for many in [3usize, 40, 300] {
            let balls: Vec<[i64; 4]> = (0..rng.gen_range(1..=many))
                .map(|_| {
                    let mut b = [0i64; 4];
                    for (a, v) in b.iter_mut().enumerate().take(d) {
                        *v = rng.gen_range(-16..(g.dims()[a] as i64 + 2) * 8);
                    }
                    let r = rng.gen_range(0..=(ext * 8 / 3).max(1));
                    b[3] = rng.gen_range(-1..=r * r);
                    b
                })
                .collect();
            let rows = row_lists(d, &balls).unwrap();
            dense += (rows.list.len() / 5 > 4 * rows.len().max(1)) as usize;
            let c = union_count(&g, &rows);
            let r = gpu.union_count(&gf, &balls).unwrap();
            assert_eq!(
                Some(c),
                r,
                "seed {seed}, dims {:?}, {} balls",
                g.dims(),
                balls.len()
            );
        }
    }
    assert!(dense > 5, "rows reached by many balls at once: {dense}");
    // Values past the kernel's i32 range, or lists too large: the host counts.
    let g = Grid::from_fn(&[9, 7, 5], |_| true).unwrap();
    let gf = gpu.upload(&g).unwrap();
    for balls in [
        [[0, 0, 0, 1i64 << 30]],
        [[i64::MIN, 0, 0, 0]],
        [[0, 0, 0, 1 << 29]],
    ] {
        assert_eq!(gpu.union_count(&gf, &balls).unwrap(), None, "{balls:?}");
    }
}

#[test]
fn hamming_with_resampling_matches_cpu() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let (mut rng, seed) = rng("hamming_with_resampling_matches_cpu");
    let mut cpu = CpuBackend;
    for g in cases(&mut rng) {
        let gf = gpu.upload(&g).unwrap();
        for s in [1usize, 2, 4] {
            let si = s as i32;
            let sc = if s == 1 {
                Scale::UNIT
            } else {
                Scale {
                    qs: 2,
                    ps: 2 * si,
                    po: si - 1,
                }
            };
            let ds: Vec<usize> = g.dims().iter().map(|&n| n.div_ceil(s)).collect();
            let ns: usize = ds.iter().product();
            let wmax = (4 * s * s * 10) as i32;
            let sites = random_sites(&mut rng, ns, 30, wmax);
            let what = format!(
                "seed {seed}, dims {:?}, s {s}, {} sites",
                g.dims(),
                sites.len()
            );
            let c = cpu.hamming(&g, &ds, sc, &sites).unwrap();
            let r = gpu.hamming(&gf, &ds, sc, &sites).unwrap();
            assert_eq!(c, r, "{what}");
        }
    }
}

#[test]
fn user_supplied_device_works() {
    if context().is_none() {
        return;
    }
    let (device, queue) = user_device();
    let ctx = GpuContext::from_device(device, queue).expect("context");
    let mut gpu = GpuBackend::with_context(Arc::new(ctx)).expect("backend");
    assert!(gpu.describe().contains("user"));
    let g = Grid::from_fn(&[9, 10, 11], |c| c[0] + c[1] + c[2] > 5 && c[0] < 7).unwrap();
    let f = gpu.upload(&g).unwrap();
    let mut cpu = CpuBackend;
    assert_eq!(
        gpu.edt(&f, Border::Background).unwrap(),
        cpu.edt(&g, Border::Background).unwrap()
    );
    // Default limits: one 128 MiB chunk.
    assert!(gpu.max_voxels() >= 1 << 25);
}

fn user_device() -> (wgpu::Device, wgpu::Queue) {
    crate::common::own_device(wgpu::Limits::default()).expect("a GPU context exists")
}

#[test]
fn lost_device_is_an_error_not_a_hang() {
    if context().is_none() {
        return;
    }
    let (device, queue) = user_device();
    let ctx = Arc::new(GpuContext::from_device(device, queue).expect("context"));
    let mut gpu = GpuBackend::with_context(ctx.clone()).expect("backend");
    let g = Grid::from_fn(&[9, 10, 11], |c| c[0] > 2).unwrap();
    let f = gpu.upload(&g).unwrap();
    ctx.device().destroy();
    // A borrowed device has no callback of hdma's: the loss shows in hdma's own scopes or
    // read-back, as a lost device or a GPU error, never a hang.
    match gpu.medial_axis(&f, Border::Background) {
        Err(
            e @ (Error::DeviceLost { .. }
            | Error::Gpu(_)
            | Error::Validation { .. }
            | Error::Map { .. }
            | Error::Poll { .. }),
        ) => {
            eprintln!("after destroy: {e}")
        }
        Err(e) => panic!("expected a GPU error, got {e}"),
        Ok(_) => panic!("expected a GPU error on a destroyed device"),
    }
    assert!(gpu.upload(&g).is_err());
}

#[test]
fn no_adapter_is_a_clear_error() {
    // Needs no GPU: a name that matches nothing, passed explicitly (no process env change).
    let opts = AdapterOptions {
        backends: wgpu::Backends::VULKAN,
        adapter_name: Some("no-such-adapter-hdma-test".into()),
    };
    match GpuContext::with_options(&opts) {
        Err(Error::NoAdapter(m)) => {
            assert!(m.contains("no-such-adapter-hdma-test"), "{m}");
            assert!(m.contains("WGPU_ADAPTER_NAME"), "{m}");
        }
        Err(e) => panic!("expected NoAdapter, got {e}"),
        Ok(_) => panic!("expected NoAdapter"),
    }
    let opts = AdapterOptions {
        backends: wgpu::Backends::empty(),
        adapter_name: None,
    };
    match GpuContext::with_options(&opts) {
        Err(Error::NoAdapter(m)) => assert!(m.contains("mesa-vulkan-drivers"), "{m}"),
        Err(e) => panic!("expected NoAdapter, got {e}"),
        Ok(_) => panic!("expected NoAdapter"),
    }
}

#[test]
fn too_large_grid_fails_before_allocating() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    gpu.set_chunk_elements(64).unwrap();
    let max = gpu.max_voxels();
    let side = ((max as f64).cbrt() as usize + 2).min(hdma::volume::MAX_AXIS);
    let dims = [side, side, side];
    if side * side * side <= max {
        return;
    }
    let g = Grid::new(&dims).unwrap();
    match gpu.upload(&g) {
        Err(Error::Dims { msg, .. }) => assert!(msg.contains("storage"), "{msg}"),
        Err(e) => panic!("expected a Dims error, got {e}"),
        Ok(_) => panic!("expected a Dims error for {dims:?} (max {max})"),
    }
}

// ---- data files --------------------------------------------------------------------------

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
}

fn compare_file(gpu: &mut GpuBackend, path: &Path) -> bool {
    let img = match hdma::io::read_image(path, &hdma::io::ReadOptions::default()) {
        Ok(i) => i,
        // The reader's own tests own format quirks; this test is about GPU vs CPU.
        Err(e @ Error::Format { .. }) => {
            eprintln!("SKIPPED (reader rejects it): {e}");
            return false;
        }
        Err(e) => panic!("{}: {e}", path.display()),
    };
    let g = img.threshold(0).expect("threshold");
    for border in [Border::Background, Border::Ignore] {
        let what = format!("{} {:?} {border:?}", path.display(), g.dims());
        compare_medial(gpu, &g, border, &what);
    }
    true
}

#[test]
fn dgtal_volumes_match_cpu() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let dir = data_dir().join("dgtal");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            matches!(
                p.extension().and_then(|x| x.to_str()),
                Some("vol" | "longvol" | "pgm3d")
            )
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no volume in {}", dir.display());
    let n = files.len();
    let read = files.iter().filter(|p| compare_file(&mut gpu, p)).count();
    assert!(read + 2 >= n, "only {read} of {n} volumes could be read");
}

#[test]
fn volgallery_sample_matches_cpu() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let dir = data_dir().join("volgallery");
    for name in [
        "bunny-64.vol",
        "cubesphere-64.vol",
        "fandisk-64.vol",
        "hollow-64.vol",
        "lucy-64.vol",
        "hairball-64.vol",
        "octa-flower17k-64.vol",
        "catenoid-30.vol",
        "rounded-cube-50.vol",
        "ellispoid-30-60-100.vol",
        "horse-128.vol",
        "dragon-128.vol",
    ] {
        let p = dir.join(name);
        assert!(compare_file(&mut gpu, &p), "{}", p.display());
    }
}

// ---- timings and large volumes (ignored: run with --ignored --nocapture) ----------------

fn time_volume(path: &Path, compare: bool) {
    let Some(mut gpu) = gpu_or_skip() else { return };
    if let Some(n) = std::env::var("HDMA_CHUNK_ELEMENTS")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        gpu.set_chunk_elements(n).expect("HDMA_CHUNK_ELEMENTS");
    }
    let img = hdma::io::read_image(path, &hdma::io::ReadOptions::default()).expect("read");
    let g = img.threshold(0).expect("threshold");
    eprintln!(
        "{}: {:?}, {} inside; {}",
        path.display(),
        g.dims(),
        g.count(),
        gpu.describe()
    );
    let mut cpu = CpuBackend;
    let t = std::time::Instant::now();
    let (cl, cb) = cpu.medial_axis(&g, Border::Background).expect("cpu");
    eprintln!("cpu medial_axis: {:?} ({} balls)", t.elapsed(), cb.len());
    let t = std::time::Instant::now();
    let f = gpu.upload(&g).expect("upload");
    eprintln!(
        "gpu upload: {:?} ({} chunk(s))",
        t.elapsed(),
        f.buffer().chunks()
    );
    let t = std::time::Instant::now();
    let (_, b0) = gpu.medial_axis(&f, Border::Background).expect("gpu");
    eprintln!("gpu medial_axis: {:?} ({} balls)", t.elapsed(), b0.len());
    gpu.set_profiling(true);
    let t = std::time::Instant::now();
    let (gl, gb) = gpu.medial_axis(&f, Border::Background).expect("gpu");
    eprintln!(
        "gpu medial_axis (profiled): {:?} ({} balls)",
        t.elapsed(),
        gb.len()
    );
    for s in gpu.take_timings() {
        eprintln!("  {:<14} {:>10.1} ms", s.stage, s.time.as_secs_f64() * 1e3);
    }
    gpu.set_profiling(false);
    let t = std::time::Instant::now();
    let r = gpu.or_reduce(&f, 2).expect("or");
    let _ = gpu.download(&r).expect("download");
    eprintln!("gpu or_reduce 2 + download: {:?}", t.elapsed());
    let t = std::time::Instant::now();
    let _ = cpu.or_reduce(&g, 2).expect("or");
    eprintln!("cpu or_reduce 2: {:?}", t.elapsed());
    assert!(cb == gb, "RDMA differs");
    if compare {
        assert!(
            cpu.read_dt(&cl).unwrap() == gpu.read_dt(&gl).unwrap(),
            "DT² differs"
        );
        let (cv, cl2) = cpu.read_labels(&cl).unwrap();
        let (gv, gl2) = gpu.read_labels(&gl).unwrap();
        assert!(cv == gv && cl2 == gl2, "labels differ");
    }
    eprintln!("read back {} bytes in all", gpu.read_back_bytes());
}

#[test]
#[ignore]
fn timings_128() {
    time_volume(&data_dir().join("volgallery/bunny-128.vol"), true);
}

#[test]
#[ignore]
fn timings_256() {
    time_volume(&data_dir().join("volgallery/bunny-256.vol"), false);
}

#[test]
#[ignore]
fn large_volume_bunny_512() {
    time_volume(&data_dir().join("volgallery/bunny-512.vol"), true);
}

#[test]
fn device_lost_mid_build_ends_the_build_with_an_error() {
    if context().is_none() {
        return;
    }
    let (device, queue) = user_device();
    let ctx = Arc::new(GpuContext::from_device(device, queue).expect("context"));
    let (tx, rx) = std::sync::mpsc::channel();
    let worker_ctx = ctx.clone();
    std::thread::spawn(move || {
        let mut gpu = GpuBackend::with_context(worker_ctx.clone()).expect("backend");
        let g = hdma::shapes::parse_shape("balls:48").unwrap();
        let mut levels = 0;
        // The device goes away once the first coarser level is under way.
        let r = hdma::tree::build(
            &mut gpu,
            &g,
            // The paper's extended tree: GPU work at every level.
            &hdma::tree::BuildOptions {
                algorithm: hdma::tree::Algorithm::Extended,
                ..Default::default()
            },
            &mut |_| {
                levels += 1;
                if levels == 2 {
                    worker_ctx.device().destroy();
                }
            },
        );
        let _ = tx.send((levels, r.map(|_| ()).map_err(|e| e.to_string())));
    });
    let (levels, r) = rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("the build hangs after the device was lost");
    assert!(levels >= 2, "the build ended before the device was lost");
    let msg = r.expect_err("a build on a lost device must fail");
    assert!(msg.starts_with("GPU device lost"), "{msg}");
}

#[test]
fn one_context_serves_several_threads_at_once() {
    let Some(ctx) = context() else { return };
    // Small shapes: many read-backs per second, so that map callbacks often fire in another
    // thread's poll.
    let shapes = ["balls:14", "torus:16", "ellipsoid:12", "ring:30x20"];
    let trees: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = shapes
            .iter()
            .map(|spec| {
                let ctx = ctx.clone();
                s.spawn(move || {
                    let mut gpu = GpuBackend::with_context(ctx).expect("backend");
                    let g = hdma::shapes::parse_shape(spec).unwrap();
                    let opts = hdma::tree::BuildOptions::default();
                    (0..25)
                        .map(|_| hdma::tree::build(&mut gpu, &g, &opts, &mut |_| {}).map(|t| t.0))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (spec, runs) in shapes.iter().zip(trees) {
        let g = hdma::shapes::parse_shape(spec).unwrap();
        let opts = hdma::tree::BuildOptions::default();
        let cpu = hdma::tree::build(&mut CpuBackend, &g, &opts, &mut |_| {})
            .unwrap()
            .0;
        for r in runs {
            let t = r.unwrap_or_else(|e| panic!("{spec}: {e}"));
            assert!(
                t == cpu,
                "{spec}: a GPU tree built beside other threads differs"
            );
        }
    }
}
