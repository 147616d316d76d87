//! `hdma bench`: the JSON report of a tiny run on the CPU backend (child process and in-process).
use std::process::Command;

fn bench(extra: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_hdma"))
        .args([
            "bench", "--shape", "ball:16", "--runs", "2", "--warmup", "0",
        ])
        .args(["--backend", "cpu", "--json"])
        .args(extra)
        .output()
        .expect("run hdma");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("run 2/2"));
    serde_json::from_slice(&o.stdout).expect("JSON report")
}

#[test]
fn bench_json_report() {
    for extra in [&[][..], &["--in-process"][..]] {
        let r = bench(extra);
        let input = &r["inputs"][0];
        assert_eq!(input["input"]["voxels"], 4096);
        let run = &input["results"][0];
        assert_eq!(run["backend"], "cpu");
        assert_eq!(run["build"]["n"], 2);
        let keys: Vec<&str> = run["stages"]
            .as_array()
            .expect("stages")
            .iter()
            .map(|s| s["key"].as_str().expect("key"))
            .collect();
        for k in [
            "edt",
            "edt_finest",
            "edt_call",
            "power",
            "or_reduce",
            "error",
        ] {
            assert!(keys.contains(&k), "{k} in {keys:?}");
        }
        assert!(
            run["memory"]["peak_bytes_per_voxel"]
                .as_f64()
                .expect("peak")
                > 0.0
        );
        assert_eq!(r["child_processes"], extra.is_empty());
    }
}

#[test]
fn bench_bandwidth_only() {
    let o = Command::new(env!("CARGO_BIN_EXE_hdma"))
        .args(["bench", "--bandwidth", "--bandwidth-mib", "8", "--json"])
        .output()
        .expect("run hdma");
    assert!(o.status.success());
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert!(r["bandwidth"]["best_gbs"].as_f64().expect("bw") > 0.0);
    assert_eq!(r["inputs"].as_array().expect("inputs").len(), 0);
}
