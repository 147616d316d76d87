//! The `hdma` command line: distance transforms, medial axes and sphere-trees of voxel objects.
//! This file only parses and dispatches; each command is a module of [`cli`].
use anyhow::Result;
use clap::{Parser, Subcommand};
use cli::backend::{self, Opened};
use cli::Common;
use hdma::backend::Backend;

mod cli;

#[derive(Parser)]
#[command(name = "hdma", version, about = "Sphere-trees of voxel objects from a Hierarchical Discrete Medial Axis, on the GPU", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    common: Common,
}

#[derive(Subcommand, Clone)]
enum Command {
    /// Squared Euclidean distance transform: little-endian u32 per voxel, x fastest.
    Edt(cli::edt::EdtArgs),
    /// Reduced discrete medial axis: one ball per line `x y z r2` (2-D: `x y r2`), 0-based.
    Rdma(cli::rdma::RdmaArgs),
    /// Build a sphere-tree and write it as JSON (schema in the README).
    Build(cli::build::BuildArgs),
    /// Build the trees of many inputs with one device: resumable, shardable (see the README).
    Batch(cli::batch::BatchArgs),
    /// Spherize every link of a URDF and write the spherized URDF, cuRobo YAML, MJCF and
    /// per-link trees into a folder (see the README's "Robots").
    Robot(cli::robot::RobotArgs),
    /// Write the SPIR-V of every kernel (naga's output, one storage binding per buffer).
    Shaders(cli::shaders::ShadersArgs),
    /// Draw one level's spheres over the object (shaded, from one to three directions) as a PNG.
    Render(cli::render::RenderArgs),
    /// Plot spheres per level and error per level of one or more trees as an SVG (one curve
    /// per tree, e.g. the reversible and the extended tree of one object).
    Plot(cli::plot::PlotArgs),
    /// Check a sphere-tree against its input: coverage (G1), nesting (G2), exact leaves (G3).
    Verify(cli::verify::VerifyArgs),
    /// Time the whole extended build and each stage on the gpu and cpu backends side by side
    /// (--backend auto, the default, benches both; gpu or cpu restricts), with device set-up,
    /// voxels per second and peak host memory; progress on stderr.
    Bench(cli::bench::BenchArgs),
}

fn main() {
    // Rust starts with SIGPIPE ignored, so a print into a closed pipe (`hdma build … -v 2>&1 |
    // head -1`) would panic; with the default the process ends quietly, as other Unix tools do
    // (outputs are written to a temporary file and renamed, so none is left half-written).
    #[cfg(unix)]
    // SAFETY: before any thread starts; SIG_DFL is a valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    backend::quiet_vulkan_loader();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("hdma: error: {}", cli::error_line(&e));
            std::process::exit(2);
        }
    }
}

fn run(cli: Cli) -> Result<i32> {
    // A malformed HDMA_MEMORY_LIMIT is the user's setting, not a fault of any input.
    hdma::limits::env_budget()?;
    backend::check_wgpu_backend()?;
    // No command: `hdma build` with its defaults (the built-in object).
    let command = match cli.command {
        Some(c) => c,
        None => Cli::parse_from(["hdma", "build"])
            .command
            .expect("`build` parses"),
    };
    let common = cli.common;
    // The commands that choose no backend.
    match &command {
        Command::Verify(a) => return cli::verify::run(a),
        Command::Plot(a) => return cli::plot::run(a),
        Command::Render(a) => return cli::render::run(a),
        Command::Shaders(a) => return cli::shaders::run(a),
        Command::Bench(a) => return cli::bench::run(a, common.backend),
        _ => {}
    }
    match backend::open(common.backend, common.verbose)? {
        Opened::Gpu(mut gpu) => run_on(gpu.as_mut(), &command, &common),
        Opened::Cpu(mut cpu) => run_on(&mut cpu, &command, &common),
    }
}

fn run_on<B: Backend>(backend: &mut B, command: &Command, common: &Common) -> Result<i32> {
    if common.verbose {
        eprintln!("hdma: device: {}", backend.describe());
    }
    match command {
        Command::Edt(a) => cli::edt::run(backend, a, common),
        Command::Rdma(a) => cli::rdma::run(backend, a, common),
        Command::Build(a) => cli::build::run(backend, a, common),
        Command::Batch(a) => cli::batch::run(backend, a),
        Command::Robot(a) => cli::robot::run(backend, a, common),
        Command::Verify(_)
        | Command::Bench(_)
        | Command::Shaders(_)
        | Command::Plot(_)
        | Command::Render(_) => unreachable!("handled before the backend is chosen"),
    }
}
