//! The `hdma` command line: distance transforms, medial axes and sphere-trees of voxel objects.
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use hdma::backend::{Backend, CpuBackend};
use hdma::cpu::edt::Border;
use hdma::io::{check_writable, read_image, same_file, stage_output, write_atomic, ReadOptions};
use hdma::tree::{build, Algorithm, BuildOptions, BuildStats, SphereTree};
use hdma::volume::{coords, Grid};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The most inputs `batch --jobs` reads ahead of the device.
const MAX_JOBS: usize = 64;

/// The built-in object used when no input is given.
const DEFAULT_SHAPE: &str = "balls:96";

#[derive(Parser)]
#[command(name = "hdma", version, about = "Sphere-trees of voxel objects from a Hierarchical Discrete Medial Axis, on the GPU", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Clone)]
struct Common {
    /// Where the per-voxel stages run: gpu (Vulkan through wgpu), cpu, or auto (gpu when an
    /// adapter exists, else cpu).
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto, global = true)]
    backend: BackendChoice,
    /// Print the device and per-level progress.
    #[arg(short, long, global = true)]
    verbose: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum BackendChoice {
    Auto,
    Gpu,
    Cpu,
}

#[derive(Args, Clone)]
struct Input {
    /// Input volume (.vol, .longvol, .pgm3d, .pgm, .raw) or mesh (.obj, .stl, .off, .ply,
    /// voxelized solid).
    input: Option<PathBuf>,
    /// A built-in shape instead of a file: NAME[:SIZE[:SEED]] with NAME one of ball,
    /// ellipsoid, torus, box, balls, disk, ring (e.g. ball:64, torus:96x96x48).
    #[arg(long, conflicts_with = "input")]
    shape: Option<String>,
    /// Foreground = voxel value > threshold.
    #[arg(long, default_value_t = 0)]
    threshold: u64,
    /// Extents of a .raw input, e.g. 64,64,32.
    #[arg(long, value_delimiter = ',')]
    raw_dims: Option<Vec<usize>>,
    /// Bytes per voxel of a .raw input (1, 2, 4 or 8, little-endian).
    #[arg(long)]
    raw_bytes: Option<usize>,
    #[command(flatten)]
    mesh: MeshArgs,
}

#[derive(Args, Clone)]
struct Output {
    /// Output file.
    #[arg(long, short)]
    out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
}

/// The options of a tree build, shared by `build` and `batch`.
#[derive(Args, Clone)]
struct TreeArgs {
    /// tight (default): levels fitted to the object, exact coverage and path coverage;
    /// extended, reversible: the paper's trees.
    #[arg(long, default_value = "tight")]
    algorithm: Algorithm,
    /// Pyramid factor (≥ 2).
    #[arg(long, default_value_t = 2)]
    factor: usize,
    /// background: outside the grid is background; ignore: only in-grid background counts.
    #[arg(long, default_value = "background")]
    border: Border,
    /// Also count the leaves' error and refuse the tree unless they reconstruct the input
    /// exactly (0 by construction; adds 15–20 % to a build; `hdma verify` checks it
    /// independently).
    #[arg(long)]
    check_leaves: bool,
    /// Tight tree: every parent sphere contains each child sphere (G2), not only its voxels.
    #[arg(long)]
    nested: bool,
    /// At most K spheres: the levels of at most K spheres and, as the finest level, the best
    /// set of at most K spheres (tight tree: exactly K where the object has enough leaves;
    /// paper trees: the best cut of the tree); flat, urdf and obj exports take that level.
    #[arg(long, value_name = "K")]
    max_spheres: Option<usize>,
    /// Tight tree: spheres per level grow by this factor (1, B, B², …).
    #[arg(long, default_value_t = 8, value_name = "B")]
    branch: usize,
}

impl TreeArgs {
    /// Refuses, before any input is read, options the build would refuse after it.
    fn check(&self) -> Result<()> {
        let bad = |m: String| Err(anyhow::Error::new(hdma::Error::Invalid(m)));
        if self.factor < 2 {
            return bad(format!(
                "factor {}: the pyramid needs a factor of at least 2",
                self.factor
            ));
        }
        if self.branch < 2 {
            return bad(format!(
                "--branch {}: a level needs at least 2 children per sphere",
                self.branch
            ));
        }
        if self.max_spheres == Some(0) {
            return bad("--max-spheres 0: a level needs at least one sphere".into());
        }
        Ok(())
    }

    fn options(&self, dag: bool) -> BuildOptions {
        BuildOptions {
            algorithm: self.algorithm,
            factor: self.factor,
            border: self.border,
            dag,
            check_leaves: self.check_leaves,
            nested: self.nested,
            max_spheres: self.max_spheres,
            branch: self.branch,
            ..Default::default()
        }
    }
}

#[derive(Subcommand, Clone)]
enum Command {
    /// Squared Euclidean distance transform: little-endian u32 per voxel, x fastest.
    Edt {
        #[command(flatten)]
        input: Input,
        #[command(flatten)]
        output: Output,
        /// background: outside the grid is background; ignore: only in-grid background counts.
        #[arg(long, default_value = "background")]
        border: Border,
    },
    /// Reduced discrete medial axis: one ball per line `x y z r2` (2-D: `x y r2`), 0-based.
    Rdma {
        #[command(flatten)]
        input: Input,
        #[command(flatten)]
        output: Output,
        #[arg(long, default_value = "background")]
        border: Border,
    },
    /// Build a sphere-tree and write it as JSON (schema in the README).
    Build {
        #[command(flatten)]
        input: Input,
        /// Output JSON; without it only the summary is printed.
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Replace the output file if it exists.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        tree: TreeArgs,
        /// Also record the Sphere-DAG (Algorithm 1) parents of every sphere (reversible only).
        #[arg(long)]
        dag: bool,
        #[command(flatten)]
        export: ExportArgs,
    },
    /// Build the trees of many inputs with one device: resumable, shardable (see the README).
    Batch {
        /// Volume files, folders (searched recursively), manifests (one input per line) and
        /// built-in shapes written shape:NAME[:SIZE[:SEED]].
        #[arg(required = true)]
        inputs: Vec<String>,
        /// Folder for the trees (NAME.json) and the summary (JSON lines).
        #[arg(long)]
        out_dir: PathBuf,
        #[command(flatten)]
        tree: TreeArgs,
        /// Foreground = voxel value > threshold.
        #[arg(long, default_value_t = 0)]
        threshold: u64,
        /// Process only shard I of N of the sorted input list (e.g. 3/16 for a Slurm array task).
        #[arg(long)]
        shard: Option<String>,
        /// Rebuild items whose output already exists.
        #[arg(long)]
        force: bool,
        /// Inputs read ahead of the device.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        #[command(flatten)]
        extra: robot_cli::BatchArgs,
    },
    /// Spherize every link of a URDF and write the spherized URDF, cuRobo YAML, MJCF and
    /// per-link trees into a folder (see the README's "Robots").
    Robot(RobotArgs),
    /// Write the SPIR-V of every kernel (naga's output, one storage binding per buffer).
    Shaders {
        /// Folder for FILE.ENTRY.spv.
        #[arg(long)]
        spirv: PathBuf,
        /// Replace existing files.
        #[arg(long)]
        force: bool,
    },
    /// Draw one level's spheres over the object (shaded, from one to three directions) as a PNG.
    Render {
        /// The tree JSON written by `hdma build`.
        tree: PathBuf,
        #[command(flatten)]
        input: Input,
        /// Level to draw (0 = root level; default: the middle level).
        #[arg(long)]
        level: Option<usize>,
        /// Number of views side by side (1 to 3).
        #[arg(long, default_value_t = 3)]
        views: usize,
        /// Size of each view in pixels.
        #[arg(long, default_value_t = 384)]
        size: u32,
        /// Output PNG.
        #[arg(long, short)]
        out: PathBuf,
        /// Replace the output file if it exists.
        #[arg(long)]
        force: bool,
    },
    /// Plot spheres per level and error per level of one or more trees as an SVG (one curve
    /// per tree, e.g. the reversible and the extended tree of one object).
    Plot {
        /// Tree JSON files written by `hdma build`.
        #[arg(required = true)]
        trees: Vec<PathBuf>,
        /// Extra curves from a CSV file of lines `label,spheres,error_percent` (e.g. a peer
        /// tool measured by benches/toolkit.sh), drawn dashed.
        #[arg(long)]
        series: Option<PathBuf>,
        /// Title of the panels (default: the file name).
        #[arg(long)]
        title: Option<String>,
        /// Output SVG.
        #[arg(long, short)]
        out: PathBuf,
        /// Replace the output file if it exists.
        #[arg(long)]
        force: bool,
    },
    /// Check a sphere-tree against its input: coverage (G1), nesting (G2), exact leaves (G3).
    Verify {
        /// The tree JSON written by `hdma build`.
        tree: PathBuf,
        #[command(flatten)]
        input: Input,
    },
    /// Time the whole extended build and each stage on the gpu and cpu backends side by side
    /// (--backend auto, the default, benches both; gpu or cpu restricts), with device set-up,
    /// voxels per second and peak host memory; progress on stderr.
    Bench {
        /// Input volumes (.vol, .longvol, .pgm3d, .pgm).
        inputs: Vec<PathBuf>,
        /// Built-in shapes to bench as well (repeatable), e.g. --shape ball:128.
        #[arg(long = "shape")]
        shapes: Vec<String>,
        /// Measured runs per input and backend (median and min–max are reported).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Unmeasured builds before the runs.
        #[arg(long, default_value_t = 1)]
        warmup: usize,
        /// Rounds that also time each stage (instrumented build and direct stage calls);
        /// default: every run; 0: whole builds only.
        #[arg(long)]
        stage_runs: Option<usize>,
        /// Print the results as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Also measure the memory bandwidth and report the EDT floor (24 bytes per voxel).
        #[arg(long)]
        bandwidth: bool,
        /// Size of each buffer of the bandwidth test, in MiB.
        #[arg(long, default_value_t = hdma::bench::DEFAULT_BANDWIDTH_MIB)]
        bandwidth_mib: usize,
        /// Pyramid factor (≥ 2).
        #[arg(long, default_value_t = 2)]
        factor: usize,
        #[arg(long, default_value = "background")]
        border: Border,
        /// Foreground = voxel value > threshold.
        #[arg(long, default_value_t = 0)]
        threshold: u64,
        /// Run every backend in this process instead of one child process per input and
        /// backend (peak memory then covers both backends unless the per-build reset works).
        #[arg(long)]
        in_process: bool,
        /// Internal: measure one input on one backend and print its JSON.
        #[arg(long, hide = true)]
        child: bool,
    },
}

/// The Vulkan loader complains on every start when the runtime dir of a headless session is
/// missing; give it a private one.
fn quiet_vulkan_loader() {
    let ok = std::env::var_os("XDG_RUNTIME_DIR")
        .map(|d| Path::new(&d).is_dir())
        .unwrap_or(false);
    if !ok {
        let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
        let dir = std::env::temp_dir().join(format!("hdma-runtime-{user}"));
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

fn main() {
    quiet_vulkan_loader();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("hdma: error: {}", error_line(&e));
            std::process::exit(2);
        }
    }
}

/// The error and its causes on one line, each cause once: library errors already carry their
/// source's text in their own message.
fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if line.contains(&s) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&s);
    }
    line
}

/// Refuses a `WGPU_BACKEND` naming no backend wgpu knows (wgpu would silently ignore it and
/// find no adapter).
fn check_wgpu_backend() -> Result<()> {
    const KNOWN: &[&str] = &[
        "vulkan", "vk", "metal", "mtl", "dx12", "d3d12", "gl", "gles", "opengl", "webgpu", "noop",
    ];
    let Ok(v) = std::env::var("WGPU_BACKEND") else {
        return Ok(());
    };
    for name in v.split(',').map(|s| s.trim().to_ascii_lowercase()) {
        if !name.is_empty() && !KNOWN.contains(&name.as_str()) {
            bail!(
                "WGPU_BACKEND={v:?}: unknown backend {name:?} (hdma's GPU path is built for vulkan; set WGPU_BACKEND=vulkan or unset it)"
            );
        }
    }
    Ok(())
}

fn run(cli: Cli) -> Result<i32> {
    // A malformed HDMA_MEMORY_LIMIT is the user's setting, not a fault of any input.
    hdma::limits::env_budget()?;
    check_wgpu_backend()?;
    // No command: `hdma build` with its defaults (the built-in object).
    let command = match cli.command {
        Some(c) => c,
        None => Cli::parse_from(["hdma", "build"])
            .command
            .expect("`build` parses"),
    };
    if let Command::Verify { tree, input } = &command {
        return verify_cmd(tree, input);
    }
    if let Command::Plot {
        trees,
        series,
        title,
        out,
        force,
    } = &command
    {
        return plot_cmd(trees, series.as_deref(), title.as_deref(), out, *force);
    }
    if let Command::Render {
        tree,
        input,
        level,
        views,
        size,
        out,
        force,
    } = &command
    {
        return render_cmd(tree, input, *level, *views, *size, out, *force);
    }
    if let Command::Shaders { spirv, force } = &command {
        for p in hdma::spirv::write_spirv(spirv, *force)? {
            println!("{}", p.display());
        }
        return Ok(0);
    }
    if let Command::Bench { .. } = &command {
        return bench_cmd(&command, cli.common.backend);
    }
    let common = cli.common;
    match common.backend {
        BackendChoice::Cpu => run_on(&mut CpuBackend, &command, &common),
        BackendChoice::Gpu => {
            let mut gpu = hdma::gpu::GpuBackend::new().context("--backend gpu")?;
            run_on(&mut gpu, &command, &common)
        }
        BackendChoice::Auto => match hdma::gpu::GpuBackend::new() {
            Ok(mut gpu) => run_on(&mut gpu, &command, &common),
            Err(e) => {
                eprintln!("hdma: no GPU ({e}); running on the CPU");
                run_on(&mut CpuBackend, &command, &common)
            }
        },
    }
}

/// Loads the input grid (a file or a built-in shape) and a name for messages.
/// With `require_object`, an input without any voxel above the threshold is an error that
/// names the threshold and the largest value.
fn load(
    input: &Input,
    default_shape: Option<&str>,
    require_object: bool,
) -> Result<(Grid, String, Option<PathBuf>)> {
    if let Some(path) = input.input.as_ref().filter(|p| hdma::mesh::is_mesh_path(p)) {
        let v = input.mesh.voxelize(path)?;
        return Ok((v.grid, path.display().to_string(), Some(path.clone())));
    }
    if let Some(path) = &input.input {
        let opts = ReadOptions {
            raw_dims: input.raw_dims.clone(),
            raw_bytes: input.raw_bytes,
        };
        let image = read_image(path, &opts)?;
        let grid = image
            .threshold(input.threshold)
            .with_context(|| path.display().to_string())?;
        if require_object && grid.count() == 0 {
            bail!(
                "{}: empty object: no voxel value is above the threshold {} (the largest value is {}; foreground = value > --threshold)",
                path.display(),
                input.threshold,
                image.values.max()
            );
        }
        return Ok((grid, path.display().to_string(), Some(path.clone())));
    }
    let spec = match (&input.shape, default_shape) {
        (Some(s), _) => s.clone(),
        (None, Some(d)) => d.to_string(),
        (None, None) => bail!("no input: give a volume file or --shape NAME:SIZE"),
    };
    let grid = hdma::shapes::parse_shape(&spec)?;
    Ok((grid, format!("shape {spec}"), None))
}

/// Refuses, before any work, an output that is the input, that exists without `--force`, or
/// whose folder is missing.
fn check_output(out: &Path, input: &Option<PathBuf>, force: bool) -> Result<()> {
    if let Some(i) = input {
        if same_file(out, i) {
            bail!(
                "{}: the output would overwrite the input; choose another --out",
                out.display()
            );
        }
    }
    check_writable(out, force)?;
    Ok(())
}

fn run_on<B: Backend>(backend: &mut B, command: &Command, common: &Common) -> Result<i32> {
    if common.verbose {
        eprintln!("hdma: device: {}", backend.describe());
    }
    match command {
        Command::Edt {
            input,
            output,
            border,
        } => {
            check_output(&output.out, &input.input, output.force)?;
            let (grid, name, _) = load(input, None, false)?;
            let t = Instant::now();
            let field = backend.upload(&grid).context(name.clone())?;
            let dt = backend.edt(&field, *border).context(name)?;
            if common.verbose {
                eprintln!(
                    "hdma: edt of {:?} in {:.3} s",
                    grid.dims(),
                    t.elapsed().as_secs_f64()
                );
            }
            write_atomic(&output.out, output.force, |w| {
                let bytes: Vec<u8> = dt.iter().flat_map(|&v| (v as u32).to_le_bytes()).collect();
                w.write_all(&bytes)
                    .map_err(|e| hdma::Error::io(&output.out, e))
            })?;
            Ok(0)
        }
        Command::Rdma {
            input,
            output,
            border,
        } => {
            check_output(&output.out, &input.input, output.force)?;
            let (grid, name, _) = load(input, None, true)?;
            let field = backend.upload(&grid).context(name.clone())?;
            let (_, balls) = backend.medial_axis(&field, *border).context(name)?;
            let d3 = grid.dims3();
            let mut text = String::with_capacity(balls.len() * 16);
            for b in &balls {
                let c = coords(d3, b.index as usize);
                let cs: Vec<String> = c[..grid.d()].iter().map(|v| v.to_string()).collect();
                text.push_str(&format!("{} {}\n", cs.join(" "), b.r2));
            }
            write_atomic(&output.out, output.force, |w| {
                w.write_all(text.as_bytes())
                    .map_err(|e| hdma::Error::io(&output.out, e))
            })?;
            if common.verbose {
                eprintln!("hdma: {} balls", balls.len());
            }
            Ok(0)
        }
        Command::Build {
            input,
            out,
            force,
            tree: tree_args,
            dag,
            export,
        } => {
            // Outputs are checked before the input is read: no one waits for a build that
            // cannot be written.
            tree_args.check()?;
            let outputs = export.outputs(out.as_deref())?;
            for (_, o) in &outputs {
                // A killed earlier build of this output leaves its temporary: removed here
                // (only that output's own, exactly matched, of a process that is gone).
                if let (Some(dir), Some(name)) = (o.parent(), o.file_name()) {
                    let dir = if dir.as_os_str().is_empty() {
                        Path::new(".")
                    } else {
                        dir
                    };
                    let ours = [name.to_string_lossy().into_owned()].into();
                    hdma::io::atomic::clean_stale_temps(dir, &ours, hdma::io::atomic::TEMP_GRACE);
                }
                check_output(o, &input.input, *force)?;
            }
            let is_mesh = input
                .input
                .as_ref()
                .is_some_and(|p| hdma::mesh::is_mesh_path(p));
            robot_cli::check_units(&outputs, is_mesh, input.mesh.voxel_size)?;
            // A volume's world map before the read (a mesh's voxel size is checked when it
            // is voxelized).
            if !is_mesh {
                export.world(None, input.mesh.voxel_size)?;
            }
            let (grid, name, _, mesh_world, surface) = load_build(input)?;
            export
                .world(mesh_world, input.mesh.voxel_size)?
                .check_span(grid.dims())?;
            let opts = tree_args.options(*dag);
            // Per-level progress with -v, or on a terminal for inputs big enough to wait for.
            let verbose = common.verbose
                || (grid.len() >= 1 << 24 && std::io::IsTerminal::is_terminal(&std::io::stderr()));
            let mut progress = |s: &str| {
                if verbose {
                    eprintln!("hdma: {s}");
                }
            };
            let (mut tree, stats) =
                build(backend, &grid, &opts, &mut progress).context(name.clone())?;
            if let Some(s) = &surface {
                hdma::mesh::bound::bound_tree(&mut tree, s).context(name.clone())?;
                hdma::tree::recount(&mut tree, &grid);
            }
            let world = export.world(mesh_world, input.mesh.voxel_size)?;
            // All or nothing: every format is written to its temporary file first; only when
            // all of them are complete are they put in place (a device or FIFO output is
            // written through at once). One failure leaves no output of this build.
            let sph = prepare_sph(&tree, &outputs, export, &world);
            let mut failed = Vec::new();
            let mut staged = Vec::new();
            for (format, o) in &outputs {
                let r = match (&sph, *format) {
                    (Err(e), hdma::export::Format::Sph) => {
                        Err(anyhow::anyhow!("{}", error_line(e)))
                    }
                    (sph, _) => write_output(
                        &tree,
                        *format,
                        o,
                        *force,
                        export,
                        &world,
                        sph.as_ref().ok().and_then(|t| t.as_ref()),
                    ),
                };
                match r {
                    Ok(s) => staged.push((o, s)),
                    Err(e) => failed.push(e),
                }
            }
            let mut wrote = Vec::new();
            if failed.is_empty() {
                for (o, s) in staged {
                    match s.map(|s| s.commit()).transpose() {
                        Ok(_) => wrote.push(o),
                        Err(e) => failed.push(e.into()),
                    }
                }
            } else if outputs.len() > 1 {
                let names: Vec<String> = staged
                    .iter()
                    .filter(|(_, s)| s.is_some())
                    .map(|(o, _)| o.display().to_string())
                    .collect();
                drop(staged);
                if !names.is_empty() {
                    eprintln!(
                        "hdma: not written (all formats or none): {}",
                        names.join(", ")
                    );
                }
            }
            print_summary(&name, &grid, &tree, &stats, &backend.describe(), None);
            for o in wrote {
                println!("wrote {}", o.display());
            }
            for e in &failed {
                eprintln!("hdma: error: {}", error_line(e));
            }
            Ok(if failed.is_empty() { 0 } else { 2 })
        }
        Command::Batch {
            inputs,
            out_dir,
            tree: tree_args,
            threshold,
            shard,
            force,
            jobs,
            extra,
        } => {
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
            let mut on_event = |e: hdma::batch::Event| match e {
                hdma::batch::Event::Start { total: t, todo: n } => {
                    total = t;
                    todo = n;
                    eprintln!(
                        "hdma batch: {t} items, {n} to build, {} already done",
                        t - n
                    );
                }
                hdma::batch::Event::Rebuild { item, why } => {
                    eprintln!("hdma batch: rebuilding {}: {why}", item.label());
                }
                hdma::batch::Event::Done(rep) => {
                    if rep.status == "skipped" {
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
            let failed: Vec<_> = reports.iter().filter(|r| r.status == "failed").collect();
            let built = reports.iter().filter(|r| r.status == "built").count();
            println!(
                "{} items: {built} built, {} skipped, {} failed in {:.2} s (of {total}); summary in {}",
                reports.len(),
                reports.iter().filter(|r| r.status == "skipped").count(),
                failed.len(),
                start.elapsed().as_secs_f64(),
                out_dir.join(&opts.summary).display()
            );
            for f in &failed {
                println!("failed: {}: {}", f.input, f.error.as_deref().unwrap_or(""));
            }
            Ok(if failed.is_empty() { 0 } else { 1 })
        }
        Command::Robot(args) => robot_cmd(backend, args, common),
        Command::Verify { .. }
        | Command::Bench { .. }
        | Command::Shaders { .. }
        | Command::Plot { .. }
        | Command::Render { .. } => {
            unreachable!("handled before the backend is chosen")
        }
    }
}

fn print_summary(
    name: &str,
    grid: &Grid,
    tree: &SphereTree,
    stats: &BuildStats,
    device: &str,
    out: Option<&Path>,
) {
    let tight = tree.algorithm == hdma::tree::Algorithm::Tight;
    println!(
        "{name}: {:?} grid, {} object voxels, {:?} tree{}{}, on {device}",
        grid.dims(),
        tree.object_voxels,
        tree.algorithm,
        if tight {
            String::new()
        } else {
            format!(", factor {}", tree.factor)
        },
        if tree.nested { ", nested" } else { "" },
    );
    if tight {
        println!("{:>5} {:>9} {:>9}", "level", "spheres", "error %");
    } else {
        println!(
            "{:>5} {:>6} {:>16} {:>9} {:>9}",
            "level", "scale", "grid", "spheres", "error %"
        );
    }
    for (i, l) in tree.levels.iter().enumerate() {
        if tight {
            println!("{:>5} {:>9} {:>9.3}", i, l.spheres.len(), l.error_percent);
            continue;
        }
        println!(
            "{:>5} {:>6} {:>16} {:>9} {:>9.3}",
            i,
            l.scale,
            format!("{:?}", l.dims),
            l.spheres.len(),
            l.error_percent
        );
    }
    println!(
        "time {:.3} s (medial axis {:.3}, OR {:.3}, linking {:.3}, extension {:.3}, fitting {:.3}, errors {:.3})",
        stats.total.as_secs_f64(),
        stats.medial_axis.as_secs_f64(),
        stats.or_reduce.as_secs_f64(),
        stats.linking.as_secs_f64(),
        stats.extension.as_secs_f64(),
        stats.fitting.as_secs_f64(),
        stats.error.as_secs_f64()
    );
    if let Some(out) = out {
        println!("wrote {}", out.display());
    }
}

fn verify_cmd(tree_path: &Path, input: &Input) -> Result<i32> {
    let tree = hdma::verify::read_tree(tree_path)?;
    let (grid, name, _) = load(input, None, false)?;
    // A bounded mesh's leaves grow past their r2 to hold the surface (by under a voxel).
    let mesh = input
        .input
        .as_ref()
        .is_some_and(|p| hdma::mesh::is_mesh_path(p));
    let opts = hdma::verify::VerifyOptions {
        leaf_growth: if mesh && !input.mesh.centre_only {
            hdma::verify::MESH_LEAF_GROWTH
        } else {
            0.0
        },
    };
    let rep = hdma::verify::verify_with(&tree, &grid, &opts);
    println!("{} against {name}:", tree_path.display());
    println!(
        "{:>5} {:>9} {:>10} {:>9} {:>9} {:>11} {:>13}",
        "level", "spheres", "uncovered", "error %", "claimed %", "not nested", "worst slack"
    );
    for (i, l) in rep.levels.iter().enumerate() {
        println!(
            "{:>5} {:>9} {:>10} {:>9.3} {:>9.3} {:>11} {:>13.3e}",
            i,
            l.spheres,
            l.uncovered,
            l.error_percent,
            l.claimed_error_percent,
            l.not_nested,
            if l.worst_nesting.is_finite() {
                l.worst_nesting
            } else {
                0.0
            }
        );
    }
    for p in &rep.problems {
        println!("problem: {p}");
    }
    let yn = |b: bool| if b { "holds" } else { "FAILS" };
    println!("G1 coverage: {}", yn(rep.g1));
    match rep.g2 {
        Some(b) => println!("G2 nesting: {}", yn(b)),
        None => println!("G2 nesting: not required ({:?} tree)", tree.algorithm),
    }
    if rep.g2p_required {
        println!(
            "G2p path coverage: {}{}",
            yn(rep.path_uncovered == 0),
            if rep.path_uncovered > 0 {
                format!(" ({} object voxels without a chain)", rep.path_uncovered)
            } else {
                String::new()
            }
        );
    } else {
        println!("G2p path coverage: not required (Reversible tree)");
    }
    if !rep.g2p_required && rep.path_uncovered > 0 {
        println!(
            "  (the reversible tree leaves {} object voxels without such a chain)",
            rep.path_uncovered
        );
    }
    match rep.leaves_exact {
        Some(b) => println!("G3 exact leaves: {}", yn(b)),
        None => println!("G3 exact leaves: not required (a --max-spheres cut)"),
    }
    let mut ok = rep.ok();
    if let Some(path) = input.input.as_ref().filter(|p| hdma::mesh::is_mesh_path(p)) {
        ok &= robot_cli::verify_mesh_cmd(tree_path, &tree, path, input.mesh.centre_only)?;
    }
    Ok(if ok { 0 } else { 1 })
}

fn bench_cmd(command: &Command, choice: BackendChoice) -> Result<i32> {
    use hdma::bench::{self, Config, InputSpec, Mode, Which};
    let Command::Bench {
        inputs,
        shapes,
        runs,
        warmup,
        stage_runs,
        json,
        bandwidth,
        bandwidth_mib,
        factor,
        border,
        threshold,
        in_process,
        child,
    } = command
    else {
        bail!("internal: not the bench command");
    };
    let cfg = Config {
        runs: *runs,
        warmup: *warmup,
        stage_runs: *stage_runs,
        factor: *factor,
        border: *border,
        threshold: *threshold,
    };
    let mut specs: Vec<InputSpec> = inputs.iter().cloned().map(InputSpec::File).collect();
    specs.extend(shapes.iter().cloned().map(InputSpec::Shape));
    if specs.is_empty() && !bandwidth {
        specs.push(InputSpec::Shape(DEFAULT_SHAPE.to_string()));
    }
    let mut progress = |s: &str| eprintln!("hdma bench: {s}");
    if *child {
        let which = match choice {
            BackendChoice::Gpu => Which::Gpu,
            BackendChoice::Cpu => Which::Cpu,
            BackendChoice::Auto => bail!("bench --child needs --backend gpu or cpu"),
        };
        let [spec] = specs.as_slice() else {
            bail!("bench --child takes exactly one input");
        };
        let out = bench::bench_one(spec, which, &cfg, &mut progress).context(spec.name())?;
        println!("{}", serde_json::to_string(&out)?);
        return Ok(0);
    }
    let backends = match choice {
        BackendChoice::Auto => vec![Which::Gpu, Which::Cpu],
        BackendChoice::Gpu => vec![Which::Gpu],
        BackendChoice::Cpu => vec![Which::Cpu],
    };
    let mode = if *in_process {
        Mode::InProcess
    } else {
        Mode::Children(std::env::current_exe().context("locating the hdma executable")?)
    };
    let report = bench::bench(
        &specs,
        &backends,
        &cfg,
        &mode,
        bandwidth.then_some(*bandwidth_mib),
        &mut progress,
    )?;
    if *json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", bench::render(&report));
    }
    // Exit 1 when an input could not be measured on any backend.
    Ok(if report.inputs.iter().any(|i| i.results.is_empty()) {
        1
    } else {
        0
    })
}

/// Export options of `hdma build` (formats, level choice, world units).
#[derive(Args, Clone, Default)]
struct ExportArgs {
    /// Output format, repeatable: json (the whole tree), sph (spheretree toolkit), flat
    /// (one level as [{"origin":[x,y,z],"radius":r}]), urdf (one level as collision spheres),
    /// obj (one level as UV-sphere meshes). --out is the base path: json writes it as given,
    /// the others swap their ending in (tree.sph, tree.flat.json, tree.urdf, tree.obj).
    #[arg(long = "format", value_name = "FORMAT")]
    formats: Vec<hdma::export::Format>,
    /// For sph: the branching factor B (default 8, the spheretree toolkit's; with
    /// --sph-regroup: the largest child count, lowered until the file has at most 10M lines).
    #[arg(long, value_name = "B")]
    sph_branch: Option<usize>,
    /// For sph: the file's levels (default 3, the toolkit's depth; with --sph-regroup: keep
    /// only the coarsest N levels of the tree).
    #[arg(long, value_name = "N")]
    sph_levels: Option<usize>,
    /// For sph: write the tree's own levels regrouped to branch B (intermediate levels
    /// where nodes have more children) instead of a complete B-ary tree of N levels.
    #[arg(long)]
    sph_regroup: bool,
    /// For obj: subdivisions of the icosahedron drawn for each sphere (0: 20 faces, 1: 80,
    /// 2: 320, 3: 1280); each polyhedron contains its sphere.
    #[arg(long, value_name = "D", default_value_t = hdma::export::obj::DEFAULT_DETAIL)]
    obj_detail: usize,
    /// For urdf: the robot's name (default: the output's file name).
    #[arg(long, value_name = "NAME")]
    robot_name: Option<String>,
    /// For urdf: the link's name (default: the robot's name).
    #[arg(long, value_name = "NAME")]
    link_name: Option<String>,
    /// Exports: world position of voxel (0,0,0), world = origin + voxel_size · voxel; for a
    /// mesh, a shift added to the mesh's own coordinates.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "X,Y,Z"
    )]
    origin: Option<Vec<f64>>,
}

impl ExportArgs {
    /// The (format, path) pairs to write; json alone by default; nothing without --out.
    fn outputs(&self, out: Option<&Path>) -> Result<Vec<(hdma::export::Format, PathBuf)>> {
        let mut formats = self.formats.clone();
        formats.sort();
        formats.dedup();
        let Some(out) = out else {
            if !formats.is_empty() {
                bail!("--format needs --out (the base path of the outputs)");
            }
            return Ok(Vec::new());
        };
        if formats.is_empty() {
            formats.push(hdma::export::Format::Json);
        }
        Ok(formats.into_iter().map(|f| (f, f.path_for(out))).collect())
    }

    /// The voxel-to-world map: the options over `default` (a mesh's own placement).
    fn world(
        &self,
        default: Option<hdma::export::World>,
        voxel_size: Option<f64>,
    ) -> Result<hdma::export::World> {
        let mut w = default.unwrap_or_default();
        if let Some(o) = &self.origin {
            let [x, y, z] = o.as_slice() else {
                bail!("--origin: expected X,Y,Z");
            };
            // A volume's voxel (0,0,0) goes to X,Y,Z; a mesh keeps its own coordinates,
            // shifted by X,Y,Z.
            w.origin = match default {
                Some(d) => [d.origin[0] + x, d.origin[1] + y, d.origin[2] + z],
                None => [*x, *y, *z],
            };
        }
        if let (None, Some(s)) = (default, voxel_size) {
            w.voxel_size = s;
        }
        w.check()?;
        Ok(w)
    }
}

/// The `.sph` regrouping when one of `outputs` is sph, done before anything is written.
fn prepare_sph(
    tree: &SphereTree,
    outputs: &[(hdma::export::Format, PathBuf)],
    export: &ExportArgs,
    world: &hdma::export::World,
) -> Result<Option<hdma::export::sph::SphTree>> {
    use hdma::export::{sph, Format};
    let Some((_, path)) = outputs.iter().find(|(f, _)| *f == Format::Sph) else {
        return Ok(None);
    };
    let t = if export.sph_regroup {
        let opts = sph::SphOptions {
            branch: export.sph_branch,
            levels: export.sph_levels,
        };
        sph::to_sph(tree, world, &opts)
    } else {
        sph::to_sph_fixed(
            tree,
            world,
            export.sph_branch.unwrap_or(sph::DEFAULT_BRANCH),
            export.sph_levels.unwrap_or(sph::DEFAULT_LEVELS),
        )
    }
    .context(path.display().to_string())?;
    Ok(Some(t))
}

/// Writes `tree` as `format` to `path` (atomically); `sph` is the prepared `.sph` tree.
fn write_output(
    tree: &SphereTree,
    format: hdma::export::Format,
    path: &Path,
    force: bool,
    export: &ExportArgs,
    world: &hdma::export::World,
    sph: Option<&hdma::export::sph::SphTree>,
) -> Result<Option<hdma::io::Staged>> {
    use hdma::export::{self, Format};
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "object".into());
    let name = name.strip_suffix(".flat").unwrap_or(&name).to_string();
    match format {
        Format::Json => {
            let placed = (*world != export::World::default()).then_some(world);
            Ok(stage_output(path, force, |w| {
                export::write_tree_json(w, path, tree, placed)
            })?)
        }
        Format::Sph => {
            let Some(t) = sph else {
                bail!("internal: the .sph tree was not prepared");
            };
            Ok(stage_output(path, force, |w| {
                export::sph::write_sph(w, path, t)
            })?)
        }
        Format::Flat | Format::Urdf | Format::Obj => {
            // The finest level: the leaves, or with --max-spheres K the best set of at most K.
            let level = export::choose_level(tree, tree.max_spheres)?;
            let spheres = export::level_spheres(tree, level, world)?;
            Ok(stage_output(path, force, |w| match format {
                Format::Flat => export::flat::write_flat(w, path, &spheres),
                Format::Urdf => {
                    let robot = export.robot_name.as_deref().unwrap_or(&name);
                    let link = export.link_name.as_deref().unwrap_or(robot);
                    export::urdf::write_urdf_named(w, path, robot, link, &spheres)
                }
                _ => export::obj::write_obj_detail(w, path, &spheres, export.obj_detail),
            })?)
        }
    }
}

/// Mesh inputs: voxelization options (also the world voxel size of the exports).
#[derive(Args, Clone)]
struct MeshArgs {
    /// Meshes: voxels along the longest side of the bounding box.
    #[arg(long, default_value_t = 64, value_name = "N")]
    resolution: usize,
    /// World length of one voxel: for meshes the voxelization step (overrides --resolution),
    /// for volumes the scale of the exports (world = origin + voxel_size · voxel).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    voxel_size: Option<f64>,
    /// Meshes: also take every voxel whose cube touches a triangle (implied unless
    /// --centre-only).
    #[arg(long)]
    conservative: bool,
    /// Meshes: cover only the voxel centres inside the mesh (the old default) instead of
    /// bounding every point of every triangle.
    #[arg(long)]
    centre_only: bool,
}

impl Default for MeshArgs {
    fn default() -> Self {
        MeshArgs {
            resolution: 64,
            voxel_size: None,
            conservative: false,
            centre_only: false,
        }
    }
}

impl MeshArgs {
    /// Reads and voxelizes the mesh `path`, warning on stderr when it is not watertight.
    fn voxelize(&self, path: &Path) -> Result<hdma::mesh::Voxelized> {
        let opts = hdma::mesh::VoxelizeOptions {
            resolution: self.resolution,
            voxel_size: self.voxel_size,
            conservative: self.conservative,
        };
        let mut warn = |m: &str| eprintln!("hdma: warning: {}: {m}", path.display());
        if !self.centre_only {
            return Ok(hdma::mesh::bound::load_mesh_bounded(path, &opts, &mut warn)?.0);
        }
        Ok(hdma::mesh::load_mesh(path, &opts, &mut warn)?)
    }

    /// [`Self::voxelize`] with the surface pieces that bound the tree (none with --centre-only).
    fn voxelize_with_surface(
        &self,
        path: &Path,
    ) -> Result<(hdma::mesh::Voxelized, Option<hdma::mesh::bound::Surface>)> {
        if self.centre_only {
            return Ok((self.voxelize(path)?, None));
        }
        let opts = hdma::mesh::VoxelizeOptions {
            resolution: self.resolution,
            voxel_size: self.voxel_size,
            conservative: true,
        };
        let mut warn = |m: &str| eprintln!("hdma: warning: {}: {m}", path.display());
        let (v, s) = hdma::mesh::bound::load_mesh_bounded(path, &opts, &mut warn)?;
        Ok((v, Some(s)))
    }
}

/// [`load`] for `build`, with the placement of a mesh input (exports in mesh units).
#[allow(clippy::type_complexity)]
fn load_build(
    input: &Input,
) -> Result<(
    Grid,
    String,
    Option<PathBuf>,
    Option<hdma::export::World>,
    Option<hdma::mesh::bound::Surface>,
)> {
    if let Some(path) = input.input.as_ref().filter(|p| hdma::mesh::is_mesh_path(p)) {
        let (v, surface) = input.mesh.voxelize_with_surface(path)?;
        return Ok((
            v.grid,
            path.display().to_string(),
            Some(path.clone()),
            Some(v.world),
            surface,
        ));
    }
    let (grid, name, path) = load(input, Some(DEFAULT_SHAPE), true)?;
    Ok((grid, name, path, None, None))
}

fn plot_cmd(
    tree_paths: &[PathBuf],
    series: Option<&Path>,
    title: Option<&str>,
    out: &Path,
    force: bool,
) -> Result<i32> {
    check_writable(out, force)?;
    let mut trees = Vec::new();
    for p in tree_paths {
        if same_file(out, p) {
            bail!(
                "{}: the output would overwrite the input; choose another --out",
                out.display()
            );
        }
        let t = hdma::verify::read_tree(p)?;
        let label = format!(
            "{} ({:?})",
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            t.algorithm
        )
        .to_lowercase();
        trees.push((t, label));
    }
    let title = match (title, tree_paths) {
        (Some(t), _) => t.to_string(),
        (None, [one]) => one
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        (None, _) => format!("{} trees", tree_paths.len()),
    };
    let mut curves: Vec<hdma::export::plot::Series> = trees
        .iter()
        .map(|(t, l)| hdma::export::plot::tree_series(t, l))
        .collect();
    if let Some(p) = series {
        let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
        let more = hdma::export::plot::parse_series_csv(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        curves.extend(more);
    }
    let svg = hdma::export::plot::plot_series(&curves, &title);
    write_atomic(out, force, |w| {
        w.write_all(svg.as_bytes())
            .map_err(|e| hdma::Error::io(out, e))
    })?;
    println!("wrote {}", out.display());
    Ok(0)
}

fn render_cmd(
    tree_path: &Path,
    input: &Input,
    level: Option<usize>,
    views: usize,
    size: u32,
    out: &Path,
    force: bool,
) -> Result<i32> {
    if !(1..=3).contains(&views) {
        bail!("--views {views}: expected 1, 2 or 3");
    }
    if !(16..=4096).contains(&size) {
        bail!("--size {size}: expected 16 to 4096 pixels");
    }
    check_output(out, &input.input, force)?;
    if same_file(out, tree_path) {
        bail!(
            "{}: the output would overwrite the tree; choose another --out",
            out.display()
        );
    }
    let tree = hdma::verify::read_tree(tree_path)?;
    let (grid, _, _) = load(input, None, false)?;
    let level = level.unwrap_or(tree.levels.len() / 2);
    let ctx = hdma::gpu::GpuContext::new().context("render needs a Vulkan adapter")?;
    let dirs = [[-1.0, -0.8, -0.6], [0.0, -1.0, -0.25], [-1.0, 0.0, -0.25]];
    let mut imgs = Vec::new();
    for dir in dirs.iter().take(views) {
        let opts = hdma::render::RenderOptions {
            level,
            width: size,
            height: size,
            view_dir: *dir,
            ..Default::default()
        };
        imgs.push(
            hdma::render::render_level(&ctx, &tree, &grid, &opts)
                .with_context(|| tree_path.display().to_string())?,
        );
    }
    // Side by side.
    let w = size * views as u32;
    let mut rgba = vec![0u8; (w * size * 4) as usize];
    for (v, img) in imgs.iter().enumerate() {
        for y in 0..size as usize {
            let src = &img.rgba[y * size as usize * 4..(y + 1) * size as usize * 4];
            let dst = (y * w as usize + v * size as usize) * 4;
            rgba[dst..dst + src.len()].copy_from_slice(src);
        }
    }
    let img = hdma::render::Image {
        width: w,
        height: size,
        rgba,
    };
    let bytes = hdma::render::encode_png(&img)?;
    write_atomic(out, force, |wr| {
        wr.write_all(&bytes).map_err(|e| hdma::Error::io(out, e))
    })?;
    let l = &tree.levels[level];
    println!(
        "wrote {}: level {level} of {} ({} spheres, error {:.2} %), {views} view(s)",
        out.display(),
        tree.levels.len(),
        l.spheres.len(),
        l.error_percent
    );
    Ok(0)
}

mod robot_cli;
use robot_cli::{robot_cmd, RobotArgs};
