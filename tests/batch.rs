//! `hdma batch`: a batch of 40+ items with broken files mixed in completes and records the
//! broken ones; a rerun builds nothing; a killed run leaves no partial output and the rerun
//! finishes; shards 1/3 + 2/3 + 3/3 give exactly the unsharded outputs.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(rel)
}

fn hdma(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hdma"))
        .args(args)
        .output()
        .expect("run hdma")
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
    if std::env::var_os("HDMA_SKIP_GPU_TESTS").is_some() {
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
