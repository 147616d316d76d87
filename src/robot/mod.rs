//! `hdma robot`: spherize every link of a URDF on one device and write what planners and
//! simulators read.
//!
//! 1. [`urdf::parse`] reads the links (collision elements with their `<origin>` and geometry,
//!    inertials) and joints; mesh paths are resolved as PyBullet and yourdfpy do
//!    ([`resolve_mesh`]).
//! 2. Each link's collision elements are merged into one mesh in the link frame
//!    ([`geometry`]): meshes scaled and placed, primitives as polyhedra that contain them.
//! 3. Each link is voxelized (bounded by default: [`crate::mesh::bound`]), its tree built on the
//!    caller's backend and bounded, and one level chosen by the sphere budget.
//! 4. Into the output folder (written whole under a temporary name, then renamed: no partial
//!    folder): `ROBOT.urdf` (collisions = spheres), `ROBOT.curobo.yml`, `ROBOT.mjcf.xml` and
//!    `links/LINK.json` (each link's whole tree, in link-frame metres).
//!
//! Every input problem is found before any build: one line naming the URDF, the link and the
//! path.
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::export::{choose_level, level_spheres, sanitize_name, World, WorldSphere};
use crate::mesh::{Mesh, VoxelizeOptions};
use crate::tree::{build, BuildOptions, SphereTree};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub mod geometry;
pub mod urdf;
pub mod writers;

use urdf::{Geometry, Urdf};
use writers::LinkSpheres;

/// Spheres per link when no budget is given.
pub const DEFAULT_SPHERES_PER_LINK: usize = 32;

/// Options of [`spherize_robot`].
#[derive(Clone, Debug)]
pub struct RobotOptions {
    /// Voxels along the longest side of each link (without `voxel_size`).
    pub resolution: usize,
    /// One voxel size for every link, in metres.
    pub voxel_size: Option<f64>,
    /// At most this many spheres per link (the finest level that fits).
    pub spheres_per_link: Option<usize>,
    /// At most this many spheres for the whole robot, shared by volume (see [`budgets`]).
    pub spheres: Option<usize>,
    /// Added to every radius of the URDF, YAML and MJCF outputs (metres).
    pub padding: f64,
    /// `--package NAME=DIR`.
    pub packages: Vec<(String, PathBuf)>,
    /// Today's centre cover instead of bounding every mesh.
    pub centre_only: bool,
    /// Tree options.
    pub build: BuildOptions,
    /// Replace a non-empty output folder.
    pub force: bool,
}

impl Default for RobotOptions {
    fn default() -> Self {
        RobotOptions {
            resolution: 64,
            voxel_size: None,
            spheres_per_link: None,
            spheres: None,
            padding: 0.0,
            packages: Vec::new(),
            centre_only: false,
            build: BuildOptions {
                ..Default::default()
            },
            force: false,
        }
    }
}

/// One spherized link.
#[derive(Clone, Debug)]
pub struct LinkReport {
    /// Name of the link.
    pub link: String,
    /// Spheres written for the link (the chosen level).
    pub spheres: usize,
    /// The chosen level (root first) and the tree's level count.
    pub level: usize,
    /// Levels of the link's tree.
    pub levels: usize,
    /// Voxel size (metres) and grid.
    pub voxel_size: f64,
    /// Extents of the link's voxel grid.
    pub dims: [usize; 3],
    /// Object voxels.
    pub object_voxels: usize,
    /// Wall time spent on the link, in seconds.
    pub seconds: f64,
}

/// What [`spherize_robot`] did.
#[derive(Clone, Debug)]
pub struct RobotReport {
    /// Name of the robot (the `<robot name>` attribute).
    pub robot: String,
    /// Spherized links, in URDF order.
    pub links: Vec<LinkReport>,
    /// Links without collision geometry (kept as they are).
    pub without_collision: Vec<String>,
    /// The files written.
    pub files: Vec<PathBuf>,
    /// Wall time of the whole run, in seconds.
    pub seconds: f64,
}

/// A link's merged collision mesh in the link frame.
#[derive(Clone, Debug)]
pub struct LinkMesh {
    /// Name of the link.
    pub link: String,
    /// Its collision geometries merged into one mesh (link frame).
    pub mesh: Mesh,
}

fn err(urdf: &Path, msg: impl Into<String>) -> Error {
    Error::format(urdf, msg)
}

/// The file a URDF mesh `filename` names: `package://PKG/REST` from `--package PKG=DIR`, else
/// (as PyBullet and yourdfpy do) `D/PKG/REST` or, when `D` is named `PKG`, `D/REST`, for `D`
/// the URDF's folder and each of its parents; `file://PATH`; a relative path from the URDF's
/// folder.
pub fn resolve_mesh(
    urdf_path: &Path,
    filename: &str,
    packages: &[(String, PathBuf)],
) -> std::result::Result<PathBuf, String> {
    let base = urdf_path
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(Path::new("."));
    if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, tail) = rest.split_once('/').unwrap_or((rest, ""));
        if let Some((_, dir)) = packages.iter().find(|(n, _)| n == pkg) {
            let p = dir.join(tail);
            return if p.is_file() {
                Ok(p)
            } else {
                Err(format!(
                    "{}: no such file (from --package {pkg}={})",
                    p.display(),
                    dir.display()
                ))
            };
        }
        let abs = std::fs::canonicalize(base).unwrap_or_else(|_| base.to_path_buf());
        for d in abs.ancestors() {
            let p = d.join(pkg).join(tail);
            if p.is_file() {
                return Ok(p);
            }
            if d.file_name().is_some_and(|n| n == pkg) {
                let p = d.join(tail);
                if p.is_file() {
                    return Ok(p);
                }
            }
        }
        return Err(format!(
            "unknown package '{pkg}': '{filename}' is not under the URDF's folder or its parents (give --package {pkg}=DIR)"
        ));
    }
    let p = match filename.strip_prefix("file://") {
        Some(abs) => PathBuf::from(abs),
        None => {
            let p = Path::new(filename);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                base.join(p)
            }
        }
    };
    if p.is_file() {
        Ok(p)
    } else if p.exists() {
        Err(format!("{}: not a file", p.display()))
    } else {
        Err(format!("{}: no such file", p.display()))
    }
}

/// `to` relative to the folder `from` (both absolute), `to` itself when they share no root.
pub fn relative_path(from: &Path, to: &Path) -> PathBuf {
    let a: Vec<_> = from.components().collect();
    let b: Vec<_> = to.components().collect();
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common == 0 {
        return to.to_path_buf();
    }
    let mut p = PathBuf::new();
    for _ in common..a.len() {
        p.push("..");
    }
    for c in &b[common..] {
        p.push(c.as_os_str());
    }
    p
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

/// Reads the URDF and every link's collision geometry, merged per link in the link frame
/// (links without collision elements are left out).
pub fn load_links(
    urdf_path: &Path,
    packages: &[(String, PathBuf)],
) -> Result<(Urdf, Vec<LinkMesh>)> {
    let bytes = crate::io::read_file(urdf_path)?;
    let text = String::from_utf8(bytes).map_err(|_| err(urdf_path, "not UTF-8 text"))?;
    let urdf = urdf::parse(text).map_err(|m| err(urdf_path, m))?;
    let mut out = Vec::new();
    for link in &urdf.links {
        if link.collisions.is_empty() {
            continue;
        }
        let at = |m: String| err(urdf_path, format!("link '{}': {m}", link.name));
        let mut mesh = Mesh::default();
        for c in &link.collisions {
            let part = match &c.geometry {
                Geometry::Box(s) => {
                    if !s.iter().all(|&v| positive(v)) {
                        return Err(at(format!(
                            "box size {} {} {}: degenerate (every side must be > 0)",
                            s[0], s[1], s[2]
                        )));
                    }
                    geometry::place(&geometry::cuboid(*s), [1.0; 3], &c.origin)
                }
                Geometry::Cylinder { radius, length } => {
                    if !positive(*radius) || !positive(*length) {
                        return Err(at(format!("cylinder radius {radius} length {length}: degenerate (both must be > 0)")));
                    }
                    geometry::place(&geometry::cylinder(*radius, *length), [1.0; 3], &c.origin)
                }
                Geometry::Capsule { radius, length } => {
                    if !positive(*radius) || !(length.is_finite() && *length >= 0.0) {
                        return Err(at(format!(
                            "capsule radius {radius} length {length}: degenerate"
                        )));
                    }
                    geometry::place(&geometry::capsule(*radius, *length), [1.0; 3], &c.origin)
                }
                Geometry::Sphere(r) => {
                    if !positive(*r) {
                        return Err(at(format!("sphere radius {r}: degenerate (must be > 0)")));
                    }
                    geometry::place(&geometry::sphere(*r, [0.0; 3]), [1.0; 3], &c.origin)
                }
                Geometry::Mesh { filename, scale } => {
                    if scale.iter().any(|v| !v.is_finite() || *v == 0.0) {
                        return Err(at(format!(
                            "mesh '{filename}': degenerate scale {} {} {} (every factor must be finite and non-zero)",
                            scale[0], scale[1], scale[2]
                        )));
                    }
                    let path = resolve_mesh(urdf_path, filename, packages)
                        .map_err(|m| at(format!("mesh '{filename}': {m}")))?;
                    let m = crate::mesh::read_mesh(&path)
                        .map_err(|e| at(format!("mesh '{filename}': {e}")))?;
                    geometry::place(&m, *scale, &c.origin)
                }
            };
            geometry::append(&mut mesh, &part);
        }
        out.push(LinkMesh {
            link: link.name.clone(),
            mesh,
        });
    }
    Ok((urdf, out))
}

/// The sphere budget of each link: `per_link`; or `total` shared in proportion to the links'
/// volumes (object voxels × voxel size³), at least 1 each and at most `total` in all (the
/// shares rounded down, then the spheres left over to the largest remainders; the links
/// raised to 1 paid for by the largest shares); or [`DEFAULT_SPHERES_PER_LINK`]. With fewer
/// spheres than links, 1 each (the caller refuses such a budget).
pub fn budgets(volumes: &[f64], per_link: Option<usize>, total: Option<usize>) -> Vec<usize> {
    match (per_link, total) {
        (Some(k), _) => vec![k; volumes.len()],
        (None, Some(n)) => {
            let sum: f64 = volumes.iter().sum::<f64>().max(f64::MIN_POSITIVE);
            let share: Vec<f64> = volumes.iter().map(|v| n as f64 * v / sum).collect();
            let mut b: Vec<usize> = share.iter().map(|s| (s.floor() as usize).max(1)).collect();
            // Over the total (links raised to 1): the largest shares give one back, in turn.
            while b.iter().sum::<usize>() > n {
                let Some(i) = (0..b.len())
                    .filter(|&i| b[i] > 1)
                    .max_by_key(|&i| (b[i], usize::MAX - i))
                else {
                    break;
                };
                b[i] -= 1;
            }
            // Under it: the largest remainders get one more each, first index on ties.
            let mut left = n.saturating_sub(b.iter().sum());
            let mut order: Vec<usize> = (0..b.len()).collect();
            order.sort_by(|&i, &j| {
                (share[j] - b[j] as f64)
                    .total_cmp(&(share[i] - b[i] as f64))
                    .then(i.cmp(&j))
            });
            for i in order {
                if left == 0 {
                    break;
                }
                if share[i] > b[i] as f64 {
                    b[i] += 1;
                    left -= 1;
                }
            }
            b
        }
        (None, None) => vec![DEFAULT_SPHERES_PER_LINK; volumes.len()],
    }
}

/// The finest level with at most `k` spheres, or the root level when even it has more.
fn level_for(tree: &SphereTree, k: usize) -> usize {
    choose_level(tree, Some(k)).unwrap_or(0)
}

/// Checks the output folder before any work: a non-empty folder needs `force`.
pub fn check_out_dir(dir: &Path, force: bool) -> Result<()> {
    if dir.is_file() {
        return Err(err(dir, "exists and is not a folder"));
    }
    if dir.is_dir() && !force {
        let nonempty = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .next()
            .is_some();
        if nonempty {
            return Err(err(
                dir,
                "exists and is not empty (use --force to replace it)",
            ));
        }
    }
    let parent = dir
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(err(
            dir,
            format!("the folder {} does not exist", parent.display()),
        ));
    }
    Ok(())
}

/// Spherizes every link of the URDF at `urdf_path` on `backend` and writes the outputs into
/// `out_dir` (see the module docs). `progress` hears one line per link.
pub fn spherize_robot<B: Backend>(
    backend: &mut B,
    urdf_path: &Path,
    out_dir: &Path,
    opts: &RobotOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<RobotReport> {
    let start = Instant::now();
    check_out_dir(out_dir, opts.force)?;
    if !(opts.padding.is_finite() && opts.padding >= 0.0) {
        return Err(Error::Invalid(format!(
            "--padding {}: expected a number ≥ 0 (metres)",
            opts.padding
        )));
    }
    if opts.spheres_per_link == Some(0) || opts.spheres == Some(0) {
        return Err(Error::Invalid(
            "a sphere budget of 0: expected at least 1".into(),
        ));
    }
    let (urdf, meshes) = load_links(urdf_path, &opts.packages)?;
    let n = meshes.len();
    // Refused before any link is voxelized: the count of links is known once they are read.
    if let Some(total) = opts.spheres.filter(|&t| t < n) {
        return Err(err(
            urdf_path,
            format!(
                "--spheres {total}: fewer than the {n} links with collision geometry (each needs \
                 at least one sphere); give at least {n}, or --spheres-per-link"
            ),
        ));
    }
    let vox = VoxelizeOptions {
        resolution: opts.resolution,
        voxel_size: opts.voxel_size,
        conservative: false,
    };
    // Voxelize every link first: every input error comes before any build.
    let mut grids = Vec::with_capacity(meshes.len());
    for lm in &meshes {
        let at = |e: Error| err(urdf_path, format!("link '{}': {}", lm.link, e));
        let mut warn = |_: &str| {};
        if opts.centre_only {
            let v = crate::mesh::voxelize(&lm.mesh, &vox, &mut warn).map_err(at)?;
            if v.grid.count() == 0 {
                return Err(err(urdf_path, format!(
                    "link '{}': the collision geometry encloses no voxel centre (drop --centre-only or give a finer --resolution)",
                    lm.link
                )));
            }
            grids.push((v, None));
        } else {
            let (v, s) =
                crate::mesh::bound::voxelize_bounded(&lm.mesh, &vox, &mut warn).map_err(at)?;
            grids.push((v, Some(s)));
        }
    }
    let volumes: Vec<f64> = grids
        .iter()
        .map(|(v, _)| v.grid.count() as f64 * v.world.voxel_size.powi(3))
        .collect();
    let budget = budgets(&volumes, opts.spheres_per_link, opts.spheres);
    let mut trees = Vec::with_capacity(n);
    let mut reports = Vec::with_capacity(n);
    for (i, (lm, (v, surf))) in meshes.iter().zip(&grids).enumerate() {
        let t0 = Instant::now();
        let at = |e: Error| err(urdf_path, format!("link '{}': {}", lm.link, e));
        // Each link's tree ends with the best set of its budget (the level the outputs take),
        // rather than a whole tree of which only a coarser level would be used.
        let link_opts = BuildOptions {
            max_spheres: Some(
                opts.build
                    .max_spheres
                    .map_or(budget[i], |k| k.min(budget[i])),
            ),
            ..opts.build.clone()
        };
        let (mut tree, _) = build(backend, &v.grid, &link_opts, &mut |_| {}).map_err(at)?;
        if let Some(s) = surf {
            crate::mesh::bound::bound_tree(&mut tree, s).map_err(at)?;
            crate::tree::recount(&mut tree, &v.grid);
        }
        let d = v.grid.dims3();
        reports.push(LinkReport {
            link: lm.link.clone(),
            spheres: 0,
            level: 0,
            levels: tree.levels.len(),
            voxel_size: v.world.voxel_size,
            dims: d,
            object_voxels: v.grid.count(),
            seconds: t0.elapsed().as_secs_f64(),
        });
        progress(&format!(
            "[{}/{n}] {}: {:?} voxels of {:.4} m, {} levels, {:.2} s",
            i + 1,
            lm.link,
            d,
            v.world.voxel_size,
            tree.levels.len(),
            t0.elapsed().as_secs_f64()
        ));
        trees.push(tree);
    }
    let mut link_spheres = Vec::with_capacity(n);
    for (k, ((tree, (v, _)), rep)) in trees.iter().zip(&grids).zip(reports.iter_mut()).enumerate() {
        let level = level_for(tree, budget[k]);
        let spheres: Vec<WorldSphere> = level_spheres(tree, level, &v.world)?
            .into_iter()
            .map(|s| WorldSphere {
                center: s.center,
                radius: s.radius + opts.padding,
            })
            .collect();
        rep.level = level;
        rep.spheres = spheres.len();
        link_spheres.push(LinkSpheres {
            link: rep.link.clone(),
            spheres,
        });
    }
    // Write everything under a temporary name beside the output, then rename.
    let stem = urdf_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "robot".into());
    let stem = sanitize_name(&stem);
    let parent = out_dir
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(Path::new("."));
    let dname = out_dir
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "robot".into());
    // Host, PID namespace, PID and a random token: never another process's folder.
    let tmp = parent.join(crate::io::atomic::temp_name(std::ffi::OsStr::new(&dname)));
    std::fs::create_dir(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let result = (|| -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(tmp.join("links")).map_err(|e| Error::io(&tmp, e))?;
        let mut files = Vec::new();
        let mut put = |name: &str, bytes: &[u8]| -> Result<()> {
            let p = tmp.join(name);
            std::fs::write(&p, bytes).map_err(|e| Error::io(&p, e))?;
            files.push(out_dir.join(name));
            Ok(())
        };
        // Visual meshes keep loading from the output folder: their paths are rewritten
        // relative to it (absolute when no relative path exists).
        let out_abs = std::fs::canonicalize(parent)
            .map(|p| p.join(&dname))
            .unwrap_or_else(|_| out_dir.to_path_buf());
        let visual = |f: &str| -> Option<String> {
            let p = resolve_mesh(urdf_path, f, &opts.packages).ok()?;
            let p = std::fs::canonicalize(p).ok()?;
            Some(relative_path(&out_abs, &p).display().to_string())
        };
        put(
            &format!("{stem}.urdf"),
            writers::spherized_urdf(&urdf, &link_spheres, &visual).as_bytes(),
        )?;
        put(
            &format!("{stem}.curobo.yml"),
            writers::curobo_yaml(&urdf.name, &link_spheres, opts.padding).as_bytes(),
        )?;
        put(
            &format!("{stem}.mjcf.xml"),
            writers::mjcf(&urdf, &link_spheres).as_bytes(),
        )?;
        let mut used: Vec<String> = Vec::new();
        for (tree, (lm, (v, _))) in trees.iter().zip(meshes.iter().zip(&grids)) {
            let mut name = sanitize_name(&lm.link);
            while used.contains(&name) {
                name.push('_');
            }
            used.push(name.clone());
            let rel = format!("links/{name}.json");
            let p = tmp.join(&rel);
            let mut buf = Vec::new();
            crate::export::write_tree_json(&mut buf, &p, tree, Some(&World { ..v.world }))?;
            put(&rel, &buf)?;
        }
        Ok(files)
    })();
    let files = match result {
        Ok(f) => f,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    let old = parent.join(crate::io::atomic::temp_name(std::ffi::OsStr::new(&dname)));
    if out_dir.exists() {
        // Empty, or replaced with --force (checked above).
        std::fs::rename(out_dir, &old).map_err(|e| Error::io(out_dir, e))?;
    }
    if let Err(e) = std::fs::rename(&tmp, out_dir) {
        let _ = std::fs::rename(&old, out_dir);
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(Error::io(out_dir, e));
    }
    let _ = std::fs::remove_dir_all(&old);
    let without_collision = urdf
        .links
        .iter()
        .filter(|l| l.collisions.is_empty())
        .map(|l| l.name.clone())
        .collect();
    Ok(RobotReport {
        robot: urdf.name.clone(),
        links: reports,
        without_collision,
        files,
        seconds: start.elapsed().as_secs_f64(),
    })
}
