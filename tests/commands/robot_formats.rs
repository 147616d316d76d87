//! The formats robot users read, from `hdma build` and `hdma batch`: `.sph` by default a
//! complete 8-ary tree of exactly 3 levels (the spheretree toolkit's default) and exactly
//! `--sph-levels N` levels; one format's failure costs no other; units (URDF needs metres);
//! `--origin` shifts a mesh; `--robot-name`/`--link-name` and an `<inertial>`; OBJ polyhedra
//! that contain their spheres (`--obj-detail`) at a size a viewer opens; batches of meshes and
//! robots with the build options.
use crate::common::hdma;
use hdma::export::sph::read_sph;
use std::path::{Path, PathBuf};

fn data(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(p)
}

fn al100() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/dgtal/Al.100.vol")
        .display()
        .to_string()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn sph_default_is_the_toolkits_shape_with_exact_levels() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = data("meshes/bunny.obj");
    let out = dir.path().join("b.json");
    let r = hdma(&[
        "build",
        "--backend",
        "cpu",
        mesh.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--format",
        "sph",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let p = dir.path().join("b.sph");
    let text = std::fs::read_to_string(&p).unwrap();
    assert_eq!(text.lines().next().unwrap(), "3 8");
    assert_eq!(text.lines().count(), 1 + 1 + 8 + 64);
    let t = read_sph(&p).unwrap();
    assert_eq!(t.levels.len(), 3);
    // Every parent holds its children (G2 in the file), so every level holds the deepest,
    // and the deepest holds the mesh (it is a bounded level of the tree).
    for l in 1..t.levels.len() {
        for (slot, n) in &t.levels[l] {
            let (_, p) = t.levels[l - 1]
                .iter()
                .find(|(s, _)| *s == slot / 8)
                .unwrap();
            assert!(dist(p.center, n.center) + n.radius <= p.radius + 1e-9);
        }
    }
    let m = hdma::mesh::read_mesh(&mesh).unwrap();
    for v in &m.vertices {
        assert!(
            t.levels[2]
                .iter()
                .any(|(_, n)| dist(n.center, *v) <= n.radius),
            "{v:?}"
        );
    }
    // --sph-levels N gives N levels, --branch B the branch, on a real volume that the old
    // default could not write.
    for (n, b) in [(1usize, 8usize), (2, 8), (4, 8), (3, 4), (5, 3)] {
        let o = dir.path().join(format!("a{n}{b}.json"));
        let r = hdma(&[
            "build",
            "--backend",
            "cpu",
            &al100(),
            "--out",
            o.to_str().unwrap(),
            "--format",
            "sph",
            "--format",
            "json",
            "--sph-levels",
            &n.to_string(),
            "--sph-branch",
            &b.to_string(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let t = read_sph(&o.with_extension("sph")).unwrap();
        assert_eq!((t.levels.len(), t.branch), (n, b));
        let tree = hdma::verify::read_tree(&o).unwrap();
        let cap = (b as u64).pow(n as u32 - 1) as usize;
        let want = tree
            .levels
            .iter()
            .rev()
            .find(|l| l.spheres.len() <= cap)
            .unwrap()
            .spheres
            .len();
        assert_eq!(t.levels[n - 1].len(), want);
    }
}

#[test]
fn one_format_failing_costs_no_other_and_units_are_stated() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("t.json");
    let os = o.to_str().unwrap();
    // --max-spheres 0 is refused (exit 2); a failing .sph not costing the JSON is in tests/export.rs.
    let r = hdma(&[
        "build",
        "--backend",
        "cpu",
        "--shape",
        "balls:40",
        "--out",
        os,
        "--format",
        "json",
        "--format",
        "sph",
        "--format",
        "flat",
        "--format",
        "obj",
        "--max-spheres",
        "0",
    ]);
    // A budget of no sphere is refused before the build: nothing is written.
    assert_eq!(r.status.code(), Some(2));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("--max-spheres 0"), "{e}");
    assert!(!o.exists() && !dir.path().join("t.sph").exists());
    assert!(!dir.path().join("t.flat.json").exists() && !dir.path().join("t.obj").exists());
    // A URDF of a volume needs metres: refused before the build, nothing written.
    let u = dir.path().join("u.json");
    let r = hdma(&[
        "build",
        "--backend",
        "cpu",
        &al100(),
        "--out",
        u.to_str().unwrap(),
        "--format",
        "urdf",
    ]);
    assert_eq!(r.status.code(), Some(2));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        e.contains(
            "u.urdf: URDF is in metres and a volume's voxels have no unit: give --voxel-size"
        ),
        "{e}"
    );
    assert!(!dir.path().join("u.urdf").exists());
    // With --voxel-size (Al.100 at 1 mm is 10 cm), names and an inertial.
    let r = hdma(&[
        "build",
        "--backend",
        "cpu",
        &al100(),
        "--out",
        u.to_str().unwrap(),
        "--format",
        "urdf",
        "--voxel-size",
        "0.001",
        "--max-spheres",
        "40",
        "--robot-name",
        "al",
        "--link-name",
        "body",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let robot = urdf_rs::read_file(dir.path().join("u.urdf")).unwrap();
    assert_eq!(robot.name, "al");
    assert_eq!(robot.links[0].name, "body");
    assert_eq!(robot.links[0].inertial.mass.value, 1.0);
    let n = robot.links[0].collision.len();
    assert!(n > 0 && n <= 40);
    for c in &robot.links[0].collision {
        assert!(
            c.origin.xyz.0.iter().all(|v| (0.0..0.101).contains(v)),
            "{:?}",
            c.origin.xyz
        );
    }
    // --origin on a mesh shifts it: same spheres, moved by the offset.
    let mesh = data("meshes/duck_vhacd.obj");
    let a = dir.path().join("a.json");
    let b = dir.path().join("b.json");
    for (p, extra) in [(&a, None), (&b, Some("1,-2,3"))] {
        let mut args = vec![
            "build",
            "--backend",
            "cpu",
            mesh.to_str().unwrap(),
            "--out",
            p.to_str().unwrap(),
            "--format",
            "flat",
        ];
        if let Some(x) = extra {
            args.extend(["--origin", x]);
        }
        assert!(hdma(&args).status.success());
    }
    let fa = hdma::export::flat::read_flat(&dir.path().join("a.flat.json")).unwrap();
    let fb = hdma::export::flat::read_flat(&dir.path().join("b.flat.json")).unwrap();
    assert_eq!(fa.len(), fb.len());
    for (x, y) in fa.iter().zip(&fb) {
        assert!((y.origin[0] - x.origin[0] - 1.0).abs() < 1e-9);
        assert!((y.origin[1] - x.origin[1] + 2.0).abs() < 1e-9);
        assert!((y.origin[2] - x.origin[2] - 3.0).abs() < 1e-9);
        assert_eq!(x.radius, y.radius);
    }
}

/// Reads an OBJ's objects as (vertices, faces) with absolute 1-based indices.
fn obj_objects(text: &str) -> Vec<(Vec<[f64; 3]>, Vec<[usize; 3]>)> {
    let mut all = Vec::new();
    let mut out: Vec<(Vec<[f64; 3]>, Vec<[usize; 3]>)> = Vec::new();
    for l in text.lines() {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.first() {
            Some(&"o") => out.push((vec![], vec![])),
            Some(&"v") => {
                let v = [
                    t[1].parse().unwrap(),
                    t[2].parse().unwrap(),
                    t[3].parse().unwrap(),
                ];
                all.push(v);
                out.last_mut().unwrap().0.push(v);
            }
            Some(&"f") => out.last_mut().unwrap().1.push([
                t[1].parse().unwrap(),
                t[2].parse().unwrap(),
                t[3].parse().unwrap(),
            ]),
            _ => {}
        }
    }
    // Faces index the file's vertices.
    for o in out.iter_mut() {
        let verts: Vec<[f64; 3]> = o.1.iter().flatten().map(|&i| all[i - 1]).collect();
        let _ = verts;
    }
    out.into_iter()
        .map(|(v, f)| {
            let first = f.iter().flatten().copied().min().unwrap_or(1);
            (v, f.into_iter().map(|t| t.map(|i| i - first)).collect())
        })
        .collect()
}

#[test]
fn obj_polyhedra_contain_their_spheres_and_stay_small() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("al.json");
    for d in [0usize, 1, 2] {
        let r = hdma(&[
            "build",
            "--backend",
            "cpu",
            &al100(),
            "--out",
            o.to_str().unwrap(),
            "--force",
            "--format",
            "obj",
            "--format",
            "flat",
            "--obj-detail",
            &d.to_string(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let text = std::fs::read_to_string(dir.path().join("al.obj")).unwrap();
        let flat = hdma::export::flat::read_flat(&dir.path().join("al.flat.json")).unwrap();
        let objs = obj_objects(&text);
        assert_eq!(objs.len(), flat.len());
        assert_eq!(objs.len(), 5391);
        // Every face plane at least the radius from the centre: the polyhedron holds the sphere.
        for ((v, f), s) in objs.iter().zip(&flat).step_by(7) {
            assert_eq!(f.len(), 20 * 4usize.pow(d as u32));
            for t in f {
                let [a, b, c] = t.map(|i| v[i]);
                let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                let n = [
                    e1[1] * e2[2] - e1[2] * e2[1],
                    e1[2] * e2[0] - e1[0] * e2[2],
                    e1[0] * e2[1] - e1[1] * e2[0],
                ];
                let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                let dd = (n[0] * (a[0] - s.origin[0])
                    + n[1] * (a[1] - s.origin[1])
                    + n[2] * (a[2] - s.origin[2]))
                    / l;
                assert!(
                    dd >= s.radius,
                    "detail {d}: a face at {dd} < radius {}",
                    s.radius
                );
            }
        }
        let mb = text.len() as f64 / 1e6;
        println!("Al.100 leaves (5391 spheres), --obj-detail {d}: {mb:.1} MB");
        if d == 1 {
            assert!(mb < 20.0, "{mb} MB");
        }
    }
    // The library's UV-sphere writer contains its spheres too.
    let s = vec![hdma::export::WorldSphere {
        center: [1.0, 2.0, 3.0],
        radius: 0.5,
    }];
    let mut buf = Vec::new();
    hdma::export::obj::write_obj(&mut buf, Path::new("x.obj"), &s).unwrap();
    let objs = obj_objects(&String::from_utf8(buf).unwrap());
    for t in &objs[0].1 {
        let [a, b, c] = t.map(|i| objs[0].0[i]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let dd = (n[0] * (a[0] - 1.0) + n[1] * (a[1] - 2.0) + n[2] * (a[2] - 3.0)) / l;
        assert!(dd >= 0.5, "{dd}");
    }
}

#[test]
fn batch_takes_meshes_and_robots_with_build_options() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    for f in ["bunny.obj", "cloth_z_up.obj"] {
        std::fs::copy(data("meshes").join(f), meshes.join(f)).unwrap();
    }
    let arm = data("robots/arm_description/urdf/arm.urdf");
    let out = dir.path().join("trees");
    let duck = data("meshes/duck_vhacd.obj");
    let args = [
        "batch",
        "--backend",
        "cpu",
        meshes.to_str().unwrap(),
        arm.to_str().unwrap(),
        duck.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "--resolution",
        "24",
        "--format",
        "sph",
        "--format",
        "urdf",
        "--format",
        "obj",
        "--max-spheres",
        "30",
        "--spheres-per-link",
        "5",
    ];
    let r = hdma(&args);
    let so = String::from_utf8_lossy(&r.stdout);
    assert!(
        r.status.success(),
        "{so}{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(so.starts_with("4 items: 4 built"), "{so}");
    for f in ["bunny", "cloth_z_up", "duck_vhacd"] {
        let t = hdma::verify::read_tree(&out.join(format!("{f}.json"))).unwrap();
        // --resolution 24: 24 voxels along the longest side, plus the margin.
        assert_eq!(*t.dims.iter().max().unwrap(), 26, "{f}");
        let w = hdma::export::read_world(&out.join(format!("{f}.json"))).unwrap();
        assert!(w.voxel_size < 1.0);
        for e in ["sph", "urdf", "obj"] {
            assert!(out.join(format!("{f}.{e}")).is_file(), "{f}.{e}");
        }
        let u = urdf_rs::read_file(out.join(format!("{f}.urdf"))).unwrap();
        assert!(u.links[0].collision.len() <= 30);
        // Bounded by default, as `build`.
        let m = hdma::mesh::read_mesh(&if f == "duck_vhacd" {
            data("meshes/duck_vhacd.obj")
        } else {
            meshes.join(format!("{f}.obj"))
        })
        .unwrap();
        let rep = hdma::verify_mesh::verify_mesh(&t, &hdma::mesh::bound::to_voxel_space(&m, &w), 8);
        assert!(rep.bounded(), "{f}");
    }
    let y = std::fs::read_to_string(out.join("arm/arm.curobo.yml")).unwrap();
    assert!(y.matches("\"radius\"").count() <= 20);
    // A rerun skips everything; a folder with no input is an error, not "0 items".
    let r = hdma(&args);
    assert!(String::from_utf8_lossy(&r.stdout).starts_with("4 items: 0 built, 4 skipped"));
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let r = hdma(&[
        "batch",
        "--backend",
        "cpu",
        empty.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("no inputs found"));
    // A URDF of volumes needs --voxel-size: those items fail, the others are built.
    let out2 = dir.path().join("t2");
    let r = hdma(&[
        "batch",
        "--backend",
        "cpu",
        "shape:ball:16",
        "--out-dir",
        out2.to_str().unwrap(),
        "--format",
        "urdf",
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stdout).contains("give --voxel-size"));
}
