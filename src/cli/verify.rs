//! `hdma verify`: a sphere-tree checked against its input (G1, G2, G2p, G3 and, for a mesh,
//! the bound of its surface).
use super::input::{load, Input};
use anyhow::Result;
use clap::Args;
use std::path::{Path, PathBuf};

/// `hdma verify TREE INPUT`.
#[derive(Args, Clone)]
pub struct VerifyArgs {
    /// The tree JSON written by `hdma build`.
    pub tree: PathBuf,
    #[command(flatten)]
    pub input: Input,
}

/// Runs `hdma verify`.
pub fn run(args: &VerifyArgs) -> Result<i32> {
    let (tree_path, input) = (&args.tree, &args.input);
    let tree = hdma::verify::read_tree(tree_path)?;
    let (grid, name, _) = load(input, None, false)?;
    // A bounded mesh's leaves grow past their r2 to hold the surface (by under a voxel).
    let mesh = input.mesh_path().is_some();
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
    if tree.algorithm == hdma::tree::Algorithm::Tight {
        // Informational: not a guarantee of the file (a mesh bound may grow radii).
        if rep.loose_levels.is_empty() {
            println!(
                "levels tighten: yes (each fitted level holds less excess than every coarser one)"
            );
        } else {
            println!(
                "levels tighten: no (levels {:?} hold no less excess than a coarser level; informational)",
                rep.loose_levels
            );
        }
    }
    let mut ok = rep.ok();
    if let Some(path) = input.mesh_path() {
        ok &= verify_mesh(tree_path, &tree, path, input.mesh.centre_only)?;
    }
    Ok(if ok { 0 } else { 1 })
}

/// The mesh check of `hdma verify TREE MESH`; prints per level and returns whether it holds
/// (always true with `centre_only`, where bounding is not promised).
fn verify_mesh(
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
