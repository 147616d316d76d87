//! `hdma batch`: the trees of many inputs with one device, resumable and shardable (the work
//! is [`hdma::batch::run_batch`]; this is its command line and progress display).
use super::input::MeshArgs;
use super::robot::parse_packages;
use super::tree_args::TreeArgs;
use anyhow::{bail, Result};
use clap::Args;
use hdma::backend::Backend;
use hdma::batch::{Event, Status};
use hdma::io::ReadOptions;
use std::path::PathBuf;
use std::time::Instant;

/// The most inputs `batch --jobs` reads ahead of the device.
const MAX_JOBS: usize = 64;

/// `hdma batch INPUT... --out-dir DIR [...]`.
#[derive(Args, Clone)]
pub struct BatchArgs {
    /// Volume files, folders (searched recursively), manifests (one input per line) and
    /// built-in shapes written shape:NAME[:SIZE[:SEED]].
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Folder for the trees (NAME.json) and the summary (JSON lines).
    #[arg(long)]
    pub out_dir: PathBuf,
    #[command(flatten)]
    pub tree: TreeArgs,
    /// Foreground = voxel value > threshold.
    #[arg(long, default_value_t = 0)]
    pub threshold: u64,
    /// Process only shard I of N of the sorted input list (e.g. 3/16 for a Slurm array task).
    #[arg(long)]
    pub shard: Option<String>,
    /// Rebuild items whose output already exists.
    #[arg(long)]
    pub force: bool,
    /// Inputs read ahead of the device.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    #[command(flatten)]
    pub extra: BatchExtraArgs,
}

/// Runs `hdma batch` on `backend`.
pub fn run<B: Backend>(backend: &mut B, args: &BatchArgs) -> Result<i32> {
    let BatchArgs {
        inputs,
        out_dir,
        tree: tree_args,
        threshold,
        shard,
        force,
        jobs,
        extra,
    } = args;
    tree_args.check()?;
    if out_dir.symlink_metadata().is_ok() && !out_dir.is_dir() {
        bail!(
            "--out-dir {}: it exists and is not a folder",
            out_dir.display()
        );
    }
    if *jobs == 0 || *jobs > MAX_JOBS {
        bail!("--jobs {jobs}: give 1 to {MAX_JOBS} inputs to read ahead");
    }
    let (mut items, notes) = hdma::batch::collect_items_noted(inputs)?;
    for n in &notes {
        eprintln!("hdma batch: note: {n}");
    }
    let batch_extras = extra.extras(tree_args.max_spheres)?;
    // Every shard refuses the same ambiguous names, before any work.
    hdma::batch::check_names(&items, &batch_extras.formats)?;
    let mut summary = "summary.jsonl".to_string();
    if let Some(s) = shard {
        let (i, n) = hdma::batch::parse_shard(s)?;
        items = hdma::batch::shard(items, i, n);
        summary = format!("summary-{i}-of-{n}.jsonl");
    }
    let opts = hdma::batch::BatchOptions {
        out_dir: out_dir.clone(),
        build: tree_args.options(false),
        threshold: *threshold,
        read: ReadOptions {
            raw_dims: extra.raw_dims.clone(),
            raw_bytes: extra.raw_bytes,
        },
        force: *force,
        prefetch: *jobs,
        summary,
        extra: batch_extras,
    };
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let start = Instant::now();
    let (mut done, mut todo, mut total) = (0usize, 0usize, 0usize);
    let mut on_event = |e: Event| match e {
        Event::Start { total: t, todo: n } => {
            total = t;
            todo = n;
            eprintln!(
                "hdma batch: {t} items, {n} to build, {} already done",
                t - n
            );
        }
        Event::Rebuild { item, why } => {
            eprintln!("hdma batch: rebuilding {}: {why}", item.label());
        }
        Event::Done(rep) => {
            if rep.status == Status::Skipped {
                return;
            }
            done += 1;
            let el = start.elapsed().as_secs_f64();
            let rate = done as f64 / el.max(1e-9);
            let eta = (todo.saturating_sub(done)) as f64 / rate.max(1e-9);
            let what = match &rep.error {
                Some(e) => e.clone(),
                None => format!("{} levels", rep.spheres_per_level.len()),
            };
            if tty {
                eprint!(
                    "\r\x1b[2K[{done}/{todo}] {rate:.2} items/s, ETA {eta:.0} s: {} {what}",
                    rep.input
                );
                if done == todo {
                    eprintln!();
                }
            } else {
                eprintln!(
                    "hdma batch: [{done}/{todo}] {} {} {what}",
                    rep.input, rep.status
                );
            }
        }
    };
    eprintln!("hdma batch: device {}", backend.describe());
    let reports = hdma::batch::run_batch(backend, &items, &opts, &mut on_event)?;
    let failed: Vec<_> = reports
        .iter()
        .filter(|r| r.status == Status::Failed)
        .collect();
    let built = reports.iter().filter(|r| r.status == Status::Built).count();
    println!(
        "{} items: {built} built, {} skipped, {} failed in {:.2} s (of {total}); summary in {}",
        reports.len(),
        reports
            .iter()
            .filter(|r| r.status == Status::Skipped)
            .count(),
        failed.len(),
        start.elapsed().as_secs_f64(),
        out_dir.join(&opts.summary).display()
    );
    for f in &failed {
        println!("failed: {}: {}", f.input, f.error.as_deref().unwrap_or(""));
    }
    Ok(if failed.is_empty() { 0 } else { 1 })
}

/// The options `hdma batch` takes beyond volumes: `.raw` layout, mesh voxelization, export
/// formats and robot spherization (the same flags as `build` and `robot`).
#[derive(Args, Clone)]
pub struct BatchExtraArgs {
    /// Extents of .raw inputs, e.g. 64,64,32.
    #[arg(long, value_delimiter = ',')]
    pub raw_dims: Option<Vec<usize>>,
    /// Bytes per voxel of .raw inputs (1, 2, 4 or 8, little-endian).
    #[arg(long)]
    pub raw_bytes: Option<usize>,
    #[command(flatten)]
    pub mesh: MeshArgs,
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

impl BatchExtraArgs {
    /// The library's batch extras; `max_spheres` is the tree option (flat, urdf and obj take
    /// that level).
    pub fn extras(&self, max_spheres: Option<usize>) -> Result<hdma::batch::BatchExtras> {
        let packages = parse_packages(&self.package, false)?;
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
