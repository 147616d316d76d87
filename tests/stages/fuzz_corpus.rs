//! Replays the fuzz corpus (`fuzz/corpus/TARGET/`, seeds plus every input that ever crashed a
//! target) through the same entry points the fuzz targets use, on stable Rust: each reader,
//! then, for what it accepts, the tree build and its verification. A crash found by
//! `fuzz/run.sh` becomes a test by copying its artifact into the target's corpus folder.
use std::path::{Path, PathBuf};

#[path = "../../fuzz/fuzz_targets/common.rs"]
mod common;

fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut v: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect();
    v.sort();
    assert!(!v.is_empty(), "{}: empty corpus", dir.display());
    v
}

/// Runs `f` on every corpus file of `target`, naming the file that panics.
fn replay(target: &str, f: impl Fn(&[u8]) + std::panic::RefUnwindSafe) {
    for (p, bytes) in corpus(target) {
        if std::panic::catch_unwind(|| f(&bytes)).is_err() {
            panic!("fuzz input {} panics", p.display());
        }
    }
}

#[test]
fn volume_readers() {
    type Reader = fn(&Path, &[u8]) -> hdma::Result<hdma::volume::Image>;
    let readers: [(&str, Reader); 4] = [
        ("vol", hdma::io::vol::parse_vol),
        ("longvol", hdma::io::vol::parse_longvol),
        ("pgm3d", hdma::io::pgm::parse_pgm3d),
        ("pgm", hdma::io::pgm::parse_pgm),
    ];
    for (target, read) in readers {
        replay(target, |d| {
            common::volume(read(Path::new("fuzz"), d), d.len())
        });
    }
    replay("raw", common::raw);
}

#[test]
fn mesh_readers() {
    type Reader = fn(&Path, &[u8]) -> hdma::Result<hdma::mesh::Mesh>;
    let readers: [(&str, Reader); 4] = [
        ("mesh_obj", hdma::mesh::formats::read_obj),
        ("mesh_stl", hdma::mesh::formats::read_stl),
        ("mesh_off", hdma::mesh::formats::read_off),
        ("mesh_ply", hdma::mesh::formats::read_ply),
    ];
    for (target, read) in readers {
        replay(target, |d| common::mesh(read(Path::new("fuzz"), d), d));
    }
}

#[test]
fn tree_readers() {
    replay("tree_json", common::tree_json);
    replay("sph", |d| {
        let _ = hdma::export::sph::parse_sph(Path::new("fuzz.sph"), d);
    });
}
