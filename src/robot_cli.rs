//! The CLI side of `hdma robot` and of the mesh check of `hdma verify` (kept out of main.rs).
use anyhow::{bail, Result};
use clap::Args;
use hdma::backend::Backend;
use std::path::{Path, PathBuf};

/// `hdma robot ROBOT.urdf --out-dir DIR [...]`.
#[derive(Args, Clone)]
pub struct RobotArgs {
    /// The robot's URDF.
    pub urdf: PathBuf,
    /// Folder for ROBOT.urdf, ROBOT.curobo.yml, ROBOT.mjcf.xml and links/LINK.json.
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Replace the output folder if it exists and is not empty.
    #[arg(long)]
    pub force: bool,
    /// Voxels along the longest side of each link.
    #[arg(long, default_value_t = 64, value_name = "N")]
    pub resolution: usize,
    /// One voxel size for every link, in metres (overrides --resolution).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub voxel_size: Option<f64>,
    /// At most K spheres per link (the finest level with at most K; default 32 when no
    /// budget is given).
    #[arg(long, value_name = "K", conflicts_with = "spheres")]
    pub spheres_per_link: Option<usize>,
    /// At most N spheres for the whole robot, shared by link volume (each link at least 1).
    #[arg(long, value_name = "N")]
    pub spheres: Option<usize>,
    /// Metres added to every radius in the URDF, YAML and MJCF outputs.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "M",
        allow_negative_numbers = true
    )]
    pub padding: f64,
    /// Where package://NAME/ points (repeatable), e.g. --package panda_description=/opt/ros/share/panda_description.
    #[arg(long, value_name = "NAME=DIR")]
    pub package: Vec<String>,
    /// Cover only the voxel centres inside each link's geometry instead of bounding every
    /// point of every triangle.
    #[arg(long)]
    pub centre_only: bool,
    #[command(flatten)]
    pub tree: super::TreeArgs,
}

/// Runs `hdma robot` on `backend`.
pub fn robot_cmd<B: Backend>(
    backend: &mut B,
    a: &RobotArgs,
    common: &super::Common,
) -> Result<i32> {
    let mut packages = Vec::new();
    for p in &a.package {
        let Some((n, d)) = p.split_once('=') else {
            bail!("--package {p}: expected NAME=DIR");
        };
        if !Path::new(d).is_dir() {
            bail!("--package {p}: {d} is not a folder");
        }
        packages.push((n.to_string(), PathBuf::from(d)));
    }
    let opts = hdma::robot::RobotOptions {
        resolution: a.resolution,
        voxel_size: a.voxel_size,
        spheres_per_link: a.spheres_per_link,
        spheres: a.spheres,
        padding: a.padding,
        packages,
        centre_only: a.centre_only,
        build: a.tree.options(false),
        force: a.force,
    };
    if common.verbose {
        eprintln!("hdma: device: {}", backend.describe());
    }
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut progress = |s: &str| {
        if tty {
            eprint!("\r\x1b[2Khdma robot: {s}");
        } else {
            eprintln!("hdma robot: {s}");
        }
    };
    let rep = hdma::robot::spherize_robot(backend, &a.urdf, &a.out_dir, &opts, &mut progress)?;
    if tty {
        eprintln!();
    }
    println!(
        "{}: {} links spherized on {} in {:.2} s",
        a.urdf.display(),
        rep.links.len(),
        backend.describe(),
        rep.seconds
    );
    println!(
        "{:<28} {:>8} {:>6} {:>10} {:>16}",
        "link", "spheres", "level", "voxel m", "grid"
    );
    for l in &rep.links {
        println!(
            "{:<28} {:>8} {:>6} {:>10.5} {:>16}",
            l.link,
            l.spheres,
            format!("{}/{}", l.level, l.levels),
            l.voxel_size,
            format!("{:?}", l.dims)
        );
    }
    if !rep.without_collision.is_empty() {
        println!(
            "kept without collision: {}",
            rep.without_collision.join(", ")
        );
    }
    println!(
        "{} spheres in all; wrote {}",
        rep.links.iter().map(|l| l.spheres).sum::<usize>(),
        a.out_dir.display()
    );
    Ok(0)
}

/// The mesh check of `hdma verify TREE MESH`; prints per level and returns whether it holds
/// (always true with `centre_only`, where bounding is not promised).
pub fn verify_mesh_cmd(
    tree_path: &Path,
    tree: &hdma::tree::SphereTree,
    mesh_path: &Path,
    centre_only: bool,
) -> Result<bool> {
    let world = hdma::export::read_world(tree_path)?;
    let mesh = hdma::mesh::read_mesh(mesh_path)?;
    let m = hdma::mesh::bound::to_voxel_space(&mesh, &world);
    let rep = hdma::verify_mesh::verify_mesh(tree, &m, hdma::verify_mesh::DEFAULT_DEPTH);
    println!(
        "mesh {}: every triangle cut at the voxel faces, a piece proven when one sphere holds its vertices (halved up to {} times):",
        mesh_path.display(),
        hdma::verify_mesh::DEFAULT_DEPTH
    );
    println!(
        "{:>5} {:>9} {:>10} {:>10} {:>11}",
        "level", "spheres", "pieces", "unproven", "unproven %"
    );
    for (i, l) in rep.levels.iter().enumerate() {
        println!(
            "{:>5} {:>9} {:>10} {:>10} {:>11.4}",
            i, l.spheres, l.pieces, l.unproven_pieces, l.unproven_area_percent
        );
    }
    let ok = rep.bounded();
    if centre_only {
        println!(
            "mesh bound: {} (not required with --centre-only)",
            if ok { "holds" } else { "does not hold" }
        );
        return Ok(true);
    }
    println!("mesh bound: {}", if ok { "holds" } else { "FAILS" });
    Ok(ok)
}

/// Outputs that carry units (URDF: metres) refuse a volume without `--voxel-size`: its voxels
/// have no unit (a mesh's coordinates are its units).
pub fn check_units(
    outputs: &[(hdma::export::Format, PathBuf)],
    is_mesh: bool,
    voxel_size: Option<f64>,
) -> Result<()> {
    if is_mesh || voxel_size.is_some() {
        return Ok(());
    }
    if let Some((_, p)) = outputs
        .iter()
        .find(|(f, _)| *f == hdma::export::Format::Urdf)
    {
        bail!(
            "{}: URDF is in metres and a volume's voxels have no unit: give --voxel-size (metres per voxel)",
            p.display()
        );
    }
    Ok(())
}

/// The options `hdma batch` takes beyond volumes: `.raw` layout, mesh voxelization, export
/// formats and robot spherization (the same flags as `build` and `robot`).
#[derive(Args, Clone)]
pub struct BatchArgs {
    /// Extents of .raw inputs, e.g. 64,64,32.
    #[arg(long, value_delimiter = ',')]
    pub raw_dims: Option<Vec<usize>>,
    /// Bytes per voxel of .raw inputs (1, 2, 4 or 8, little-endian).
    #[arg(long)]
    pub raw_bytes: Option<usize>,
    #[command(flatten)]
    pub mesh: super::MeshArgs,
    /// Formats written beside each NAME.json (repeatable): sph, flat, urdf, obj.
    #[arg(long = "format", value_name = "FORMAT")]
    pub formats: Vec<hdma::export::Format>,
    /// For sph: the branching factor (default 8).
    #[arg(long, value_name = "B")]
    pub sph_branch: Option<usize>,
    /// For sph: the file's levels (default 3).
    #[arg(long, value_name = "N")]
    pub sph_levels: Option<usize>,
    /// For obj: icosahedron subdivisions per sphere.
    #[arg(long, value_name = "D", default_value_t = hdma::export::obj::DEFAULT_DETAIL)]
    pub obj_detail: usize,
    /// Robots (.urdf inputs): at most K spheres per link.
    #[arg(long, value_name = "K")]
    pub spheres_per_link: Option<usize>,
    /// Robots: metres added to every radius.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "M",
        allow_negative_numbers = true
    )]
    pub padding: f64,
    /// Robots: where package://NAME/ points (repeatable).
    #[arg(long, value_name = "NAME=DIR")]
    pub package: Vec<String>,
}

impl BatchArgs {
    /// The library's batch extras; `max_spheres` is the tree option (flat, urdf and obj take
    /// that level).
    pub fn extras(&self, max_spheres: Option<usize>) -> Result<hdma::batch::BatchExtras> {
        let mut packages = Vec::new();
        for p in &self.package {
            let Some((n, d)) = p.split_once('=') else {
                bail!("--package {p}: expected NAME=DIR");
            };
            packages.push((n.to_string(), PathBuf::from(d)));
        }
        if let Some(s) = self.mesh.voxel_size {
            if !(s.is_finite() && s > 0.0) {
                bail!("--voxel-size {s}: expected a positive number");
            }
        }
        Ok(hdma::batch::BatchExtras {
            voxelize: hdma::mesh::VoxelizeOptions {
                resolution: self.mesh.resolution,
                voxel_size: self.mesh.voxel_size,
                conservative: self.mesh.conservative,
            },
            centre_only: self.mesh.centre_only,
            formats: self.formats.clone(),
            max_spheres,
            branch: self.sph_branch,
            sph_levels: self.sph_levels,
            obj_detail: self.obj_detail,
            voxel_size: self.mesh.voxel_size,
            robot: hdma::robot::RobotOptions {
                resolution: self.mesh.resolution,
                voxel_size: self.mesh.voxel_size,
                spheres_per_link: self.spheres_per_link,
                padding: self.padding,
                packages,
                centre_only: self.mesh.centre_only,
                ..Default::default()
            },
        })
    }
}
