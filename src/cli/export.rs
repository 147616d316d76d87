//! The export options of `hdma build` and the writing of its outputs (all formats or none).
use super::error_line;
use anyhow::{bail, Context, Result};
use clap::Args;
use hdma::io::stage_output;
use hdma::tree::SphereTree;
use std::path::{Path, PathBuf};

/// Export options of `hdma build` (formats, level choice, world units).
#[derive(Args, Clone, Default)]
pub struct ExportArgs {
    /// Output format, repeatable: json (the whole tree), sph (spheretree toolkit), flat
    /// (one level as [{"origin":[x,y,z],"radius":r}]), urdf (one level as collision spheres),
    /// obj (one level as UV-sphere meshes). --out is the base path: json writes it as given,
    /// the others swap their ending in (tree.sph, tree.flat.json, tree.urdf, tree.obj).
    #[arg(long = "format", value_name = "FORMAT")]
    pub formats: Vec<hdma::export::Format>,
    /// For sph: the branching factor B (default 8, the spheretree toolkit's; with
    /// --sph-regroup: the largest child count, lowered until the file has at most 10M lines).
    #[arg(long, value_name = "B")]
    pub sph_branch: Option<usize>,
    /// For sph: the file's levels (default 3, the toolkit's depth; with --sph-regroup: keep
    /// only the coarsest N levels of the tree).
    #[arg(long, value_name = "N")]
    pub sph_levels: Option<usize>,
    /// For sph: write the tree's own levels regrouped to branch B (intermediate levels
    /// where nodes have more children) instead of a complete B-ary tree of N levels.
    #[arg(long)]
    pub sph_regroup: bool,
    /// For obj: subdivisions of the icosahedron drawn for each sphere (0: 20 faces, 1: 80,
    /// 2: 320, 3: 1280); each polyhedron contains its sphere.
    #[arg(long, value_name = "D", default_value_t = hdma::export::obj::DEFAULT_DETAIL)]
    pub obj_detail: usize,
    /// For urdf: the robot's name (default: the output's file name).
    #[arg(long, value_name = "NAME")]
    pub robot_name: Option<String>,
    /// For urdf: the link's name (default: the robot's name).
    #[arg(long, value_name = "NAME")]
    pub link_name: Option<String>,
    /// Exports: world position of voxel (0,0,0), world = origin + voxel_size · voxel; for a
    /// mesh, a shift added to the mesh's own coordinates.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "X,Y,Z"
    )]
    pub origin: Option<Vec<f64>>,
}

impl ExportArgs {
    /// The (format, path) pairs to write; json alone by default; nothing without --out.
    pub fn outputs(&self, out: Option<&Path>) -> Result<Vec<(hdma::export::Format, PathBuf)>> {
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
    pub fn world(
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
pub fn prepare_sph(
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
pub fn write_output(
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

/// Writes `tree` to every output: each format to its temporary file first, and only when all
/// of them are complete are they put in place (a device or FIFO output is written through at
/// once), so one failure leaves no output of this build. Returns the outputs written and the
/// errors.
pub fn write_outputs<'a>(
    tree: &SphereTree,
    outputs: &'a [(hdma::export::Format, PathBuf)],
    force: bool,
    export: &ExportArgs,
    world: &hdma::export::World,
) -> (Vec<&'a PathBuf>, Vec<anyhow::Error>) {
    let sph = prepare_sph(tree, outputs, export, world);
    let mut failed = Vec::new();
    let mut staged = Vec::new();
    for (format, o) in outputs {
        let r = match (&sph, *format) {
            (Err(e), hdma::export::Format::Sph) => Err(anyhow::anyhow!("{}", error_line(e))),
            (sph, _) => write_output(
                tree,
                *format,
                o,
                force,
                export,
                world,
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
    (wrote, failed)
}
