//! The library's surface: without the default `cli` feature, no command-line crate is in its
//! dependency graph.
use std::process::Command;

/// Crates only the command line needs.
const CLI_ONLY: &[&str] = &["clap", "clap_builder", "clap_derive", "anyhow", "rand"];

fn normal_deps(extra: &[&str]) -> Option<Vec<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let o = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ])
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()?;
    if !o.status.success() {
        eprintln!("cargo tree failed: {}", String::from_utf8_lossy(&o.stderr));
        return None;
    }
    Some(
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| l.split_whitespace().next().map(str::to_string))
            .collect(),
    )
}

#[test]
fn the_library_alone_has_no_command_line_dependency() {
    let (Some(lib), Some(full)) = (normal_deps(&["--no-default-features"]), normal_deps(&[]))
    else {
        panic!("cargo tree could not run (offline, in the repository)");
    };
    for c in CLI_ONLY {
        assert!(!lib.iter().any(|d| d == c), "{c} in the library's graph");
    }
    // The check sees them when they are there.
    assert!(
        full.iter().any(|d| d == "clap"),
        "clap missing from the cli build: {full:?}"
    );
    assert!(lib.iter().any(|d| d == "wgpu"));
}
