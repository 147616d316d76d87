//! `hdma robot` end to end on a small multi-link arm (tests/data/robots/arm_description:
//! package:// and relative mesh paths, collision origins with rotations, millimetre and
//! non-uniform mesh scales, box/cylinder/sphere primitives, several collisions per link, a
//! link without collision, revolute, prismatic and fixed joints): the outputs read back by a
//! Rust URDF parser (urdf-rs), the spheres bound every link's geometry (vertices, 10⁵ surface
//! samples, and `verify`'s proof on every level of every link tree), the budgets and padding,
//! bad inputs; and, when the consumer venv exists (target/ci-venv, made by .ci/run), PyBullet,
//! yourdfpy, PyYAML and MuJoCo load the outputs (the arm, and PyBullet's Panda).
use crate::common::hdma;
use hdma::export::{read_world, World};
use hdma::mesh::bound::to_voxel_space;
use hdma::robot::{load_links, LinkMesh};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

fn arm() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/robots/arm_description/urdf/arm.urdf")
}

fn robot(urdf: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut a = vec![
        "robot",
        "--backend",
        "cpu",
        urdf.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    hdma(&a)
}

/// Spheres of the cuRobo YAML, by link (a line scanner for the writer's fixed layout).
fn yaml_spheres(text: &str) -> Vec<(String, Vec<([f64; 3], f64)>)> {
    let mut out: Vec<(String, Vec<([f64; 3], f64)>)> = Vec::new();
    let mut center = None;
    for line in text.lines() {
        if line.starts_with("  \"") && line.ends_with("\":") {
            out.push((
                line.trim()
                    .trim_end_matches(':')
                    .trim_matches('"')
                    .to_string(),
                vec![],
            ));
        } else if let Some(c) = line.trim().strip_prefix("- \"center\": [") {
            let v: Vec<f64> = c
                .trim_end_matches(']')
                .split(',')
                .map(|t| t.trim().parse().unwrap())
                .collect();
            center = Some([v[0], v[1], v[2]]);
        } else if let Some(r) = line.trim().strip_prefix("\"radius\": ") {
            out.last_mut()
                .unwrap()
                .1
                .push((center.take().unwrap(), r.parse().unwrap()));
        }
    }
    out
}

fn inside_some(p: [f64; 3], spheres: &[([f64; 3], f64)]) -> bool {
    spheres.iter().any(|(c, r)| {
        let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        d <= *r
    })
}

/// `n` points uniformly on the surface of `m` (area-weighted triangles).
fn surface_samples(m: &hdma::mesh::Mesh, n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let tri: Vec<[[f64; 3]; 3]> = m
        .triangles
        .iter()
        .map(|t| t.map(|i| m.vertices[i as usize]))
        .collect();
    let area = |t: &[[f64; 3]; 3]| {
        let a = [t[1][0] - t[0][0], t[1][1] - t[0][1], t[1][2] - t[0][2]];
        let b = [t[2][0] - t[0][0], t[2][1] - t[0][1], t[2][2] - t[0][2]];
        let c = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
    };
    let mut cum = Vec::with_capacity(tri.len());
    let mut s = 0.0;
    for t in &tri {
        s += area(t);
        cum.push(s);
    }
    (0..n)
        .map(|_| {
            let x = rng.gen::<f64>() * s;
            let k = cum.partition_point(|&c| c < x).min(tri.len() - 1);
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

fn link_meshes() -> Vec<LinkMesh> {
    load_links(&arm(), &[]).unwrap().1
}

#[test]
fn arm_end_to_end_bounds_every_link() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("arm_spheres");
    let r = robot(&arm(), &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(stdout.contains("4 links spherized"), "{stdout}");
    assert!(stdout.contains("kept without collision: tool"), "{stdout}");
    // One progress line per link.
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(
        err.lines()
            .filter(|l| l.starts_with("hdma robot: ["))
            .count(),
        4,
        "{err}"
    );
    for f in [
        "arm.urdf",
        "arm.curobo.yml",
        "arm.mjcf.xml",
        "links/base.json",
        "links/upper.json",
        "links/fore.json",
        "links/carriage.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(!out.join("links/tool.json").exists());
    // A Rust URDF parser reads the spherized URDF: spheres for the spherized links, the
    // joints and inertials of the original, the link without collision as it was.
    let orig = urdf_rs::read_file(arm()).unwrap();
    let sph = urdf_rs::read_file(out.join("arm.urdf")).unwrap();
    assert_eq!(sph.name, "test_arm");
    assert_eq!(sph.links.len(), orig.links.len());
    assert_eq!(sph.joints.len(), orig.joints.len());
    for (a, b) in orig.joints.iter().zip(&sph.joints) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.origin.xyz.0, b.origin.xyz.0);
        assert_eq!(a.origin.rpy.0, b.origin.rpy.0);
    }
    let yaml = yaml_spheres(&std::fs::read_to_string(out.join("arm.curobo.yml")).unwrap());
    assert_eq!(yaml.len(), 4);
    for (a, b) in orig.links.iter().zip(&sph.links) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.inertial.mass.value, b.inertial.mass.value);
        assert_eq!(a.visual.len(), b.visual.len());
        match yaml.iter().find(|(l, _)| *l == b.name) {
            None => assert!(a.collision.is_empty() && b.collision.is_empty()),
            Some((_, spheres)) => {
                assert_eq!(b.collision.len(), spheres.len(), "{}", b.name);
                for (c, (center, r)) in b.collision.iter().zip(spheres) {
                    let urdf_rs::Geometry::Sphere { radius } = c.geometry else {
                        panic!("{}: a collision that is not a sphere", b.name);
                    };
                    assert_eq!(radius, *r);
                    assert_eq!(c.origin.xyz.0, *center);
                }
            }
        }
    }
    // The MJCF: one body per link, one sphere geom per sphere, hinge/slide joints.
    let mj = std::fs::read_to_string(out.join("arm.mjcf.xml")).unwrap();
    let doc = roxmltree::Document::parse(&mj).unwrap();
    let bodies = doc.descendants().filter(|n| n.has_tag_name("body")).count();
    assert_eq!(bodies, 5);
    let geoms = doc.descendants().filter(|n| n.has_tag_name("geom")).count();
    assert_eq!(geoms, yaml.iter().map(|l| l.1.len()).sum::<usize>());
    let kinds: Vec<&str> = doc
        .descendants()
        .filter(|n| n.has_tag_name("joint"))
        .map(|n| n.attribute("type").unwrap())
        .collect();
    assert_eq!(kinds.iter().filter(|k| **k == "hinge").count(), 2);
    assert_eq!(kinds.iter().filter(|k| **k == "slide").count(), 1);
    // Every link's geometry (origins, scales, primitives applied) is inside its spheres:
    // vertices, 10⁵ surface samples, and every level of its tree proven by the mesh check.
    for lm in link_meshes() {
        let (_, spheres) = yaml.iter().find(|(l, _)| *l == lm.link).unwrap();
        for v in &lm.mesh.vertices {
            assert!(
                inside_some(*v, spheres),
                "{}: vertex {v:?} outside",
                lm.link
            );
        }
        for p in surface_samples(&lm.mesh, 100_000, 7) {
            assert!(
                inside_some(p, spheres),
                "{}: surface point {p:?} outside",
                lm.link
            );
        }
        let tp = out.join(format!("links/{}.json", lm.link));
        let tree = hdma::verify::read_tree(&tp).unwrap();
        let world = read_world(&tp).unwrap();
        let rep = hdma::verify_mesh::verify_mesh(&tree, &to_voxel_space(&lm.mesh, &world), 8);
        assert!(rep.bounded(), "{}: {:?}", lm.link, rep.levels);
    }
    // A second run without --force refuses the folder, with --force replaces it.
    let r = robot(&arm(), &out, &[]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("exists and is not empty (use --force"));
    let r = robot(&arm(), &out, &["--force", "--spheres-per-link", "4"]);
    assert!(r.status.success());
    let yaml = yaml_spheres(&std::fs::read_to_string(out.join("arm.curobo.yml")).unwrap());
    assert!(
        yaml.iter().all(|(_, s)| s.len() <= 4 && !s.is_empty()),
        "{yaml:?}"
    );
    // No temporary folder is left beside the output.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
}

#[test]
fn budgets_and_padding() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let r = robot(&arm(), &a, &["--spheres", "40"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let ya = yaml_spheres(&std::fs::read_to_string(a.join("arm.curobo.yml")).unwrap());
    let total: usize = ya.iter().map(|l| l.1.len()).sum();
    assert!((4..=40).contains(&total), "{total}");
    // The rule: shares by volume.
    assert_eq!(
        hdma::robot::budgets(&[1.0, 3.0], None, Some(40)),
        vec![10, 30]
    );
    assert_eq!(
        hdma::robot::budgets(&[1.0, 1000.0], None, Some(10)),
        vec![1, 9]
    );
    // At most the total: links raised to 1 are paid for by the largest shares, and what the
    // rounding down leaves goes to the largest remainders.
    assert_eq!(
        hdma::robot::budgets(&[100.0, 1.0, 1.0, 1.0], None, Some(4)),
        vec![1, 1, 1, 1]
    );
    assert_eq!(
        hdma::robot::budgets(&[1.0, 1.0, 1.0], None, Some(10)),
        vec![4, 3, 3]
    );
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    for _ in 0..500 {
        let links = rng.gen_range(1..12);
        let v: Vec<f64> = (0..links)
            .map(|_| rng.gen_range(0.0..1.0f64).powi(4))
            .collect();
        let n = rng.gen_range(links..200);
        let b = hdma::robot::budgets(&v, None, Some(n));
        let total: usize = b.iter().sum();
        assert!(b.iter().all(|&k| k >= 1) && total <= n, "{v:?} {n}: {b:?}");
    }
    // Fewer spheres than links: refused, naming the count; exactly one each: that many.
    let few = dir.path().join("few");
    let r = robot(&arm(), &few, &["--spheres", "3"]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("fewer than the 4 links"),
        "{e}"
    );
    let one = dir.path().join("one");
    let r = robot(&arm(), &one, &["--spheres", "4"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let y = yaml_spheres(&std::fs::read_to_string(one.join("arm.curobo.yml")).unwrap());
    assert_eq!(y.iter().map(|l| l.1.len()).sum::<usize>(), 4);
    // Padding adds to every radius, the link trees stay unpadded.
    let b = dir.path().join("b");
    let r = robot(
        &arm(),
        &b,
        &["--spheres-per-link", "8", "--padding", "0.01"],
    );
    assert!(r.status.success());
    let c = dir.path().join("c");
    let r = robot(&arm(), &c, &["--spheres-per-link", "8"]);
    assert!(r.status.success());
    let yb = yaml_spheres(&std::fs::read_to_string(b.join("arm.curobo.yml")).unwrap());
    let yc = yaml_spheres(&std::fs::read_to_string(c.join("arm.curobo.yml")).unwrap());
    for ((_, sb), (_, sc)) in yb.iter().zip(&yc) {
        for (x, y) in sb.iter().zip(sc) {
            assert_eq!(x.0, y.0);
            assert!((x.1 - y.1 - 0.01).abs() < 1e-12);
        }
    }
    let mj = std::fs::read_to_string(b.join("arm.mjcf.xml")).unwrap();
    let first = yb[0].1[0].1;
    assert!(mj.contains(&format!("size=\"{first}\"")));
    assert_eq!(
        std::fs::read(b.join("links/base.json")).unwrap(),
        std::fs::read(c.join("links/base.json")).unwrap()
    );
    // --centre-only keeps today's cover (fewer object voxels, smaller spheres).
    let d = dir.path().join("d");
    let r = robot(&arm(), &d, &["--centre-only", "--spheres-per-link", "8"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

/// Each bad input: exit 2, one line naming the URDF, the link and the path, no output folder.
#[test]
fn bad_robot_input_is_one_line_naming_link_and_path() {
    let src = arm();
    let text = std::fs::read_to_string(&src).unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        ("malformed XML", text.replace("</robot>", "</robt>"), "malformed XML"),
        (
            "missing mesh",
            text.replace("../meshes/link2.obj", "../meshes/nope.obj"),
            "link 'fore': mesh '../meshes/nope.obj': ",
        ),
        (
            "unknown package",
            text.replace("package://arm_description/meshes/link1.stl\" scale=\"0.001 0.001 0.001\"/></geometry>\n    </collision>", "package://no_such_pkg/meshes/link1.stl\" scale=\"0.001 0.001 0.001\"/></geometry>\n    </collision>"),
            "link 'upper': mesh 'package://no_such_pkg/meshes/link1.stl': unknown package 'no_such_pkg'",
        ),
        (
            "degenerate scale",
            text.replace("scale=\"1 2 1\"/></geometry>\n    </collision>", "scale=\"1 0 1\"/></geometry>\n    </collision>"),
            "link 'fore': mesh '../meshes/link2.obj': degenerate scale 1 0 1",
        ),
        (
            "degenerate box",
            text.replace("<geometry><box size=\"0.2 0.15 0.04\"/></geometry>\n    </collision>", "<geometry><box size=\"0.2 0 0.04\"/></geometry>\n    </collision>"),
            "link 'base': box size 0.2 0 0.04: degenerate",
        ),
        (
            "unsupported mesh format",
            text.replace("../meshes/link2.obj", "../meshes/link2.dae"),
            "link 'fore': mesh '../meshes/link2.dae': ",
        ),
        (
            "unreadable mesh",
            text.replace("../meshes/link2.obj", "../meshes/bad.stl"),
            "link 'fore': mesh '../meshes/bad.stl': ",
        ),
        ("not a robot", "<model/>".to_string(), "not a URDF"),
        (
            "bad number",
            text.replace("radius=\"0.025\"", "radius=\"big\""),
            "link 'fore': sphere: radius='big' is not a number",
        ),
    ];
    for (what, body, want) in cases {
        let dir = tempfile::tempdir().unwrap();
        // The same layout, so package:// and relative paths resolve as for the real arm.
        let pkg = dir.path().join("arm_description");
        std::fs::create_dir_all(pkg.join("urdf")).unwrap();
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        for f in ["link1.stl", "link2.obj", "link2_visual.obj"] {
            std::fs::copy(
                src.parent().unwrap().join("../meshes").join(f),
                pkg.join("meshes").join(f),
            )
            .unwrap();
        }
        std::fs::write(pkg.join("meshes/bad.stl"), b"not an stl").unwrap();
        std::fs::write(pkg.join("meshes/link2.dae"), b"<COLLADA/>").unwrap();
        let u = pkg.join("urdf/arm.urdf");
        std::fs::write(&u, body).unwrap();
        let out = dir.path().join("out");
        let r = robot(&u, &out, &[]);
        let e = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{what}: {e}");
        let lines: Vec<&str> = e.lines().collect();
        assert_eq!(lines.len(), 1, "{what}: {e}");
        assert!(
            lines[0].starts_with(&format!("hdma: error: {}: ", u.display())),
            "{what}: {e}"
        );
        assert!(lines[0].contains(want), "{what}: {e}");
        assert!(!out.exists(), "{what}: an output folder was left");
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left.len(), 1, "{what}: {left:?}");
    }
}

#[test]
fn primitives_contain_their_shapes_and_paths_resolve() {
    use hdma::robot::geometry::{cylinder, sphere};
    // Convex polyhedra whose faces are all at least the radius from the axis / centre.
    for (m, r, axis_only) in [
        (sphere(0.3, [0.0; 3]), 0.3, false),
        (cylinder(0.2, 1.0), 0.2, true),
    ] {
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| m.vertices[i as usize]);
            let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let d = (n[0] * a[0] + n[1] * a[1] + n[2] * a[2]) / l;
            // Outward and far enough (cap faces of the cylinder are at ±length/2).
            assert!(d > 0.0);
            if !axis_only || n[2].abs() < 1e-9 * l {
                assert!(d >= r * (1.0 - 1e-12), "face at {d} < {r}");
            }
            // Convex: every vertex on the inner side of every face.
            for v in &m.vertices {
                let s = (n[0] * (v[0] - a[0]) + n[1] * (v[1] - a[1]) + n[2] * (v[2] - a[2])) / l;
                assert!(s <= 1e-12, "not convex");
            }
        }
    }
    // package:// resolution: from the URDF's folder and its parents, and with --package.
    let u = arm();
    let p =
        hdma::robot::resolve_mesh(&u, "package://arm_description/meshes/link1.stl", &[]).unwrap();
    assert!(p.ends_with("arm_description/meshes/link1.stl"));
    let base = u.parent().unwrap().parent().unwrap().to_path_buf();
    let p = hdma::robot::resolve_mesh(
        &u,
        "package://other/meshes/link2.obj",
        &[("other".into(), base)],
    )
    .unwrap();
    assert!(p.ends_with("meshes/link2.obj"));
    let e = hdma::robot::resolve_mesh(&u, "package://other/meshes/link2.obj", &[]).unwrap_err();
    assert!(e.contains("give --package other=DIR"), "{e}");
}

/// The consumers' own loaders, from the venv .ci/run makes (skipped, with a SKIP line, when
/// it is missing).
#[test]
fn consumers_load_the_outputs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let py = std::env::var_os("HDMA_CONSUMER_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target/ci-venv/bin/python"));
    if !py.is_file() {
        println!(
            "SKIP: consumer checks (PyBullet, yourdfpy, MuJoCo, PyYAML): no {} (.ci/run makes it)",
            py.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut robots = vec![(arm(), "arm".to_string())];
    let data = Command::new(&py)
        .args([
            "-c",
            "import pybullet_data; print(pybullet_data.getDataPath())",
        ])
        .output()
        .unwrap();
    if data.status.success() {
        let d = PathBuf::from(String::from_utf8_lossy(&data.stdout).trim());
        robots.push((d.join("franka_panda/panda.urdf"), "panda".into()));
        robots.push((d.join("kuka_iiwa/model.urdf"), "model".into()));
    }
    for (urdf, stem) in robots {
        let out = dir.path().join(&stem);
        let r = robot(&urdf, &out, &[]);
        assert!(
            r.status.success(),
            "{}: {}",
            urdf.display(),
            String::from_utf8_lossy(&r.stderr)
        );
        let c = Command::new(&py)
            .arg(root.join("tests/robot_consumers.py"))
            .args([urdf.to_str().unwrap(), out.to_str().unwrap(), &stem])
            .output()
            .unwrap();
        let so = String::from_utf8_lossy(&c.stdout);
        println!("{}:\n{so}", urdf.display());
        assert!(
            c.status.success() && so.contains("consumers: ok"),
            "{so}\n{}",
            String::from_utf8_lossy(&c.stderr)
        );
    }
    let _ = World::default();
}
