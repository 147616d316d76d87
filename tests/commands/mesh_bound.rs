//! Meshes bounded by default: `hdma build MESH` (default options) gives a tree whose every
//! level holds every point of every triangle; `hdma verify TREE MESH` proves it; 10⁵ surface
//! samples are inside every level; `--centre-only` keeps the old cover (and verify says it
//! does not bound); a tree with one radius shrunk fails the check. Real meshes: PyBullet's
//! bunny, duck (convex decomposition, multi-part) and cloth (an open sheet) are committed under
//! tests/data/meshes; with the consumer venv (target/ci-venv) also the Laikago chassis, the
//! Kiva shelf (thin-walled), the teddy (15 convex parts), the PR2 finger and a KUKA link.
//! Prints the excess volume bounding costs at equal sphere budgets.
use crate::common::hdma;
use hdma::export::read_world;
use hdma::mesh::{bound::to_voxel_space, read_mesh, Mesh};
use hdma::tree::SphereTree;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

fn meshes() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut v: Vec<PathBuf> = ["bunny.obj", "duck_vhacd.obj", "cloth_z_up.obj"]
        .iter()
        .map(|f| root.join("tests/data/meshes").join(f))
        .collect();
    v.push(root.join("tests/data/robots/arm_description/meshes/link2.obj"));
    let py = std::env::var_os("HDMA_CONSUMER_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target/ci-venv/bin/python"));
    let data = py.is_file().then(|| {
        Command::new(&py)
            .args([
                "-c",
                "import pybullet_data; print(pybullet_data.getDataPath())",
            ])
            .output()
            .ok()
    });
    match data.flatten().filter(|o| o.status.success()) {
        Some(o) => {
            let d = PathBuf::from(String::from_utf8_lossy(&o.stdout).trim());
            for f in [
                "laikago/chassis.obj",
                "kiva_shelf/meshes/pod_lowres.stl",
                "teddy2_VHACD_CHs.obj",
                "l_finger.stl",
                "kuka_iiwa/meshes/link_0.stl",
            ] {
                v.push(d.join(f));
            }
        }
        None => println!(
            "SKIP: the 5 pybullet_data meshes (Laikago chassis, Kiva shelf, teddy, PR2 finger, KUKA link): no {} with pybullet (.ci/run makes it)",
            py.display()
        ),
    }
    v
}

/// Uniform grid of spheres for point queries.
struct Index {
    cell: f64,
    lo: [f64; 3],
    n: [usize; 3],
    lists: Vec<Vec<usize>>,
    s: Vec<([f64; 3], f64)>,
}

impl Index {
    fn new(s: Vec<([f64; 3], f64)>) -> Index {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (c, r) in &s {
            for a in 0..3 {
                lo[a] = lo[a].min(c[a] - r);
                hi[a] = hi[a].max(c[a] + r);
            }
        }
        let cell = ((0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max) / 48.0).max(1e-9);
        let n = std::array::from_fn(|a| ((hi[a] - lo[a]) / cell).ceil() as usize + 1);
        let mut lists = vec![Vec::new(); n[0] * n[1] * n[2]];
        for (i, (c, r)) in s.iter().enumerate() {
            let a0: [usize; 3] =
                std::array::from_fn(|a| ((c[a] - r - lo[a]) / cell).floor().max(0.0) as usize);
            let a1: [usize; 3] = std::array::from_fn(|a| {
                (((c[a] + r - lo[a]) / cell).floor() as usize).min(n[a] - 1)
            });
            for z in a0[2]..=a1[2] {
                for y in a0[1]..=a1[1] {
                    for x in a0[0]..=a1[0] {
                        lists[x + n[0] * (y + n[1] * z)].push(i);
                    }
                }
            }
        }
        Index {
            cell,
            lo,
            n,
            lists,
            s,
        }
    }
    fn contains(&self, p: [f64; 3]) -> bool {
        let mut k = [0usize; 3];
        for a in 0..3 {
            let v = ((p[a] - self.lo[a]) / self.cell).floor();
            if v < 0.0 || v as usize >= self.n[a] {
                return false;
            }
            k[a] = v as usize;
        }
        self.lists[k[0] + self.n[0] * (k[1] + self.n[1] * k[2])]
            .iter()
            .any(|&i| {
                let (c, r) = self.s[i];
                ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() <= r
            })
    }
}

fn level_index(tree: &SphereTree, l: usize) -> Index {
    Index::new(
        tree.levels[l]
            .spheres
            .iter()
            .map(|s| ([s.center[0], s.center[1], s.center[2]], s.radius))
            .collect(),
    )
}

fn samples(m: &Mesh, n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let tri: Vec<[[f64; 3]; 3]> = m
        .triangles
        .iter()
        .map(|t| t.map(|i| m.vertices[i as usize]))
        .collect();
    let mut cum = Vec::new();
    let mut s = 0.0;
    for t in &tri {
        let a: [f64; 3] = std::array::from_fn(|k| t[1][k] - t[0][k]);
        let b: [f64; 3] = std::array::from_fn(|k| t[2][k] - t[0][k]);
        let c = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        s += (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        cum.push(s);
    }
    (0..n)
        .map(|_| {
            let k = cum
                .partition_point(|&c| c < rng.gen::<f64>() * s)
                .min(tri.len() - 1);
            let t = tri[k];
            let (mut u, mut v) = (rng.gen::<f64>(), rng.gen::<f64>());
            if u + v > 1.0 {
                u = 1.0 - u;
                v = 1.0 - v;
            }
            std::array::from_fn(|a| t[0][a] + u * (t[1][a] - t[0][a]) + v * (t[2][a] - t[0][a]))
        })
        .collect()
}

/// Volume of the union of a level's spheres in voxels³, counted on a lattice of spacing ¾ voxel.
fn union_volume(tree: &SphereTree, l: usize) -> f64 {
    let idx = level_index(tree, l);
    let h = 0.75;
    let mut count = 0u64;
    let ext: [usize; 3] = std::array::from_fn(|a| (idx.n[a] as f64 * idx.cell / h).ceil() as usize);
    for z in 0..ext[2] {
        for y in 0..ext[1] {
            for x in 0..ext[0] {
                let p = [
                    idx.lo[0] + (x as f64 + 0.5) * h,
                    idx.lo[1] + (y as f64 + 0.5) * h,
                    idx.lo[2] + (z as f64 + 0.5) * h,
                ];
                count += idx.contains(p) as u64;
            }
        }
    }
    count as f64 * h * h * h
}

fn finest_with_at_most(tree: &SphereTree, k: usize) -> usize {
    tree.levels
        .iter()
        .rposition(|l| l.spheres.len() <= k)
        .unwrap_or(0)
}

#[test]
fn default_mesh_trees_bound_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let mut table = Vec::new();
    for (mi, m) in meshes().iter().enumerate() {
        let name = m.file_name().unwrap().to_string_lossy().to_string();
        let out = dir.path().join(format!("{mi}.json"));
        let co = dir.path().join(format!("{mi}-centre.json"));
        let (ms, os, cs) = (
            m.to_str().unwrap(),
            out.to_str().unwrap(),
            co.to_str().unwrap(),
        );
        let r = hdma(&["build", "--backend", "cpu", ms, "--out", os]);
        assert!(
            r.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        // verify: G1–G3 on the bounded voxelization and the mesh proof on every level.
        let r = hdma(&["verify", "--backend", "cpu", os, ms]);
        let so = String::from_utf8_lossy(&r.stdout);
        assert!(
            r.status.success() && so.contains("mesh bound: holds"),
            "{name}:\n{so}"
        );
        // 10⁵ surface samples inside every level.
        let tree = hdma::verify::read_tree(&out).unwrap();
        let world = read_world(&out).unwrap();
        let mesh = to_voxel_space(&read_mesh(m).unwrap(), &world);
        let pts = samples(&mesh, 100_000, mi as u64);
        for l in 0..tree.levels.len() {
            let idx = level_index(&tree, l);
            let bad = pts.iter().filter(|p| !idx.contains(**p)).count();
            assert_eq!(
                bad, 0,
                "{name}: level {l}: {bad} of 10⁵ surface samples outside"
            );
        }
        // The old cover: built with --centre-only, verify reports it does not bound (thin
        // and open meshes) without failing, since it was not asked for.
        let r = hdma(&[
            "build",
            "--backend",
            "cpu",
            ms,
            "--out",
            cs,
            "--centre-only",
        ]);
        let centre = if r.status.success() {
            let r = hdma(&["verify", "--backend", "cpu", cs, ms, "--centre-only"]);
            assert!(
                r.status.success(),
                "{name}: {}",
                String::from_utf8_lossy(&r.stdout)
            );
            let t = hdma::verify::read_tree(&co).unwrap();
            let idx = level_index(&t, t.levels.len() - 1);
            let outside = pts.iter().filter(|p| !idx.contains(**p)).count();
            Some((t, outside))
        } else {
            // An open sheet encloses no voxel centre: the old default cannot build it at all.
            assert!(String::from_utf8_lossy(&r.stderr).contains("encloses no voxel centre"));
            None
        };
        for k in [8usize, 64] {
            let lb = finest_with_at_most(&tree, k);
            let vb = union_volume(&tree, lb);
            match &centre {
                Some((t, outside)) => {
                    let lc = finest_with_at_most(t, k);
                    let vc = union_volume(t, lc);
                    table.push(format!(
                        "{name:<22} ≤{k:<3} bounded {:>5} spheres {vb:>10.0} vox³ | centre-only {:>5} spheres {vc:>10.0} vox³ | ratio {:.2} | leaves of centre-only miss {:.2} % of the surface",
                        tree.levels[lb].spheres.len(),
                        t.levels[lc].spheres.len(),
                        vb / vc,
                        *outside as f64 / 1e3
                    ))
                }
                None => table.push(format!(
                    "{name:<22} ≤{k:<3} bounded {:>5} spheres {vb:>10.0} vox³ | centre-only: cannot build (open sheet)",
                    tree.levels[lb].spheres.len()
                )),
            }
        }
        // A tree with its leaves shrunk fails the mesh check.
        let mut bad = tree.clone();
        let last = bad.levels.len() - 1;
        for s in bad.levels[last].spheres.iter_mut() {
            s.radius *= 0.5;
        }
        let rep = hdma::verify_mesh::verify_mesh(&bad, &mesh, 4);
        assert!(!rep.bounded(), "{name}: a shrunk leaf still passes");
    }
    println!("excess volume of bounding (union of the level's spheres, lattice ¾ voxel), at equal budgets:");
    for l in &table {
        println!("{l}");
    }
}
