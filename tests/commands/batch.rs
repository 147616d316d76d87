//! `hdma batch`: a batch of 40+ items with broken files mixed in completes and records the
//! broken ones; a rerun builds nothing; a killed run leaves no partial output and the rerun
//! finishes; shards 1/3 + 2/3 + 3/3 give exactly the unsharded outputs.
use crate::common::hdma;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(rel)
}

/// A manifest of 44 items: 36 generated shapes, 5 DGtal volumes, 3 broken files.
fn make_inputs(dir: &Path) -> PathBuf {
    let mut lines = Vec::new();
    for (i, name) in ["ball", "ellipsoid", "torus", "box", "balls", "ring"]
        .iter()
        .enumerate()
    {
        for k in 0..6 {
            let size = 10 + 3 * k + i;
            let spec = if *name == "ring" {
                format!("shape:ring:{size}x{}", size + 5)
            } else {
                format!("shape:{name}:{size}")
            };
            lines.push(spec);
        }
    }
    for v in [
        "dgtal/cat10.vol",
        "dgtal/bunny-32.vol",
        "dgtal/synthetic_ball16_r7.vol",
        "dgtal/test.longvol",
        "volgallery/bunny-64.vol",
    ] {
        lines.push(data(v).display().to_string());
    }
    let broken = dir.join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(
        broken.join("truncated.vol"),
        b"X: 4\nY: 4\nZ: 4\nVersion: 2\n.\n\x01\x02",
    )
    .unwrap();
    std::fs::write(broken.join("garbage.pgm3d"), b"P9 what").unwrap();
    std::fs::write(
        broken.join("empty.vol"),
        [b"X: 2\nY: 2\nZ: 2\nVersion: 2\n.\n".as_slice(), &[0u8; 8]].concat(),
    )
    .unwrap();
    lines.push("broken".into()); // a folder, relative to the manifest
    let manifest = dir.join("inputs.txt");
    std::fs::write(&manifest, lines.join("\n") + "\n# end\n").unwrap();
    manifest
}

fn outputs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".json"))
        .map(|n| (n.clone(), std::fs::read(dir.join(&n)).unwrap()))
        .collect()
}

fn temps(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.contains(".tmp."))
        .collect()
}

fn summary_lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn batch_resume_kill_and_shards() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = make_inputs(dir.path());
    let m = manifest.to_str().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();

    // First run: broken items recorded, the batch goes on and exits non-zero.
    let r = hdma(&["batch", m, "--out-dir", o, "--backend", "cpu"]);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(
        r.status.code(),
        Some(1),
        "{stdout}\n{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(
        stdout.contains("44 items: 41 built, 0 skipped, 3 failed"),
        "{stdout}"
    );
    let first = outputs(&out);
    assert_eq!(first.len(), 41);
    for (name, bytes) in &first {
        let t: serde_json::Value =
            serde_json::from_slice(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t["format"], "hdma-sphere-tree");
    }
    let lines = summary_lines(&out.join("summary.jsonl"));
    let failed: Vec<_> = lines.iter().filter(|l| l["status"] == "failed").collect();
    assert_eq!(failed.len(), 3);
    for f in &failed {
        assert!(f["input"].as_str().unwrap().contains("broken"), "{f}");
        assert!(!f["error"].as_str().unwrap().is_empty());
    }
    let built: Vec<_> = lines.iter().filter(|l| l["status"] == "built").collect();
    assert!(built
        .iter()
        .all(|l| l["spheres_per_level"].as_array().unwrap().len() >= 1
            && l["seconds"]["build"].as_f64().unwrap() >= 0.0));

    // Rerun: nothing is rebuilt, nothing changes.
    let r = hdma(&["batch", m, "--out-dir", o, "--backend", "cpu"]);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(stdout.contains("0 built, 41 skipped, 3 failed"), "{stdout}");
    assert_eq!(outputs(&out), first);

    // Killed mid-run: whatever is there is complete; the rerun finishes the set.
    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_hdma"))
        .args([
            "batch",
            m,
            "--out-dir",
            killed.to_str().unwrap(),
            "--backend",
            "cpu",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(60) {
        if killed.exists() && outputs(&killed).len() >= 5 {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let partial = outputs(&killed);
    assert!(
        partial.len() < 41,
        "the run should have been killed before the end"
    );
    for (name, bytes) in &partial {
        assert_eq!(
            Some(bytes),
            first.get(name),
            "{name}: complete and identical after a kill"
        );
    }
    let r = hdma(&[
        "batch",
        m,
        "--out-dir",
        killed.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert_eq!(outputs(&killed), first);
    assert!(
        temps(&killed).is_empty(),
        "stale temporary files: {:?}",
        temps(&killed)
    );

    // Shards cover the set exactly once.
    let sharded = dir.path().join("sharded");
    let mut seen = 0;
    for i in 1..=3 {
        let s = format!("{i}/3");
        let r = hdma(&[
            "batch",
            m,
            "--out-dir",
            sharded.to_str().unwrap(),
            "--shard",
            &s,
            "--backend",
            "cpu",
        ]);
        assert!(r.status.code().is_some());
        seen += summary_lines(&sharded.join(format!("summary-{i}-of-3.jsonl"))).len();
    }
    assert_eq!(seen, 44);
    assert_eq!(outputs(&sharded), first);
}

#[test]
fn batch_on_the_gpu_matches_the_cpu() {
    if crate::common::may_skip_gpu() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (g, c) = (dir.path().join("g"), dir.path().join("c"));
    let inputs = [
        "shape:torus:20",
        "shape:balls:24",
        &data("dgtal/cat10.vol").display().to_string(),
    ]
    .map(String::from);
    let mut args = vec!["batch".to_string()];
    args.extend(inputs.iter().cloned());
    for (d, b) in [(&g, "gpu"), (&c, "cpu")] {
        let mut a = args.clone();
        a.extend([
            "--out-dir".into(),
            d.display().to_string(),
            "--backend".into(),
            b.into(),
        ]);
        let r = Command::new(env!("CARGO_BIN_EXE_hdma"))
            .args(&a)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    assert_eq!(outputs(&g), outputs(&c));
    assert_eq!(outputs(&g).len(), 3);
}

#[test]
fn bad_shard_and_missing_input_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("o");
    let r = hdma(&[
        "batch",
        "shape:ball:8",
        "--out-dir",
        o.to_str().unwrap(),
        "--shard",
        "4/3",
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("shard '4/3'"));
    let r = hdma(&[
        "batch",
        "/nonexistent/x.vol",
        "--out-dir",
        o.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("/nonexistent/x.vol"));
}

fn stderr_of(r: &Output) -> String {
    String::from_utf8_lossy(&r.stderr).into_owned()
}

fn stdout_of(r: &Output) -> String {
    String::from_utf8_lossy(&r.stdout).into_owned()
}

/// Issue 13, batch identity: a rerun skips only what was built from the same bytes with the
/// same options; a changed option, changed input bytes (even with the old size and mtime) or
/// a changed output is rebuilt, and the reason is printed. A user's file that looks like a
/// temporary is left alone.
#[test]
fn resume_rebuilds_what_changed_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("cat.vol");
    // An 8³ Version 2 volume: a 4³ cube and one more voxel (flipped below).
    let mut body = vec![0u8; 512];
    for z in 2..6 {
        for y in 2..6 {
            for x in 2..6 {
                body[x + 8 * y + 64 * z] = 9;
            }
        }
    }
    body[6 + 8 * 3 + 64 * 3] = 9;
    let mut vol = b"X: 8\nY: 8\nZ: 8\nVersion: 2\n.\n".to_vec();
    vol.extend_from_slice(&body);
    std::fs::write(&input, &vol).unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let thesis = out.join(".thesis.tmp.2024-draft.tex");
    std::fs::write(&thesis, b"my thesis").unwrap();
    let run = |extra: &[&str]| {
        let mut a = vec![
            "batch",
            input.to_str().unwrap(),
            "shape:ball:8",
            "--out-dir",
            out.to_str().unwrap(),
            "--backend",
            "cpu",
        ];
        a.extend_from_slice(extra);
        let r = hdma(&a);
        assert!(r.status.success(), "{}", stderr_of(&r));
        r
    };
    let r = run(&[]);
    assert!(
        stdout_of(&r).contains("2 built, 0 skipped"),
        "{}",
        stdout_of(&r)
    );
    assert!(out.join("cat.json.hdma-id").is_file());
    let first = outputs(&out);
    let r = run(&[]);
    assert!(
        stdout_of(&r).contains("0 built, 2 skipped"),
        "{}",
        stdout_of(&r)
    );
    assert_eq!(outputs(&out), first);

    // Every tree-changing option is part of the identity.
    let r = run(&["--algorithm", "reversible", "--factor", "3"]);
    assert!(
        stdout_of(&r).contains("2 built, 0 skipped"),
        "{}",
        stdout_of(&r)
    );
    let e = stderr_of(&r);
    assert!(
        e.contains("options changed: algorithm tight -> reversible, factor 2 -> 3"),
        "{e}"
    );
    let t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("cat.json")).unwrap()).unwrap();
    assert_eq!(t["algorithm"], "reversible");
    let r = run(&["--algorithm", "reversible", "--factor", "3"]);
    assert!(
        stdout_of(&r).contains("0 built, 2 skipped"),
        "{}",
        stdout_of(&r)
    );
    let r = run(&[
        "--algorithm",
        "reversible",
        "--factor",
        "3",
        "--threshold",
        "7",
    ]);
    assert!(
        stdout_of(&r).contains("1 built, 1 skipped"),
        "{}",
        stdout_of(&r)
    );
    assert!(
        stderr_of(&r).contains("threshold 0 -> 7"),
        "{}",
        stderr_of(&r)
    );

    // Changed input bytes, same size and mtime: rebuilt (the content hash decides).
    let f = std::fs::File::options().write(true).open(&input).unwrap();
    let mtime = f.metadata().unwrap().modified().unwrap();
    let mut bytes = std::fs::read(&input).unwrap();
    let at = bytes.len() - 512 + 6 + 8 * 3 + 64 * 3;
    bytes[at] = 0;
    std::fs::write(&input, &bytes).unwrap();
    f.set_modified(mtime).unwrap();
    drop(f);
    let r = run(&[
        "--algorithm",
        "reversible",
        "--factor",
        "3",
        "--threshold",
        "7",
    ]);
    assert!(
        stdout_of(&r).contains("1 built, 1 skipped"),
        "{}",
        stdout_of(&r)
    );
    assert!(
        stderr_of(&r).contains("the input's content changed"),
        "{}",
        stderr_of(&r)
    );
    let s = summary_lines(&out.join("summary.jsonl"));
    let last = s.iter().rev().find(|l| l["status"] == "built").unwrap();
    assert_eq!(last["reason"], "the input's content changed");

    // A changed output is rebuilt.
    let mut t = std::fs::read(out.join("shape-ball-8.json")).unwrap();
    t.push(b' ');
    std::fs::write(out.join("shape-ball-8.json"), &t).unwrap();
    let r = run(&[
        "--algorithm",
        "reversible",
        "--factor",
        "3",
        "--threshold",
        "7",
    ]);
    assert!(
        stdout_of(&r).contains("1 built, 1 skipped"),
        "{}",
        stdout_of(&r)
    );
    assert!(
        stderr_of(&r).contains("shape-ball-8.json changed since it was built"),
        "{}",
        stderr_of(&r)
    );
    assert_eq!(std::fs::read(&thesis).unwrap(), b"my thesis");
    assert!(temps(&out).iter().all(|t| t.starts_with(".thesis")));
}

/// Issue 13, output names: non-UTF-8 names stay apart, same-named inputs in different
/// folders get distinct 128-bit suffixes, one file by several paths is one item, and two
/// inputs that would still write one file are refused naming both.
#[test]
fn output_names_never_collide() {
    use std::os::unix::ffi::OsStrExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let a = d.join(std::ffi::OsStr::from_bytes(b"caf\xe9.vol"));
    let b = d.join(std::ffi::OsStr::from_bytes(b"caf\xe8.vol"));
    for p in [&a, &b] {
        std::fs::write(p, b"").unwrap();
    }
    std::fs::create_dir_all(d.join("s1")).unwrap();
    std::fs::create_dir_all(d.join("s2")).unwrap();
    std::fs::write(d.join("s1/x.vol"), b"").unwrap();
    std::fs::write(d.join("s2/x.vol"), b"").unwrap();
    std::fs::write(d.join("s2/X.vol"), b"").unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // The folder holds everything once; s1/x.vol comes again by two more paths.
    let inputs = vec![s(d), s(&d.join("s1/x.vol")), s(&d.join("s2/../s1/x.vol"))];
    let items = hdma::batch::collect_items(&inputs).unwrap();
    let names: Vec<&str> = items.iter().map(|i| i.output.as_str()).collect();
    assert_eq!(items.len(), 5, "{names:?}");
    let mut uniq: Vec<String> = names.iter().map(|n| n.to_lowercase()).collect();
    uniq.sort();
    uniq.dedup();
    assert_eq!(uniq.len(), 5, "{names:?}");
    assert!(
        names.contains(&"caf%E9.json") && names.contains(&"caf%E8.json"),
        "{names:?}"
    );
    for n in names.iter().filter(|n| n.to_lowercase().starts_with("x-")) {
        assert_eq!(n.len(), "x-.json".len() + 32, "{n}");
    }
    hdma::batch::check_names(&items, &[]).unwrap();

    // Still ambiguous: refused before any work, naming both.
    std::fs::write(d.join("y.vol"), b"").unwrap();
    std::fs::write(d.join("y.json.urdf"), b"").unwrap();
    let items =
        hdma::batch::collect_items(&[s(&d.join("y.vol")), s(&d.join("y.json.urdf"))]).unwrap();
    let e = hdma::batch::check_names(&items, &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("y.vol") && e.contains("y.json.urdf") && e.contains("would both write y.json"),
        "{e}"
    );
    let out = d.join("o");
    let r = hdma(&[
        "batch",
        &s(&d.join("y.vol")),
        &s(&d.join("y.json.urdf")),
        "--out-dir",
        &s(&out),
        "--backend",
        "cpu",
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr_of(&r));
    assert!(
        stderr_of(&r).contains("would both write y.json"),
        "{}",
        stderr_of(&r)
    );
    assert!(
        !out.exists(),
        "nothing is created before the names are checked"
    );
}

/// Issue 13, temporaries: cleanup removes exactly hdma's own abandoned temporaries (this
/// host and PID namespace with a dead PID, or untouched past the grace period), never a
/// user's look-alike, a live one, or one of a name the batch does not write.
#[test]
fn cleanup_removes_only_abandoned_own_temporaries() {
    use hdma::io::atomic::{clean_stale_temps, temp_owner, TEMP_GRACE};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (host, ns, me) = temp_owner();
    let mut dead = Command::new("true").spawn().unwrap();
    let dead_pid = dead.id();
    dead.wait().unwrap();
    let tok = "0123456789abcdef";
    let old = std::time::SystemTime::now() - TEMP_GRACE - Duration::from_secs(60);
    let cases: Vec<(String, bool, bool)> = vec![
        // (name, made old, removed?)
        (".thesis.tmp.2024-draft.tex".into(), true, false),
        (".a.json.tmp.99999".into(), true, false),
        (
            format!(".a.json.hdma-tmp.{host}.{ns}.{dead_pid}.{tok}"),
            false,
            true,
        ),
        (
            format!(".a.json.hdma-tmp.{host}.{ns}.{me}.{tok}"),
            true,
            false,
        ),
        (
            format!(".a.json.hdma-tmp.{host}.{ns}.1.{tok}"),
            false,
            false,
        ),
        (
            format!(".a.json.hdma-tmp.othernode.{ns}.{dead_pid}.{tok}"),
            false,
            false,
        ),
        (
            format!(".a.json.hdma-tmp.othernode.{ns}.{dead_pid}.{tok}x"),
            true,
            false,
        ),
        (format!(".a.json.hdma-tmp.othernode.77.5.{tok}"), true, true),
        (
            format!(".a.sph.hdma-tmp.{host}.{ns}.{dead_pid}.{tok}"),
            false,
            true,
        ),
        (
            format!(".b.json.hdma-tmp.{host}.{ns}.{dead_pid}.{tok}"),
            false,
            false,
        ),
        (
            format!("a.json.hdma-tmp.{host}.{ns}.{dead_pid}.{tok}"),
            false,
            false,
        ),
    ];
    for (n, make_old, _) in &cases {
        let f = std::fs::File::create(d.join(n)).unwrap();
        if *make_old {
            f.set_modified(old).unwrap();
        }
    }
    // A robot's temporary folder of a dead process goes whole; a live one stays.
    let dead_dir = d.join(format!(".arm.hdma-tmp.{host}.{ns}.{dead_pid}.{tok}"));
    let live_dir = d.join(format!(".arm.hdma-tmp.{host}.{ns}.1.{tok}"));
    for p in [&dead_dir, &live_dir] {
        std::fs::create_dir_all(p.join("links")).unwrap();
        std::fs::write(p.join("links/x.json"), b"{}").unwrap();
    }
    let ours = ["a.json".to_string(), "a.sph".to_string(), "arm".to_string()].into();
    let removed = clean_stale_temps(d, &ours, TEMP_GRACE);
    for (n, _, removed) in &cases {
        assert_eq!(!d.join(n).exists(), *removed, "{n}");
    }
    assert!(!dead_dir.exists() && live_dir.join("links/x.json").exists());
    assert_eq!(removed.len(), 4, "{removed:?}");
}

/// Issue 13, special files and arguments: a symlink loop and a FIFO with a volume's
/// extension inside a searched folder are skipped with a note (nothing hangs); an absurd
/// --jobs is refused before any work.
#[test]
fn folders_with_loops_and_fifos_and_absurd_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let inp = d.join("in");
    std::fs::create_dir_all(&inp).unwrap();
    std::os::unix::fs::symlink(&inp, inp.join("loop")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", inp.join("zero.vol")).unwrap();
    let fifo = inp.join("pipe.vol");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    std::fs::copy(data("dgtal/cat10.vol"), inp.join("cat.vol")).unwrap();
    let out = d.join("out");
    let t = Instant::now();
    let r = hdma(&[
        "batch",
        inp.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(t.elapsed() < Duration::from_secs(30));
    assert!(r.status.success(), "{}", stderr_of(&r));
    let e = stderr_of(&r);
    assert!(
        e.contains("loop: skipped: a folder already searched"),
        "{e}"
    );
    assert!(
        e.contains("pipe.vol: skipped: a FIFO, not a regular file"),
        "{e}"
    );
    assert!(
        e.contains("zero.vol: skipped: a character device, not a regular file"),
        "{e}"
    );
    assert!(
        stdout_of(&r).contains("1 items: 1 built"),
        "{}",
        stdout_of(&r)
    );

    let o2 = d.join("o2");
    let r = hdma(&[
        "batch",
        "shape:ball:8",
        "--out-dir",
        o2.to_str().unwrap(),
        "--jobs",
        "18446744073709551615",
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr_of(&r));
    assert_eq!(
        stderr_of(&r),
        "hdma: error: --jobs 18446744073709551615: give 1 to 64 inputs to read ahead\n"
    );
    assert!(!o2.exists());
}

/// Every file of an out-dir but the summaries, with its bytes.
fn all_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| !n.starts_with("summary"))
        .map(|n| (n.clone(), std::fs::read(dir.join(&n)).unwrap()))
        .collect()
}

/// Issue 13, faults and concurrency: a batch (two formats per item) killed at 20 random
/// moments and rerun ends byte-identical to a clean run with no stray file; two batches at
/// once on one out-dir, and two shards at once, lose and mix nothing.
#[test]
fn killed_and_concurrent_batches_end_identical_to_a_clean_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut args: Vec<String> = [
        "ball:10",
        "ball:13",
        "torus:16",
        "box:9",
        "balls:20",
        "ring:14x18",
    ]
    .iter()
    .map(|s| format!("shape:{s}"))
    .collect();
    args.extend(["--format", "flat", "--backend", "cpu"].map(String::from));
    let run_in = |out: &Path, extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_hdma"));
        c.arg("batch")
            .args(&args)
            .arg("--out-dir")
            .arg(out)
            .args(extra);
        c.stdout(Stdio::null()).stderr(Stdio::null());
        c
    };
    let clean = d.join("clean");
    let t = Instant::now();
    assert!(run_in(&clean, &[]).status().unwrap().success());
    let took = t.elapsed();
    let reference = all_files(&clean);
    assert_eq!(reference.len(), 18, "{:?}", reference.keys());

    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    eprintln!("kill seed {seed}");
    let mut x = seed | 1;
    let mut rand = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let killed = d.join("killed");
    for _ in 0..20 {
        let mut child = run_in(&killed, &[]).spawn().unwrap();
        let wait = rand() % (took.as_micros() as u64 + 1);
        std::thread::sleep(Duration::from_micros(wait));
        let _ = child.kill();
        child.wait().unwrap();
    }
    assert!(run_in(&killed, &[]).status().unwrap().success());
    let after = all_files(&killed);
    assert_eq!(
        after.keys().collect::<Vec<_>>(),
        reference.keys().collect::<Vec<_>>(),
        "stray or missing files (seed {seed})"
    );
    assert!(
        after == reference,
        "outputs differ from a clean run (seed {seed})"
    );

    // Two batches at once on one out-dir; two shards at once on another.
    for (name, extra) in [
        ("twice", [[].as_slice(), [].as_slice()]),
        (
            "shards",
            [["--shard", "1/2"].as_slice(), ["--shard", "2/2"].as_slice()],
        ),
    ] {
        let out = d.join(name);
        let mut a = run_in(&out, extra[0]).spawn().unwrap();
        let mut b = run_in(&out, extra[1]).spawn().unwrap();
        assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
        assert!(
            all_files(&out) == reference,
            "{name}: outputs differ from a clean run"
        );
    }
    // One of two concurrent batches in another PID namespace, where `unshare` works (root):
    // its PIDs mean nothing here, and neither run may take the other's temporaries for dead.
    let unshare_works = Command::new("unshare")
        .args(["-p", "-f", "--mount-proc", "true"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if unshare_works {
        let out = d.join("namespaces");
        let mut a = Command::new("unshare")
            .args([
                "-p",
                "-f",
                "--mount-proc",
                env!("CARGO_BIN_EXE_hdma"),
                "batch",
            ])
            .args(&args)
            .arg("--out-dir")
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut b = run_in(&out, &[]).spawn().unwrap();
        assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
        assert!(
            all_files(&out) == reference,
            "PID namespaces: outputs differ from a clean run"
        );
    } else {
        eprintln!("unshare -p does not work here: the PID-namespace case is skipped");
    }
}

/// Issue 13: a robot's identity covers the meshes its URDF references: changing one rebuilds it.
#[test]
fn robot_items_are_rebuilt_when_a_referenced_mesh_changes() {
    let dir = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/robots/arm_description");
    let arm = dir.path().join("arm_description");
    for sub in ["urdf", "meshes"] {
        std::fs::create_dir_all(arm.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), arm.join(sub).join(e.file_name())).unwrap();
        }
    }
    let urdf = arm.join("urdf/arm.urdf");
    let out = dir.path().join("out");
    let run = || {
        let r = hdma(&[
            "batch",
            urdf.to_str().unwrap(),
            "--out-dir",
            out.to_str().unwrap(),
            "--resolution",
            "12",
            "--backend",
            "cpu",
        ]);
        assert!(r.status.success(), "{}", stderr_of(&r));
        r
    };
    assert!(stdout_of(&run()).contains("1 built, 0 skipped"));
    assert!(out.join("arm.hdma-id").is_file());
    assert!(stdout_of(&run()).contains("0 built, 1 skipped"));
    let mesh = arm.join("meshes/link2.obj");
    let mut m = std::fs::read(&mesh).unwrap();
    m.extend_from_slice(b"\n# changed\n");
    std::fs::write(&mesh, m).unwrap();
    let r = run();
    assert!(
        stdout_of(&r).contains("1 built, 0 skipped"),
        "{}",
        stdout_of(&r)
    );
    assert!(
        stderr_of(&r).contains("the input's content changed"),
        "{}",
        stderr_of(&r)
    );
}
