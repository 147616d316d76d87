//! The command line as a user meets it: the default job, the commands' outputs, and one-line
//! errors (naming the file, exit code ≠ 0, no output left behind) on malformed inputs.
use std::path::{Path, PathBuf};
use std::process::Output;

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(rel)
}

use crate::common::{self, hdma};

fn vol_bytes(x: usize, y: usize, z: usize, version: u32, body: &[u8]) -> Vec<u8> {
    common::vol_file([x, y, z], 1, version, body)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// Runs `hdma build FILE --out OUT` on bad input and checks the error contract.
fn assert_bad(name: &str, bytes: &[u8], phrase: &str) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join(name);
    std::fs::write(&input, bytes).unwrap();
    let out = dir.path().join("tree.json");
    let o = hdma(&[
        "build",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    let err = stderr(&o);
    assert!(!o.status.success(), "{name}: should fail");
    assert_eq!(
        err.trim().lines().count(),
        1,
        "{name}: one line, got {err:?}"
    );
    assert!(err.contains(name), "{name}: error names the file: {err:?}");
    assert!(
        err.to_lowercase().contains(&phrase.to_lowercase()),
        "{name}: error says {phrase:?}: {err:?}"
    );
    assert!(!out.exists(), "{name}: no output file");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "{name}: nothing but the input is left");
}

#[test]
fn malformed_inputs_give_one_line_errors() {
    assert_bad(
        "truncated.vol",
        &vol_bytes(4, 4, 4, 2, &[1u8; 10]),
        "expected 64 bytes",
    );
    assert_bad(
        "badheader.vol",
        b"X: four\nY: 4\nZ: 4\nVersion: 2\n.\n",
        "X",
    );
    assert_bad("noheader.vol", b"hello", "header");
    assert_bad("wrongsize.vol", &vol_bytes(4, 4, 4, 2, &[1u8; 100]), "64");
    assert_bad("huge.vol", &vol_bytes(4000, 4000, 4000, 2, &[1u8; 10]), "");
    assert_bad(
        "overflow.vol",
        &vol_bytes(usize::MAX / 2, 4, 4, 2, &[1u8; 10]),
        "",
    );
    assert_bad(
        "empty.vol",
        &vol_bytes(4, 4, 4, 2, &[0u8; 64]),
        "empty object",
    );
    assert_bad(
        "version9.vol",
        &vol_bytes(4, 4, 4, 9, &[0u8; 64]),
        "version",
    );
    assert_bad(
        "corrupt.vol",
        &vol_bytes(4, 4, 4, 3, &[0x78, 0x9c, 1, 2, 3, 4]),
        "zlib",
    );
}

#[test]
fn full_object_in_ignore_mode_is_an_error_and_fine_in_background_mode() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("full.vol");
    std::fs::write(&input, vol_bytes(4, 4, 4, 2, &[255u8; 64])).unwrap();
    let out = dir.path().join("dt.u32");
    let o = hdma(&[
        "edt",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--border",
        "ignore",
        "--backend",
        "cpu",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("border mode 'ignore'"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
    let o = hdma(&[
        "edt",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dt: Vec<u32> = std::fs::read(&out)
        .unwrap()
        .chunks(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // Outside the grid is background: the DT² of a 4³ full cube is the squared distance to
    // the nearest face beyond the grid.
    assert_eq!(dt[0], 1);
    assert_eq!(dt[1 + 4 * (1 + 4)], 4);
}

#[test]
fn outputs_are_never_overwritten_silently() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("balls.txt");
    std::fs::write(&out, "mine").unwrap();
    let o = hdma(&[
        "rdma",
        "--shape",
        "ball:12",
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "mine");
    let o = hdma(&[
        "rdma",
        "--shape",
        "ball:12",
        "--out",
        out.to_str().unwrap(),
        "--force",
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&out).unwrap().lines().count() > 0);
    // Output equal to the input.
    let vol = dir.path().join("in.vol");
    std::fs::write(&vol, vol_bytes(4, 4, 4, 2, &[255u8; 64])).unwrap();
    let o = hdma(&[
        "edt",
        vol.to_str().unwrap(),
        "--out",
        vol.to_str().unwrap(),
        "--force",
        "--backend",
        "cpu",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("overwrite the input"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&vol).unwrap(),
        vol_bytes(4, 4, 4, 2, &[255u8; 64])
    );
}

#[test]
fn default_job_builds_a_tree_and_build_then_verify_agree() {
    let o = hdma(&["--backend", "cpu"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("spheres") && s.contains("error %"), "{s}");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.json");
    let input = data("dgtal/cat10.vol");
    for alg in ["reversible", "extended"] {
        let o = hdma(&[
            "build",
            input.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--force",
            "--algorithm",
            alg,
            "--backend",
            "cpu",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let o = hdma(&["verify", out.to_str().unwrap(), input.to_str().unwrap()]);
        let s = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{s}");
        assert!(s.contains("G1 coverage: holds"), "{s}");
    }
    // A tree checked against another object fails.
    let other = data("dgtal/bunny-32.vol");
    let o = hdma(&["verify", out.to_str().unwrap(), other.to_str().unwrap()]);
    assert!(!o.status.success());
}

#[test]
fn verify_catches_a_tampered_tree() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.json");
    let o = hdma(&[
        "build",
        "--shape",
        "torus:32",
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The default (tight) tree: a shrunk sphere breaks coverage, chains and the claimed error.
    let mut tree: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let levels = tree["levels"].as_array_mut().unwrap();
    let r = levels[1]["spheres"][0]["radius"].as_f64().unwrap();
    levels[1]["spheres"][0]["radius"] = serde_json::json!(r * 0.5);
    std::fs::write(&out, serde_json::to_vec(&tree).unwrap()).unwrap();
    let o = hdma(&["verify", out.to_str().unwrap(), "--shape", "torus:32"]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "{s}");
    assert!(
        s.contains("G1 coverage: FAILS") && s.contains("G2p path coverage: FAILS"),
        "{s}"
    );
    assert!(s.contains("problem: level 1: the file claims"), "{s}");
    // An extended tree: nesting (G2) must fail.
    let o = hdma(&[
        "build",
        "--shape",
        "torus:32",
        "--out",
        out.to_str().unwrap(),
        "--force",
        "--algorithm",
        "extended",
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut tree: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    // Shrink one sphere of a middle level: nesting (G2) must fail.
    let levels = tree["levels"].as_array_mut().unwrap();
    let mid = levels.len() / 2;
    let r = levels[mid]["spheres"][0]["radius"].as_f64().unwrap();
    levels[mid]["spheres"][0]["radius"] = serde_json::json!(r * 0.5);
    std::fs::write(&out, serde_json::to_vec(&tree).unwrap()).unwrap();
    let o = hdma(&["verify", out.to_str().unwrap(), "--shape", "torus:32"]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "{s}");
    assert!(s.contains("G2 nesting: FAILS"), "{s}");
    // A file that is not a tree.
    std::fs::write(&out, b"{\"levels\": 3}").unwrap();
    let o = hdma(&["verify", out.to_str().unwrap(), "--shape", "torus:32"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("t.json"), "{}", stderr(&o));
}

#[test]
fn render_draws_a_level_as_png() {
    if crate::common::may_skip_gpu() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let tree = dir.path().join("t.json");
    let png = dir.path().join("t.png");
    let o = hdma(&[
        "build",
        "--shape",
        "torus:24",
        "--out",
        tree.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = hdma(&[
        "render",
        tree.to_str().unwrap(),
        "--shape",
        "torus:24",
        "--views",
        "2",
        "--size",
        "64",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(
        u32::from_be_bytes(bytes[16..20].try_into().unwrap()),
        128,
        "two 64-pixel views side by side"
    );
    // A level the tree does not have is an error, and the PNG is not replaced without --force.
    let o = hdma(&[
        "render",
        tree.to_str().unwrap(),
        "--shape",
        "torus:24",
        "--level",
        "40",
        "--out",
        png.to_str().unwrap(),
        "--force",
    ]);
    assert!(!o.status.success());
    let o = hdma(&[
        "render",
        tree.to_str().unwrap(),
        "--shape",
        "torus:24",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--force"));
    assert_eq!(std::fs::read(&png).unwrap(), bytes);
}

fn mkfifo(p: &Path) {
    let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo");
}

fn file_type(p: &Path) -> std::fs::FileType {
    std::fs::symlink_metadata(p).unwrap().file_type()
}

/// Issue 13, special outputs: a character device (a private copy of /dev/null where this
/// runs as root), a FIFO with a reader and a symlink are written through, never replaced by
/// a regular file; a FIFO without a reader is an error, not a hang.
#[test]
fn special_outputs_are_written_through_never_replaced() {
    use std::os::unix::fs::FileTypeExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let build_to = |out: &Path, force: bool| {
        let mut a = vec![
            "build",
            "--shape",
            "ball:8",
            "--backend",
            "cpu",
            "-o",
            out.to_str().unwrap(),
        ];
        if force {
            a.push("--force");
        }
        hdma(&a)
    };
    // A character device of our own (root only), else /dev/null itself (nothing can
    // replace it without root).
    let null = d.join("null");
    let c = std::ffi::CString::new(null.to_str().unwrap()).unwrap();
    let made = unsafe { libc::mknod(c.as_ptr(), libc::S_IFCHR | 0o666, libc::makedev(1, 3)) } == 0;
    let null = if made {
        null
    } else {
        PathBuf::from("/dev/null")
    };
    for force in [false, true] {
        let r = build_to(&null, force);
        assert!(r.status.success(), "{}", stderr(&r));
        assert!(
            file_type(&null).is_char_device(),
            "{} replaced",
            null.display()
        );
    }
    assert!(std::fs::read_dir(d).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains("tmp")));

    // A FIFO with a reader gets the tree; the FIFO stays a FIFO.
    let fifo = d.join("pipe.json");
    mkfifo(&fifo);
    let f2 = fifo.clone();
    let reader = std::thread::spawn(move || {
        // Opening for reading waits for the writer.
        std::fs::read(&f2).unwrap()
    });
    // Give the reader time to open (the writer refuses a FIFO nobody reads).
    let t = std::time::Instant::now();
    let mut r = build_to(&fifo, false);
    while !r.status.success() && t.elapsed() < std::time::Duration::from_secs(20) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        r = build_to(&fifo, false);
    }
    assert!(r.status.success(), "{}", stderr(&r));
    let bytes = reader.join().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(v["format"], "hdma-sphere-tree");
    assert!(file_type(&fifo).is_fifo());
    // Nobody reads now: an error naming it, at once.
    let t = std::time::Instant::now();
    let r = build_to(&fifo, false);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        stderr(&r).contains("it is a FIFO that no process reads"),
        "{}",
        stderr(&r)
    );
    assert!(t.elapsed() < std::time::Duration::from_secs(20));

    // A symlink: its target is replaced (with --force), the link stays a link.
    let target = d.join("real.json");
    std::fs::write(&target, b"old").unwrap();
    let link = d.join("link.json");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let r = build_to(&link, false);
    assert_eq!(r.status.code(), Some(2), "exists without --force");
    assert_eq!(std::fs::read(&target).unwrap(), b"old");
    let r = build_to(&link, true);
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(file_type(&link).is_symlink());
    assert!(std::fs::read(&target).unwrap().starts_with(b"{"));
    // A dangling link is refused.
    let dangling = d.join("dangling.json");
    std::os::unix::fs::symlink(d.join("nowhere/x.json"), &dangling).unwrap();
    let r = build_to(&dangling, true);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        stderr(&r).contains("which does not exist"),
        "{}",
        stderr(&r)
    );
    assert!(file_type(&dangling).is_symlink());
}

/// Issue 13, special inputs: a FIFO, a symlink to /dev/zero and a header padded to 4 GB
/// (sparse) are refused at once with the file named; nothing hangs or reads without bound.
#[test]
fn special_and_padded_inputs_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fifo = d.join("pipe.vol");
    mkfifo(&fifo);
    let zero = d.join("zero.vol");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let padded = d.join("padded.vol");
    let bytes = vol_bytes(8, 8, 8, 2, &[1u8; 512]);
    let header = (bytes.len() - 512) as u64;
    std::fs::write(&padded, &bytes).unwrap();
    let f = std::fs::File::options().write(true).open(&padded).unwrap();
    f.set_len(4 << 30).unwrap();
    drop(f);
    let out = d.join("t.json");
    let padded_msg = format!(
        "expected 512 bytes of voxel data, found {}",
        (4u64 << 30) - header
    );
    let pgm = d.join("padded.pgm3d");
    let head = b"P3D\n8 8 8\n255\n";
    std::fs::write(&pgm, [head.as_slice(), &[1u8; 512]].concat()).unwrap();
    let f = std::fs::File::options().write(true).open(&pgm).unwrap();
    f.set_len(4 << 30).unwrap();
    drop(f);
    let pgm_msg = format!(
        "expected 512 bytes of voxel data, found {}",
        (4u64 << 30) - head.len() as u64
    );
    for (input, msg) in [
        (&fifo, "not a regular file (a FIFO)"),
        (&zero, "not a regular file (a character device)"),
        (&padded, padded_msg.as_str()),
        (&pgm, pgm_msg.as_str()),
    ] {
        let t = std::time::Instant::now();
        let r = hdma(&[
            "build",
            input.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--backend",
            "cpu",
        ]);
        assert!(t.elapsed() < std::time::Duration::from_secs(10));
        assert_eq!(r.status.code(), Some(2));
        let e = stderr(&r);
        assert!(
            e.contains(input.to_str().unwrap()) && e.contains(msg),
            "{e}"
        );
        assert!(!out.exists());
    }
}

/// Issue 13, the verifier cannot be fooled: ≥ 25 kinds of tampering of real trees (geometry,
/// structure, reported figures, extreme numbers), each caught, each under a second, with the
/// level, sphere and field named where there is one.
#[test]
fn verify_catches_every_kind_of_tampering_quickly() {
    use hdma::tree::{build, Algorithm, BuildOptions, SphereTree};
    let grid = hdma::shapes::parse_shape("ball:12").unwrap();
    let make = |algorithm: Algorithm, nested: bool| -> SphereTree {
        let opts = BuildOptions {
            algorithm,
            nested,
            ..Default::default()
        };
        build(&mut hdma::backend::CpuBackend, &grid, &opts, &mut |_| {})
            .unwrap()
            .0
    };
    let tight = make(Algorithm::Tight, false);
    let nested = make(Algorithm::Tight, true);
    let extended = make(Algorithm::Extended, false);
    for t in [&tight, &nested, &extended] {
        let r = hdma::verify::verify(t, &grid);
        assert!(r.ok(), "the untouched tree verifies: {:?}", r.problems);
    }
    type Tamper = Box<dyn Fn(&mut SphereTree)>;
    let last = |t: &SphereTree| t.levels.len() - 1;
    // (what, tree, tampering, a phrase the problems must hold; "" = a failed guarantee)
    let cases: Vec<(&str, &SphereTree, Tamper, &str)> = vec![
        (
            "root 10¹² voxels away with a radius to match",
            &tight,
            Box::new(|t| {
                t.levels[0].spheres[0].center[0] = 1e12;
                t.levels[0].spheres[0].radius = 1e12 + 100.0;
            }),
            "level 0 sphere 0: center[0]",
        ),
        (
            "root centre NaN",
            &tight,
            Box::new(|t| t.levels[0].spheres[0].center[1] = f64::NAN),
            "level 0 sphere 0: center[1]",
        ),
        (
            "root radius infinite",
            &tight,
            Box::new(|t| t.levels[0].spheres[0].radius = f64::INFINITY),
            "level 0 sphere 0: radius",
        ),
        (
            "root radius f64::MAX",
            &tight,
            Box::new(|t| t.levels[0].spheres[0].radius = f64::MAX),
            "level 0 sphere 0: radius",
        ),
        (
            "leaf radius 0",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[3].radius = 0.0
            }),
            "sphere 3: radius",
        ),
        (
            "leaf radius shrunk by 0.2",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[5].radius -= 0.2
            }),
            "sphere 5: radius",
        ),
        (
            "leaf radius grown by 0.3",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[5].radius += 0.3
            }),
            "does not match r2",
        ),
        (
            "leaf r2 near 2⁶³",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[0].r2 = i64::MAX - 1
            }),
            "sphere 0: r2",
        ),
        (
            "leaf r2 0",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[0].r2 = 0
            }),
            "sphere 0: leaf r2 0",
        ),
        (
            "leaf r2 negative",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[0].r2 = -5
            }),
            "sphere 0: r2 -5",
        ),
        (
            "leaf r2 grown, radius to match",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                let s = &mut t.levels[l].spheres[7];
                s.r2 += 6;
                s.radius = hdma::verify::leaf_radius(s.r2, 3).unwrap();
            }),
            "",
        ),
        (
            "leaf grid off its centre",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[2].grid[0] += 1
            }),
            "grid and centre disagree",
        ),
        (
            "leaf moved to a background voxel",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                let s = &mut t.levels[l].spheres[0];
                s.grid = vec![0, 0, 0];
                s.center = vec![0.0, 0.0, 0.0];
            }),
            "is not an object voxel",
        ),
        (
            "leaf grid outside the grid",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                t.levels[l].spheres[0].grid[2] = 4_000_000_000
            }),
            "sphere 0: grid",
        ),
        (
            "middle sphere shrunk",
            &tight,
            Box::new(|t| {
                for s in &mut t.levels[1].spheres {
                    s.radius *= 0.5
                }
            }),
            "",
        ),
        (
            "middle sphere moved 3 voxels",
            &tight,
            Box::new(|t| t.levels[1].spheres[0].center[0] += 3.0),
            "",
        ),
        (
            "nested child grown past its parent",
            &nested,
            // 0.01 voxel past the parent's far side (the child need not touch it untampered).
            Box::new(|t| {
                let c = t.levels[1].spheres[0].clone();
                let p = &t.levels[0].spheres[c.parent.unwrap() as usize];
                let dd: f64 = p
                    .center
                    .iter()
                    .zip(&c.center)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt();
                t.levels[1].spheres[0].radius = p.radius - dd + 0.01;
            }),
            "",
        ),
        (
            "nested child 10⁻⁶ voxel past its parent",
            &nested,
            Box::new(|t| {
                let c = t.levels[1].spheres[0].clone();
                let p = &t.levels[0].spheres[c.parent.unwrap() as usize];
                let dd: f64 = p
                    .center
                    .iter()
                    .zip(&c.center)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt();
                t.levels[1].spheres[0].radius = p.radius - dd + 1e-6;
            }),
            "",
        ),
        (
            "extended tree: a sphere dropped",
            &extended,
            Box::new(|t| {
                t.levels[1].spheres.pop();
            }),
            "",
        ),
        (
            "parent index out of range",
            &tight,
            Box::new(|t| t.levels[1].spheres[0].parent = Some(99)),
            "parent 99 out of range",
        ),
        (
            "root with a parent",
            &tight,
            Box::new(|t| t.levels[0].spheres[0].parent = Some(0)),
            "level 0 sphere 0 has a parent",
        ),
        (
            "sphere without parent",
            &tight,
            Box::new(|t| t.levels[1].spheres[0].parent = None),
            "level 1 sphere 0 has no parent",
        ),
        (
            "dag parents out of range",
            &tight,
            Box::new(|t| t.levels[1].spheres[0].dag_parents = Some(vec![7])),
            "dag_parents",
        ),
        (
            "levels repeated 200 times",
            &tight,
            Box::new(|t| {
                let l = t.levels[0].clone();
                t.levels.extend(std::iter::repeat_n(l, 200))
            }),
            "levels: at most",
        ),
        (
            "an empty level",
            &tight,
            Box::new(|t| t.levels[1].spheres.clear()),
            "level 1: no sphere",
        ),
        (
            "level dims wrong",
            &tight,
            Box::new(|t| t.levels[1].dims = vec![1, 1, 1]),
            "level 1: dims",
        ),
        (
            "level scale 0",
            &extended,
            Box::new(|t| t.levels[0].scale = 0),
            "level 0: scale 0",
        ),
        (
            "level scale 2⁶⁴−1",
            &extended,
            Box::new(|t| t.levels[0].scale = u64::MAX),
            "out of range",
        ),
        (
            "centre with 2 axes",
            &tight,
            Box::new(|t| {
                t.levels[1].spheres[0].center.pop();
            }),
            "level 1 sphere 0: center has 2 axes",
        ),
        (
            "more spheres than object voxels",
            &tight,
            Box::new(move |t| {
                let l = last(t);
                let s = t.levels[l].spheres[0].clone();
                t.levels[l].spheres.extend(std::iter::repeat_n(s, 5000));
            }),
            "more than the",
        ),
        (
            "object_voxels wrong",
            &tight,
            Box::new(|t| t.object_voxels += 1),
            "object_voxels",
        ),
        (
            "error_percent wrong",
            &tight,
            Box::new(|t| t.levels[0].error_percent += 1.0),
            "level 0: error_percent",
        ),
        (
            "error_percent NaN",
            &tight,
            Box::new(|t| t.levels[1].error_percent = f64::NAN),
            "level 1: error_percent",
        ),
        (
            "extra_voxels wrong",
            &tight,
            Box::new(|t| t.levels[1].extra_voxels += 1),
            "level 1: the file claims",
        ),
        (
            "factor 0",
            &extended,
            Box::new(|t| t.factor = 0),
            "factor 0",
        ),
        (
            "factor 2⁶⁴−1",
            &extended,
            Box::new(|t| t.factor = usize::MAX),
            "factor",
        ),
        (
            "version 2",
            &tight,
            Box::new(|t| t.version = 2),
            "version 2",
        ),
        (
            "dims of another grid",
            &tight,
            Box::new(|t| t.dims = vec![12, 12, 13]),
            "tree is for a grid",
        ),
    ];
    assert!(cases.len() >= 25);
    let mut missed = Vec::new();
    for (what, tree, tamper, phrase) in &cases {
        let mut t = (*tree).clone();
        tamper(&mut t);
        let start = std::time::Instant::now();
        let r = hdma::verify::verify(&t, &grid);
        let took = start.elapsed();
        let text = r.problems.join("; ");
        if r.ok() || !text.contains(phrase) || took > std::time::Duration::from_secs(1) {
            missed.push(format!("{what}: ok={} in {took:?}: {text}", r.ok()));
        }
    }
    assert!(
        missed.is_empty(),
        "{} missed:\n{}",
        missed.len(),
        missed.join("\n")
    );
}

/// Issue 13, a killed `build`: killed at 20 random moments (three formats each time), then run
/// again, the folder holds exactly a clean run's files, byte for byte, and no temporary.
#[test]
fn killed_builds_leave_nothing_a_rerun_does_not_clean() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = |out: &Path| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_hdma"));
        c.args([
            "build",
            "--shape",
            "balls:40",
            "--backend",
            "cpu",
            "--force",
        ])
        .args([
            "--format", "json", "--format", "sph", "--format", "flat", "-o",
        ])
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
        c
    };
    let files = |sub: &Path| -> std::collections::BTreeMap<String, Vec<u8>> {
        std::fs::read_dir(sub)
            .unwrap()
            .map(|e| e.unwrap())
            .map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                (n, std::fs::read(e.path()).unwrap())
            })
            .collect()
    };
    let (clean, killed) = (d.join("clean"), d.join("killed"));
    std::fs::create_dir_all(&clean).unwrap();
    std::fs::create_dir_all(&killed).unwrap();
    let t = std::time::Instant::now();
    assert!(run(&clean.join("t.json")).status().unwrap().success());
    let took = t.elapsed().as_micros() as u64;
    let reference = files(&clean);
    assert_eq!(reference.len(), 3);
    let mut x = common::seed() | 1;
    for _ in 0..20 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let mut child = run(&killed.join("t.json")).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_micros(x % (took + 1)));
        let _ = child.kill();
        child.wait().unwrap();
    }
    assert!(run(&killed.join("t.json")).status().unwrap().success());
    assert!(files(&killed) == reference, "{:?}", files(&killed).keys());
}

/// Issue 15: `--backend auto` runs on the CPU where every adapter is a CPU device (lavapipe,
/// llvmpipe, SwiftShader), on the GPU where there is another one; `-v` says which and why.
#[test]
fn backend_auto_takes_the_faster_backend() {
    let opts = hdma::gpu::AdapterOptions::from_env();
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = opts.backends;
    let instance = wgpu::Instance::new(desc);
    let types: Vec<wgpu::DeviceType> =
        pollster::block_on(instance.enumerate_adapters(opts.backends))
            .iter()
            .filter(|a| match &opts.adapter_name {
                Some(n) => a.get_info().name.to_lowercase().contains(&n.to_lowercase()),
                None => true,
            })
            .map(|a| a.get_info().device_type)
            .collect();
    drop(instance);
    let o = hdma(&["-v", "build", "--shape", "ball:12"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let why: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("hdma: backend auto: "))
        .collect();
    if types.is_empty() {
        assert!(why.is_empty(), "{err}");
        assert!(err.contains("running on the CPU"), "{err}");
    } else if types.iter().all(|t| *t == wgpu::DeviceType::Cpu) {
        assert_eq!(why.len(), 1, "{err}");
        assert!(why[0].starts_with("hdma: backend auto: cpu: "), "{err}");
        assert!(err.contains("hdma: device: cpu"), "{err}");
    } else {
        assert_eq!(why.len(), 1, "{err}");
        assert!(why[0].starts_with("hdma: backend auto: gpu: "), "{err}");
    }
}

/// A reader that closes the pipe early (`hdma build … -v 2>&1 | head -1`) ends the process as
/// it ends other Unix tools (SIGPIPE), never with a panic (exit 101) and no output file.
#[cfg(unix)]
#[test]
fn a_closed_pipe_is_not_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tree.json");
    for closed in ["stdout", "stderr"] {
        let mut c = Command::new(env!("CARGO_BIN_EXE_hdma"));
        c.args([
            "build",
            "--shape",
            "torus:48",
            "--backend",
            "cpu",
            "-v",
            "--out",
        ])
        .arg(&out)
        .stdin(Stdio::null());
        let pipe = || Stdio::piped();
        if closed == "stdout" {
            c.stdout(pipe()).stderr(Stdio::null());
        } else {
            c.stderr(pipe()).stdout(Stdio::null());
        }
        let mut child = c.spawn().unwrap();
        // Close the read end before the build prints anything.
        drop(child.stdout.take());
        drop(child.stderr.take());
        let st = child.wait().unwrap();
        assert_ne!(st.code(), Some(101), "{closed} closed: a panic ({st:?})");
        // Either the build printed into the closed pipe and ended by SIGPIPE, or it printed
        // nothing there and finished.
        assert!(
            st.signal() == Some(libc::SIGPIPE) || st.success(),
            "{closed} closed: {st:?}"
        );
        let _ = std::fs::remove_file(&out);
    }
}

/// A level left out because it holds no less excess than a coarser one is said on `-v`, with
/// both excesses, and is absent from the tree (sphere-30: one sphere beats 8 and 64).
#[test]
fn a_level_left_out_is_said() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tree.json");
    let input = data("volgallery/sphere-30.vol");
    let o = hdma(&[
        "--backend",
        "cpu",
        "-v",
        "build",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let said: Vec<&str> = err.lines().filter(|l| l.contains(" left out: ")).collect();
    assert!(!said.is_empty(), "no level said left out: {err}");
    let tree: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let sizes: Vec<usize> = tree["levels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["spheres"].as_array().unwrap().len())
        .collect();
    for line in said {
        let n: usize = line
            .split("level of ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no size in {line:?}"));
        assert!(!sizes.contains(&n), "{line:?} but the tree has {sizes:?}");
        assert!(line.contains("% excess, no less than the "), "{line:?}");
    }
}
