//! A flat, GPU-ready layout of a sphere-tree for renderers: one array of `#[repr(C)]` nodes in
//! breadth-first order (root level first; the children of a node are contiguous) and one array
//! of level ranges. [`NODE_WGSL`] declares the same structs for WGSL; a test checks the two
//! layouts against each other with naga's layouter.
use crate::error::{Error, Result};
use crate::export::World;
use crate::gpu::device::GpuContext;
use crate::gpu::runtime::capture;
use crate::tree::SphereTree;
use bytemuck::{Pod, Zeroable};

/// One sphere of the tree (32 bytes, 16-byte aligned as WGSL's `vec3<f32>` wants).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Node {
    /// Centre in world units (the tree's voxel-index space unless the caller transformed it).
    pub center: [f32; 3],
    /// Radius, rounded so that the f32 sphere contains the f64 one.
    pub radius: f32,
    /// Index of the first child in the node array (meaningless when `child_count` is 0).
    pub first_child: u32,
    /// Number of children (contiguous from `first_child`).
    pub child_count: u32,
    /// Index of the parent node, `u32::MAX` at the root level.
    pub parent: u32,
    /// Level of the node, 0 = root level.
    pub level: u32,
}

/// The nodes of one level: `nodes[first .. first + count]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct LevelRange {
    /// Index of the level's first node.
    pub first: u32,
    /// Number of nodes of the level.
    pub count: u32,
}

const _: () = assert!(std::mem::size_of::<Node>() == 32);
const _: () = assert!(std::mem::size_of::<LevelRange>() == 8);

/// The WGSL declaration of [`Node`] and [`LevelRange`].
pub const NODE_WGSL: &str = "struct Node {
    center: vec3<f32>,
    radius: f32,
    first_child: u32,
    child_count: u32,
    parent: u32,
    level: u32,
}
struct LevelRange {
    first: u32,
    count: u32,
}
";

/// An f32 sphere that contains the f64 sphere (centre rounding absorbed by the radius).
fn conservative(center: &[f64], radius: f64) -> ([f32; 3], f32) {
    let mut c = [0f32; 3];
    let mut err2 = 0.0;
    for (a, &v) in center.iter().enumerate().take(3) {
        c[a] = v as f32;
        err2 += (v - c[a] as f64).powi(2);
    }
    let need = radius + err2.sqrt();
    let mut r = need as f32;
    while (r as f64) < need {
        r = f32::from_bits(r.to_bits() + 1);
    }
    (c, r)
}

/// Flattens `tree` (root level first) in its voxel-index space. Within a level, nodes are
/// ordered by parent so that every node's children are contiguous.
pub fn flatten(tree: &SphereTree) -> Result<(Vec<Node>, Vec<LevelRange>)> {
    flatten_in(tree, None)
}

/// [`flatten`], with centres and radii mapped to world space by `world` when given (each f32
/// sphere still contains its f64 world sphere).
pub fn flatten_in(
    tree: &SphereTree,
    world: Option<&World>,
) -> Result<(Vec<Node>, Vec<LevelRange>)> {
    if let Some(w) = world {
        w.check()?;
        w.check_span(&tree.dims)?;
    }
    let mut nodes: Vec<Node> = Vec::new();
    let mut ranges = Vec::new();
    // position of each sphere of the previous level in `nodes`
    let mut prev_pos: Vec<u32> = Vec::new();
    for (li, level) in tree.levels.iter().enumerate() {
        let first = nodes.len() as u32;
        let mut order: Vec<usize> = (0..level.spheres.len()).collect();
        let parent_node = |i: usize| -> Result<u32> {
            match level.spheres[i].parent {
                None if li == 0 => Ok(u32::MAX),
                Some(p) if li > 0 => prev_pos
                    .get(p as usize)
                    .copied()
                    .ok_or_else(|| Error::Invalid(format!("level {li}: parent {p} out of range"))),
                _ => Err(Error::Invalid(format!(
                    "level {li}: sphere {i} has a bad parent"
                ))),
            }
        };
        let mut parents = Vec::with_capacity(order.len());
        for i in 0..level.spheres.len() {
            parents.push(parent_node(i)?);
        }
        order.sort_by_key(|&i| (parents[i], i));
        let mut pos = vec![0u32; level.spheres.len()];
        for &i in &order {
            let s = &level.spheres[i];
            let (center, radius) = match world {
                None => conservative(&s.center, s.radius),
                Some(w) => conservative(&w.point(&s.center), w.voxel_size * s.radius),
            };
            if !(center.iter().all(|v| v.is_finite()) && radius.is_finite()) {
                return Err(Error::Invalid(format!(
                    "level {li}: sphere {i} is not finite in f32 world units (centre {center:?}, \
                     radius {radius}): use a smaller voxel size or origin"
                )));
            }
            pos[i] = nodes.len() as u32;
            let parent = parents[i];
            if parent != u32::MAX {
                let p = &mut nodes[parent as usize];
                if p.child_count == 0 {
                    p.first_child = pos[i];
                }
                p.child_count += 1;
            }
            nodes.push(Node {
                center,
                radius,
                first_child: 0,
                child_count: 0,
                parent,
                level: li as u32,
            });
        }
        ranges.push(LevelRange {
            first,
            count: nodes.len() as u32 - first,
        });
        prev_pos = pos;
    }
    Ok((nodes, ranges))
}

/// The flat tree on a device, ready to bind as two read-only storage buffers.
pub struct TreeBuffers {
    /// `array<Node>`.
    pub nodes: wgpu::Buffer,
    /// `array<LevelRange>`.
    pub levels: wgpu::Buffer,
    /// Number of nodes in `nodes`.
    pub node_count: u32,
    /// Number of levels in `levels`.
    pub level_count: u32,
}

/// How [`upload_to`] lays a tree out on a device.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct UploadOptions {
    /// Usages of both buffers. `STORAGE` to bind them in a shader, `VERTEX` to draw the node
    /// buffer as per-instance data, `COPY_DST`/`COPY_SRC` to update or copy them.
    pub usage: wgpu::BufferUsages,
    /// Map centres and radii to world space (`origin + voxel_size · c`); voxel-index space
    /// when `None`.
    pub world: Option<World>,
}

impl Default for UploadOptions {
    /// `STORAGE | COPY_SRC | COPY_DST`, voxel-index space.
    fn default() -> Self {
        UploadOptions {
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            world: None,
        }
    }
}

impl UploadOptions {
    /// These options with `usage` in place of the default usages.
    pub fn with_usage(mut self, usage: wgpu::BufferUsages) -> Self {
        self.usage = usage;
        self
    }
    /// These options with centres and radii in the world space of `world`.
    pub fn with_world(mut self, world: World) -> Self {
        self.world = Some(world);
        self
    }
}

/// A tree on a device and its host copy.
pub struct Uploaded {
    /// The two device buffers.
    pub buffers: TreeBuffers,
    /// The node array that `buffers.nodes` holds.
    pub nodes: Vec<Node>,
    /// The level ranges that `buffers.levels` holds.
    pub levels: Vec<LevelRange>,
}

/// Uploads the flat layout of `tree` with nothing but a device (no
/// [`GpuContext`], no kernel compiled, no callback installed): the buffers are written
/// through a mapping at creation, so they hold the tree on return, with exactly the usages
/// asked (any valid set: `VERTEX`, `STORAGE`, `MAP_WRITE | COPY_SRC`, …). Buffer
/// creation runs inside the caller thread's own error scopes, so a failure is returned here,
/// never sent to the device's uncaptured-error handler.
///
/// ```
/// # fn main() -> hdma::Result<()> {
/// # let Ok(ctx) = hdma::gpu::GpuContext::new() else { return Ok(()) };
/// # let device = ctx.device().clone();
/// use hdma::layout::{upload_to, UploadOptions};
/// let grid = hdma::shapes::parse_shape("ball:12")?;
/// let (tree, _) = hdma::tree::build(&mut hdma::backend::CpuBackend, &grid, &Default::default(), &mut |_| {})?;
/// let opts = UploadOptions::default().with_usage(wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::STORAGE);
/// let up = upload_to(&device, &tree, &opts)?;
/// assert_eq!(up.buffers.level_count as usize, tree.levels.len());
/// # Ok(()) }
/// ```
pub fn upload_to(
    device: &wgpu::Device,
    tree: &SphereTree,
    opts: &UploadOptions,
) -> Result<Uploaded> {
    let (nodes, ranges) = flatten_in(tree, opts.world.as_ref())?;
    let max = device.limits().max_buffer_size;
    let bytes = std::mem::size_of_val(nodes.as_slice()) as u64;
    if bytes > max {
        return Err(Error::LimitsTooLow {
            limit: "max_buffer_size",
            needed: bytes,
            have: max,
        });
    }
    // Written through a mapping at creation: the data is there at once (no submission
    // needed) and the usages are exactly the caller's (no COPY_DST added).
    let make = |label: &str, bytes: &[u8]| {
        let buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).max(4).next_multiple_of(4),
            usage: opts.usage,
            mapped_at_creation: true,
        });
        if let Ok(mut view) = buf.get_mapped_range_mut(..) {
            view.slice(..bytes.len()).copy_from_slice(bytes);
        }
        buf.unmap();
        buf
    };
    let (buffers, err) = capture(device, || TreeBuffers {
        nodes: make("hdma tree nodes", bytemuck::cast_slice(&nodes)),
        levels: make("hdma tree levels", bytemuck::cast_slice(&ranges)),
        node_count: nodes.len() as u32,
        level_count: ranges.len() as u32,
    });
    if let Some(e) = err {
        return Err(Error::from_wgpu("uploading a tree", e));
    }
    Ok(Uploaded {
        buffers,
        nodes,
        levels: ranges,
    })
}

/// Uploads the flat layout of `tree` to the context's device with the default
/// [`UploadOptions`] (see [`upload_to`]). Returns the host copy too.
pub fn upload(
    ctx: &GpuContext,
    tree: &SphereTree,
) -> Result<(TreeBuffers, Vec<Node>, Vec<LevelRange>)> {
    let up = upload_to(ctx.device(), tree, &UploadOptions::default())?;
    Ok((up.buffers, up.nodes, up.levels))
}
