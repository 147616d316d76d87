//! Input loading (volume files, meshes, built-in shapes) and the output checks every command
//! makes before any work.
use super::DEFAULT_SHAPE;
use anyhow::{bail, Context, Result};
use clap::Args;
use hdma::io::{check_writable, read_image, same_file, ReadOptions};
use hdma::volume::Grid;
use std::path::{Path, PathBuf};

#[derive(Args, Clone)]
pub struct Input {
    /// Input volume (.vol, .longvol, .pgm3d, .pgm, .raw) or mesh (.obj, .stl, .off, .ply,
    /// voxelized solid).
    pub input: Option<PathBuf>,
    /// A built-in shape instead of a file: NAME[:SIZE[:SEED]] with NAME one of ball,
    /// ellipsoid, torus, box, balls, disk, ring (e.g. ball:64, torus:96x96x48).
    #[arg(long, conflicts_with = "input")]
    pub shape: Option<String>,
    /// Foreground = voxel value > threshold.
    #[arg(long, default_value_t = 0)]
    pub threshold: u64,
    /// Extents of a .raw input, e.g. 64,64,32.
    #[arg(long, value_delimiter = ',')]
    pub raw_dims: Option<Vec<usize>>,
    /// Bytes per voxel of a .raw input (1, 2, 4 or 8, little-endian).
    #[arg(long)]
    pub raw_bytes: Option<usize>,
    #[command(flatten)]
    pub mesh: MeshArgs,
}

impl Input {
    /// The input file when it is a mesh.
    pub fn mesh_path(&self) -> Option<&PathBuf> {
        self.input.as_ref().filter(|p| hdma::mesh::is_mesh_path(p))
    }
}

#[derive(Args, Clone)]
pub struct Output {
    /// Output file.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Loads the input grid (a file or a built-in shape) and a name for messages.
/// With `require_object`, an input without any voxel above the threshold is an error that
/// names the threshold and the largest value.
pub fn load(
    input: &Input,
    default_shape: Option<&str>,
    require_object: bool,
) -> Result<(Grid, String, Option<PathBuf>)> {
    if let Some(path) = input.mesh_path() {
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

/// [`check_output`] for `output`, then [`load`] of `input` (no default shape): the grid and
/// its name.
pub fn check_and_load(
    input: &Input,
    output: &Output,
    require_object: bool,
) -> Result<(Grid, String)> {
    check_output(&output.out, &input.input, output.force)?;
    let (grid, name, _) = load(input, None, require_object)?;
    Ok((grid, name))
}

/// Refuses, before any work, an output that is the input, that exists without `--force`, or
/// whose folder is missing.
pub fn check_output(out: &Path, input: &Option<PathBuf>, force: bool) -> Result<()> {
    if let Some(i) = input {
        refuse_same(out, i, "input")?;
    }
    check_writable(out, force)?;
    Ok(())
}

/// Refuses an output that is the file `of` (`what`: the input, the tree).
pub fn refuse_same(out: &Path, of: &Path, what: &str) -> Result<()> {
    if same_file(out, of) {
        bail!(
            "{}: the output would overwrite the {what}; choose another --out",
            out.display()
        );
    }
    Ok(())
}

/// Mesh inputs: voxelization options (also the world voxel size of the exports).
#[derive(Args, Clone)]
pub struct MeshArgs {
    /// Meshes: voxels along the longest side of the bounding box.
    #[arg(long, default_value_t = 64, value_name = "N")]
    pub resolution: usize,
    /// World length of one voxel: for meshes the voxelization step (overrides --resolution),
    /// for volumes the scale of the exports (world = origin + voxel_size · voxel).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub voxel_size: Option<f64>,
    /// Meshes: also take every voxel whose cube touches a triangle (implied unless
    /// --centre-only).
    #[arg(long)]
    pub conservative: bool,
    /// Meshes: cover only the voxel centres inside the mesh (the old default) instead of
    /// bounding every point of every triangle.
    #[arg(long)]
    pub centre_only: bool,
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
    pub fn voxelize(&self, path: &Path) -> Result<hdma::mesh::Voxelized> {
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
    pub fn voxelize_with_surface(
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
pub fn load_build(
    input: &Input,
) -> Result<(
    Grid,
    String,
    Option<PathBuf>,
    Option<hdma::export::World>,
    Option<hdma::mesh::bound::Surface>,
)> {
    if let Some(path) = input.mesh_path() {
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
