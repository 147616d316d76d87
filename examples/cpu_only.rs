//! hdma without any GPU: the CPU twin of every stage (bit for bit the GPU's results), from a
//! file or a built-in shape to a verified tree and its exports. Works with
//! `default-features = false` and no Vulkan driver:
//!
//! ```sh
//! cargo run --release --example cpu_only -- [FILE | torus:64] [OUT.json]
//! ```
use hdma::backend::CpuBackend;
use hdma::tree::{build_with, BuildOptions, Phase};

fn main() -> hdma::Result<()> {
    let input = std::env::args().nth(1).unwrap_or_else(|| "torus:64".into());
    let grid = if std::path::Path::new(&input).exists() {
        hdma::io::read_grid(std::path::Path::new(&input), &Default::default(), 0)?
    } else {
        hdma::shapes::parse_shape(&input)?
    };
    let opts = BuildOptions {
        max_spheres: Some(64),
        ..Default::default()
    };
    let (tree, stats) = build_with(
        &mut CpuBackend,
        &grid,
        &opts,
        &mut |p| {
            if p.phase != Phase::Note {
                eprintln!("[{:3.0}%] {}", 100.0 * p.fraction, p.message)
            }
        },
        None,
    )?;
    let report = hdma::verify::verify(&tree, &grid);
    for (k, l) in tree.levels.iter().enumerate() {
        println!(
            "level {k}: {:4} spheres, excess {:7.2} % of the object",
            l.spheres.len(),
            l.error_percent
        );
    }
    println!(
        "built in {:.3} s; verify: {}",
        stats.total.as_secs_f64(),
        if report.ok() { "ok" } else { "FAILED" }
    );
    if let Some(out) = std::env::args().nth(2) {
        std::fs::write(&out, serde_json::to_vec(&tree).expect("json"))
            .map_err(|e| hdma::Error::io(&out, e))?;
    }
    Ok(())
}
