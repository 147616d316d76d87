//! Exports: the spheretree toolkit's `.sph` (write → read, padding, branch regrouping, G1/G2
//! in the written file), flat JSON, URDF, OBJ, and their wiring into `hdma build`.
use crate::common::hdma;
use hdma::backend::CpuBackend;
use hdma::export::sph::{self, read_sph, to_sph, write_sph, SphOptions, SphTree};
use hdma::export::{self, flat, obj, urdf, Format, World};
use hdma::medial::Border;
use hdma::tree::{build, Algorithm, BuildOptions, Level, Sphere, SphereTree};
use hdma::volume::Grid;
use std::path::Path;

fn tree_of(spec: &str, algorithm: Algorithm) -> (Grid, SphereTree) {
    let grid = hdma::shapes::parse_shape(spec).unwrap();
    let opts = BuildOptions {
        algorithm,
        ..Default::default()
    };
    let (tree, _) = build(&mut CpuBackend, &grid, &opts, &mut |_| {}).unwrap();
    (grid, tree)
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn write_read(t: &SphTree) -> (SphTree, String) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.sph");
    let mut buf = Vec::new();
    write_sph(&mut buf, &p, t).unwrap();
    std::fs::write(&p, &buf).unwrap();
    (read_sph(&p).unwrap(), String::from_utf8(buf).unwrap())
}

/// Every real node's parent slot is real and contains it (G2), in `t`.
fn assert_nested(t: &SphTree, tol: f64) {
    for i in 1..t.levels.len() {
        for (slot, n) in &t.levels[i] {
            let ps = t.parent_slot(*slot);
            let p = t.levels[i - 1]
                .iter()
                .find(|(s, _)| *s == ps)
                .unwrap_or_else(|| panic!("level {i} slot {slot}: parent slot {ps} is empty"))
                .1;
            let slack = dist(&p.center, &n.center) + n.radius - p.radius;
            assert!(
                slack <= tol,
                "level {i} slot {slot}: not in its parent by {slack}"
            );
        }
    }
}

/// Every object voxel's world centre is inside some sphere of every level (G1).
fn assert_covers(t: &SphTree, grid: &Grid, world: &World) {
    for (i, level) in t.levels.iter().enumerate() {
        for v in 0..grid.len() {
            if !grid.get(v) {
                continue;
            }
            let c = grid.coords(v);
            let p = world.point(&[c[0] as f64, c[1] as f64, c[2] as f64]);
            assert!(
                level
                    .iter()
                    .any(|(_, n)| dist(&n.center, &p) <= n.radius + 1e-9),
                "level {i}: voxel {c:?} uncovered"
            );
        }
    }
}

#[test]
fn sph_round_trip_padding_and_guarantees() {
    let (grid, tree) = tree_of("balls:40", Algorithm::Extended);
    let world = World {
        origin: [10.0, -3.0, 0.5],
        voxel_size: 0.25,
    };
    let opts = SphOptions {
        branch: None,
        levels: Some(4),
    };
    let t = to_sph(&tree, &world, &opts).unwrap();
    // Default branch: the largest child count of the kept levels.
    let kmax = (1..4)
        .map(|l| {
            let mut c = vec![0; tree.levels[l - 1].spheres.len()];
            for s in &tree.levels[l].spheres {
                c[s.parent.unwrap() as usize] += 1;
            }
            c.into_iter().max().unwrap()
        })
        .max()
        .unwrap();
    assert_eq!(t.branch, kmax);
    assert_eq!(t.levels.len(), 4);
    let (back, text) = write_read(&t);
    // Header and line count: Σ B^i nodes.
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), format!("4 {kmax}"));
    let nodes: u64 = (0..4).map(|i| (kmax as u64).pow(i)).sum();
    assert_eq!(text.lines().count() as u64, nodes + 1);
    assert_eq!(t.node_count().unwrap(), nodes);
    let padding = text.lines().filter(|l| l.contains(" -1.000000 ")).count() as u64;
    let real: usize = t.levels.iter().map(|l| l.len()).sum();
    assert_eq!(padding + real as u64, nodes);
    assert!(padding > 0);
    // Same spheres, same slots, up to the 6-decimal rounding (radii rounded outwards).
    assert_eq!(back.branch, t.branch);
    for (a, b) in t.levels.iter().zip(&back.levels) {
        assert_eq!(a.len(), b.len());
        for ((sa, na), (sb, nb)) in a.iter().zip(b) {
            assert_eq!(sa, sb);
            assert!(dist(&na.center, &nb.center) < 1e-6);
            assert!(nb.radius >= na.radius && nb.radius - na.radius < 4.0 * 4e-6 + 1e-6);
            assert_eq!(na.occupancy, nb.occupancy);
        }
    }
    // Without regrouping the levels are the tree's, in world units.
    for l in 0..4 {
        assert_eq!(t.levels[l].len(), tree.levels[l].spheres.len());
        let mut want: Vec<(i64, i64)> = tree.levels[l]
            .spheres
            .iter()
            .map(|s| {
                let p = world.point(&s.center);
                (
                    (p[0] * 1e6).round() as i64,
                    (world.length(s.radius) * 1e6).round() as i64,
                )
            })
            .collect();
        let mut got: Vec<(i64, i64)> = t.levels[l]
            .iter()
            .map(|(_, n)| {
                (
                    (n.center[0] * 1e6).round() as i64,
                    (n.radius * 1e6).round() as i64,
                )
            })
            .collect();
        want.sort();
        got.sort();
        assert_eq!(want, got, "level {l}");
    }
    // Occupancy: leaves below each node; the root holds them all.
    assert_eq!(
        t.levels[0][0].1.occupancy as usize,
        tree.levels[3].spheres.len()
    );
    // G2 and G1 hold in the file as read back.
    assert_nested(&back, 1e-12);
    assert_covers(&back, &grid, &world);
}

#[test]
fn sph_branch_regrouping_keeps_g1_g2() {
    let (grid, tree) = tree_of("balls:40", Algorithm::Extended);
    let world = World::default();
    for (b, keep) in [(2usize, 6usize), (3, 5)] {
        let t = to_sph(
            &tree,
            &world,
            &SphOptions {
                branch: Some(b),
                levels: Some(keep),
            },
        )
        .unwrap();
        assert_eq!(t.branch, b);
        assert!(
            t.levels.len() > keep,
            "branch {b}: intermediate levels expected"
        );
        // Slots stay inside the complete tree.
        for (i, l) in t.levels.iter().enumerate() {
            assert!(l.iter().all(|(s, _)| *s < (b as u64).pow(i as u32)));
        }
        // The deepest level is the tree's last kept level, sphere for sphere.
        let last = t.levels.last().unwrap();
        assert_eq!(last.len(), tree.levels[keep - 1].spheres.len());
        assert_eq!(
            t.levels[0][0].1.occupancy as usize,
            tree.levels[keep - 1].spheres.len()
        );
        let (back, _) = write_read(&t);
        assert_nested(&back, 1e-12);
        assert_covers(&back, &grid, &world);
    }
}

#[test]
fn sph_reversible_tree_covers() {
    let (grid, tree) = tree_of("torus:32", Algorithm::Reversible);
    let world = World::default();
    let t = to_sph(
        &tree,
        &world,
        &SphOptions {
            branch: Some(4),
            levels: Some(4),
        },
    )
    .unwrap();
    let (back, _) = write_read(&t);
    assert_covers(&back, &grid, &world);
}

/// A hand-made tree: two roots (a synthetic root is added) and one node with 5 children.
#[test]
fn sph_several_roots_and_wide_node() {
    let sp = |c: [f64; 3], r: f64, parent: Option<u32>| Sphere {
        center: c.to_vec(),
        radius: r,
        parent,
        grid: vec![0, 0, 0],
        r2: 1,
        dag_parents: None,
    };
    let level = |spheres: Vec<Sphere>| Level {
        scale: 1,
        dims: vec![20, 20, 20],
        error_percent: 0.0,
        extra_voxels: 0,
        spheres,
    };
    let roots = vec![
        sp([5.0, 5.0, 5.0], 5.0, None),
        sp([15.0, 5.0, 5.0], 3.0, None),
    ];
    let mut kids: Vec<Sphere> = (0..5)
        .map(|i| sp([3.0 + i as f64, 5.0, 5.0], 1.0, Some(0)))
        .collect();
    kids.push(sp([15.0, 5.0, 5.0], 2.0, Some(1)));
    let tree = SphereTree {
        format: "hdma-sphere-tree".into(),
        version: 1,
        algorithm: Algorithm::Extended,
        factor: 2,
        border: Border::Background,
        dims: vec![20, 20, 20],
        object_voxels: 1,
        levels: vec![level(roots), level(kids)],
        nested: false,
        max_spheres: None,
    };
    let t = to_sph(
        &tree,
        &World::default(),
        &SphOptions {
            branch: Some(2),
            levels: None,
        },
    )
    .unwrap();
    // synthetic root, 2 roots, then 5 children need 3 binary levels.
    assert_eq!(t.levels.len(), 1 + 1 + 3);
    assert_eq!(t.levels[1].len(), 2);
    assert_eq!(t.levels.last().unwrap().len(), 6);
    assert_eq!(t.levels[0][0].1.occupancy, 6.0);
    let (back, _) = write_read(&t);
    assert_nested(&back, 1e-12);
    // Default branch: the largest child count (5 under the first root).
    let t = to_sph(&tree, &World::default(), &SphOptions::default()).unwrap();
    assert_eq!((t.branch, t.levels.len()), (5, 3));
    // Branch 1 cannot hold a branching tree.
    assert!(to_sph(
        &tree,
        &World::default(),
        &SphOptions {
            branch: Some(1),
            levels: None
        }
    )
    .is_err());
}

#[test]
fn sph_too_large_is_a_clear_error() {
    let (_, tree) = tree_of("balls:48", Algorithm::Extended);
    let e = to_sph(
        &tree,
        &World::default(),
        &SphOptions {
            branch: Some(1000),
            levels: None,
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("10000000 lines"), "{e}");
    assert!(sph::node_count(30, 2).is_err());
    assert_eq!(sph::node_count(3, 4).unwrap(), 21);
}

#[test]
fn read_sph_toolkit_lines_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("k.sph");
    // Toolkit style: blank lines, 4-, 5- and 9-number lines.
    std::fs::write(
        &p,
        "2 2\n\n1.0 2.0 3.0 4.0 1.0\n1 2 3 1.5\n0 0 0 -1 1.0\n\n",
    )
    .unwrap();
    let t = read_sph(&p).unwrap();
    assert_eq!(t.branch, 2);
    assert_eq!(t.levels[0].len(), 1);
    assert_eq!(t.levels[1].len(), 1);
    assert_eq!(t.levels[1][0].0, 0);
    std::fs::write(&p, "2 2\n1 2 3 4 1 0 0 0 1 0.5\n1 2 3 1\n0 0 0 -1\n").unwrap();
    assert_eq!(read_sph(&p).unwrap().levels[0][0].1.radius, 4.0);
    for (bytes, phrase) in [
        ("", "empty file"),
        ("2\n", "header"),
        ("x 2\n", "header"),
        ("2 2\n1 2 3 4\n1 2 3 1\n", "truncated"),
        ("2 2\n1 2 3 4\n1 2 three 1\n0 0 0 -1\n", "expected numbers"),
        ("2 2\n1 2 3\n1 2 3 1\n0 0 0 -1\n", "x y z r"),
        ("40 9\n", "10000000"),
    ] {
        std::fs::write(&p, bytes).unwrap();
        let e = read_sph(&p).unwrap_err().to_string();
        assert!(e.contains("k.sph") && e.contains(phrase), "{bytes:?}: {e}");
        assert_eq!(e.lines().count(), 1);
    }
    assert!(read_sph(&dir.path().join("missing.sph")).is_err());
}

#[test]
fn flat_urdf_obj_follow_the_chosen_level() {
    let (_, tree) = tree_of("balls:40", Algorithm::Extended);
    let n = tree.levels.len();
    assert_eq!(export::choose_level(&tree, None).unwrap(), n - 1);
    let k = tree.levels[n - 2].spheres.len();
    assert_eq!(export::choose_level(&tree, Some(k)).unwrap(), n - 2);
    assert_eq!(export::choose_level(&tree, Some(1)).unwrap(), 0);
    assert!(export::choose_level(&tree, Some(0)).is_err());
    let world = World {
        origin: [1.0, 2.0, 3.0],
        voxel_size: 0.5,
    };
    let spheres = export::level_spheres(&tree, n - 2, &world).unwrap();
    assert_eq!(spheres.len(), k);
    let s0 = &tree.levels[n - 2].spheres[0];
    assert_eq!(spheres[0].radius, 0.5 * s0.radius);
    assert_eq!(spheres[0].center[0], 1.0 + 0.5 * s0.center[0]);
    // A ball listed twice in a level (copies under different parents) is exported once, and
    // the order stays.
    let mut twice = tree.clone();
    let copy = twice.levels[n - 2].spheres[0].clone();
    twice.levels[n - 2].spheres.insert(2.min(k), copy);
    assert_eq!(
        export::level_spheres(&twice, n - 2, &world).unwrap(),
        spheres
    );

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.flat.json");
    let mut buf = Vec::new();
    flat::write_flat(&mut buf, &p, &spheres).unwrap();
    std::fs::write(&p, &buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    assert!(text.starts_with("[{\"origin\":["));
    let back = flat::read_flat(&p).unwrap();
    assert_eq!(back.len(), k);
    for (a, b) in spheres.iter().zip(&back) {
        // serde_json parses floats to within an ulp.
        assert!(dist(&a.center, &b.origin) < 1e-12);
        assert!((a.radius - b.radius).abs() < 1e-12);
    }

    let mut buf = Vec::new();
    urdf::write_urdf(&mut buf, &p, "my link<1>", &spheres).unwrap();
    let text = String::from_utf8(buf).unwrap();
    assert!(text.contains("<robot name=\"my_link_1_\">"));
    assert_eq!(text.matches("<collision").count(), k);
    let back = urdf::read_urdf_spheres(&text);
    assert_eq!(back, spheres);

    let mut buf = Vec::new();
    obj::write_obj(&mut buf, &p, &spheres).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let per = 2 + (obj::STACKS - 1) * obj::SLICES;
    assert_eq!(
        text.lines().filter(|l| l.starts_with("v ")).count(),
        k * per
    );
    assert_eq!(
        text.lines().filter(|l| l.starts_with("f ")).count(),
        k * 2 * obj::SLICES * (obj::STACKS - 1)
    );
    // Every vertex lies on one sphere around its sphere, a little larger: the polyhedron
    // contains the sphere (its faces are checked in tests/robot_formats.rs).
    for (i, l) in text.lines().filter(|l| l.starts_with("v ")).enumerate() {
        let v: Vec<f64> = l[2..].split(' ').map(|t| t.parse().unwrap()).collect();
        let s = &spheres[i / per];
        let d = dist(&[v[0], v[1], v[2]], &s.center);
        assert!(d >= s.radius && d <= 1.13 * s.radius, "{d} vs {}", s.radius);
    }
}

#[test]
fn format_paths() {
    let b = Path::new("out/tree.json");
    assert_eq!(Format::Json.path_for(b), Path::new("out/tree.json"));
    assert_eq!(Format::Sph.path_for(b), Path::new("out/tree.sph"));
    assert_eq!(Format::Flat.path_for(b), Path::new("out/tree.flat.json"));
    assert_eq!(Format::Urdf.path_for(b), Path::new("out/tree.urdf"));
    assert_eq!(Format::Obj.path_for(Path::new("x")), Path::new("x.obj"));
    assert!("stl".parse::<Format>().is_err());
}

#[test]
fn cli_build_formats() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("tree.json");
    let b = base.to_str().unwrap();
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "balls:40",
        "--out",
        b,
        "--format",
        "sph",
        "--format",
        "flat",
        "--format",
        "urdf",
        "--max-spheres",
        "50",
        "--sph-levels",
        "3",
        "--origin",
        "1,-2,3",
        "--voxel-size",
        "0.5",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!base.exists(), "json only when asked for");
    let t = read_sph(&dir.path().join("tree.sph")).unwrap();
    assert_eq!(t.levels.len(), 3);
    let fl = flat::read_flat(&dir.path().join("tree.flat.json")).unwrap();
    assert!(!fl.is_empty() && fl.len() <= 50);
    let u = std::fs::read_to_string(dir.path().join("tree.urdf")).unwrap();
    assert_eq!(urdf::read_urdf_spheres(&u).len(), fl.len());
    // The root in world units: origin + 0.5 · centre (the same tree, as JSON).
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "balls:40",
        "--out",
        b,
        "--max-spheres",
        "50",
    ]);
    assert!(o.status.success());
    let tree = hdma::verify::read_tree(&base).unwrap();
    // The .sph's deepest level (branch 8, 3 levels: at most 64 slots) is the finest level of
    // the tree with at most 64 spheres, in world units.
    let l = tree
        .levels
        .iter()
        .rposition(|l| l.spheres.len() <= 64)
        .unwrap();
    let deepest = t.levels.last().unwrap();
    assert_eq!(deepest.len(), tree.levels[l].spheres.len());
    let c = &tree.levels[l].spheres[0].center;
    assert!(deepest
        .iter()
        .any(|(_, r)| (r.center[1] - (-2.0 + 0.5 * c[1])).abs() < 1e-6
            && (r.center[0] - (1.0 + 0.5 * c[0])).abs() < 1e-6));
    // Existing outputs are refused without --force, before anything is built or written.
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "balls:40",
        "--out",
        b,
        "--format",
        "json",
        "--format",
        "obj",
    ]);
    assert!(!o.status.success());
    assert!(!dir.path().join("tree.obj").exists());
    // --format needs --out; a too large .sph is one clear error and writes nothing.
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "ball:16",
        "--format",
        "sph",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--format needs --out"));
    let big = dir.path().join("big.json");
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "balls:48",
        "--out",
        big.to_str().unwrap(),
        "--format",
        "json",
        "--format",
        "sph",
        "--sph-branch",
        "1000",
        "--sph-levels",
        "4",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("big.sph") && e.contains("lines"), "{e}");
    // All formats or none: the .sph fails, so the JSON is not written either.
    assert!(
        e.contains("not written (all formats or none)") && e.contains("big.json"),
        "{e}"
    );
    assert!(!big.exists());
    assert!(!dir.path().join("big.sph").exists());
    assert!(std::fs::read_dir(dir.path()).unwrap().all(|f| !f
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".hdma-tmp.")));
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "ball:16",
        "--out",
        b,
        "--force",
        "--voxel-size",
        "-1",
        "--format",
        "flat",
    ]);
    assert!(!o.status.success());
}

#[test]
fn plot_svg_and_world_fields() {
    let (_, tree) = tree_of("balls:40", Algorithm::Extended);
    let svg = export::plot::plot_svg(&tree, "balls <40>");
    assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<polyline").count(), 1);
    assert_eq!(svg.matches("<circle").count(), tree.levels.len());
    let ext = export::plot::parse_series_csv("# peer\ntool,8,100\ntool,64,20\n").unwrap();
    assert_eq!(ext.len(), 1);
    assert_eq!(ext[0].points, vec![(8.0, 100.0), (64.0, 20.0)]);
    assert!(export::plot::parse_series_csv("tool,x,1").is_err());
    assert!(svg.contains("balls &lt;40&gt;"));
    assert!(!svg.contains("NaN"));

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.json");
    let w = World {
        origin: [1.0, 2.0, -3.0],
        voxel_size: 0.5,
    };
    let mut buf = Vec::new();
    export::write_tree_json(&mut buf, &p, &tree, Some(&w)).unwrap();
    std::fs::write(&p, &buf).unwrap();
    assert_eq!(export::read_world(&p).unwrap(), w);
    // The plain schema still reads (verify ignores the extra fields).
    let back = hdma::verify::read_tree(&p).unwrap();
    assert_eq!(back.levels.len(), tree.levels.len());
    assert_eq!(back.object_voxels, tree.object_voxels);
    let mut buf = Vec::new();
    export::write_tree_json(&mut buf, &p, &tree, None).unwrap();
    std::fs::write(&p, &buf).unwrap();
    assert_eq!(export::read_world(&p).unwrap(), World::default());
    assert!(!String::from_utf8(buf).unwrap().contains("voxel_size"));

    // hdma plot
    let svg_path = dir.path().join("curves.svg");
    let o = hdma(&[
        "plot",
        p.to_str().unwrap(),
        "--out",
        svg_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read_to_string(&svg_path).unwrap().contains("<svg"));
    let o = hdma(&[
        "plot",
        p.to_str().unwrap(),
        "--out",
        p.to_str().unwrap(),
        "--force",
    ]);
    assert!(!o.status.success());
}

/// The leaves of balls:48 list a few leaf balls more than once (the copies of a big leaf set's
/// ball, one per orthant, end under different parents): the flat and URDF exports of that
/// level hold each sphere once.
#[test]
fn flat_exports_hold_each_sphere_once() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("tree.json");
    let o = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "balls:48",
        "--out",
        base.to_str().unwrap(),
        "--format",
        "json",
        "--format",
        "flat",
        "--format",
        "urdf",
        "--voxel-size",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let tree = hdma::verify::read_tree(&base).unwrap();
    let leaves = &tree.levels.last().unwrap().spheres;
    let key = |c: &[f64], r: f64| {
        (
            c.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            r.to_bits(),
        )
    };
    let distinct: std::collections::HashSet<_> =
        leaves.iter().map(|s| key(&s.center, s.radius)).collect();
    assert!(distinct.len() < leaves.len(), "no copies left to test with");
    let fl = flat::read_flat(&dir.path().join("tree.flat.json")).unwrap();
    assert_eq!(fl.len(), distinct.len());
    let again: std::collections::HashSet<_> = fl.iter().map(|s| key(&s.origin, s.radius)).collect();
    assert_eq!(again.len(), fl.len());
    let u = std::fs::read_to_string(dir.path().join("tree.urdf")).unwrap();
    assert_eq!(urdf::read_urdf_spheres(&u).len(), fl.len());
    // verify, given the flat file instead of the tree, says which file it was given.
    let flat_path = dir.path().join("tree.flat.json");
    let o = hdma(&["verify", flat_path.to_str().unwrap(), "--shape", "balls:48"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("a flat export"), "{e}");
}
