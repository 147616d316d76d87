//! `hdma robot`: every link of a URDF spherized, written as URDF, cuRobo YAML, MJCF and
//! per-link trees.
use super::tree_args::TreeArgs;
use super::Common;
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
    pub tree: TreeArgs,
}

/// Runs `hdma robot` on `backend`.
pub fn run<B: Backend>(backend: &mut B, a: &RobotArgs, common: &Common) -> Result<i32> {
    // The build options are refused before any link is read, as `build` and `batch` do.
    a.tree.check()?;
    let packages = parse_packages(&a.package, true)?;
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

/// The `--package NAME=DIR` options as (name, folder) pairs; with `check_dirs`, each DIR must
/// be a folder.
pub fn parse_packages(package: &[String], check_dirs: bool) -> Result<Vec<(String, PathBuf)>> {
    let mut packages = Vec::new();
    for p in package {
        let Some((n, d)) = p.split_once('=') else {
            bail!("--package {p}: expected NAME=DIR");
        };
        if check_dirs && !Path::new(d).is_dir() {
            bail!("--package {p}: {d} is not a folder");
        }
        packages.push((n.to_string(), PathBuf::from(d)));
    }
    Ok(packages)
}
