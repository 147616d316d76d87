//! An offscreen picture of one level of a sphere-tree over its object, ray-cast by a WGSL
//! compute kernel that reads the flat layout of [`crate::layout`] (the way a renderer would),
//! and a small PNG encoder. Used by `examples/render.rs`.
//!
//! The camera is orthographic, looking at the centre of the grid from `view_dir`. The object's
//! voxels are drawn grey (a 3-D DDA through a bit-packed occupancy buffer), the spheres of the
//! chosen level in one colour each, semi-transparent over the voxels, both with Lambert shading.
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use crate::gpu::kernels::Render;
use crate::gpu::runtime;
use crate::layout::upload;
use crate::tree::SphereTree;
use crate::volume::Grid;
use std::io::Write;
use std::path::Path;

/// What to draw and how big.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Level of the tree (0 = root level).
    pub level: usize,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Direction the camera looks along (need not be normalised; nonzero).
    pub view_dir: [f32; 3],
    /// Opacity of the spheres over the voxels, in [0, 1].
    pub sphere_alpha: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            level: 0,
            width: 512,
            height: 512,
            view_dir: [-1.0, -0.8, -0.6],
            sphere_alpha: 0.55,
        }
    }
}

/// An RGBA8 image, rows top to bottom.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 4` bytes.
    pub rgba: Vec<u8>,
}

/// The background colour (RGBA) of [`render_level`].
pub const BACKGROUND: [u8; 4] = [28, 30, 38, 255];

crate::gpu::wgsl::wgsl_struct! {
    /// Uniform parameters of the renderer's kernel (`shaders/render.wgsl`, binding 0).
    pub struct RenderParams as "RenderParams" {
        /// Camera position (world units).
        eye: [f32; 3] => "vec3<f32>",
        /// Half the picture's height in world units.
        half: f32 => "f32",
        /// View direction (unit).
        dir: [f32; 3] => "vec3<f32>",
        /// Picture width in pixels.
        width: u32 => "u32",
        /// Camera right (unit).
        right: [f32; 3] => "vec3<f32>",
        /// Picture height in pixels.
        height: u32 => "u32",
        /// Camera up (unit).
        up: [f32; 3] => "vec3<f32>",
        /// The tree level drawn.
        level: u32 => "u32",
        /// Grid extents.
        dims: [u32; 3] => "vec3<u32>",
        /// Sphere opacity.
        alpha: f32 => "f32",
        /// Light direction (unit).
        light: [f32; 3] => "vec3<f32>",
        /// Padding to 16 bytes.
        pad: f32 => "f32",
    }
}

fn normalize(v: [f32; 3]) -> Option<[f32; 3]> {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (l > 1e-6 && l.is_finite()).then(|| [v[0] / l, v[1] / l, v[2] / l])
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The camera of [`render_level`] for a grid of `dims` whose object voxels lie in the box
/// `lo ..= hi`: it frames the object (coarse spheres may leave the picture).
fn camera(
    dims: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    opts: &RenderOptions,
) -> Result<RenderParams> {
    let bad = || Error::Invalid(format!("view direction {:?}", opts.view_dir));
    // Nudge zero components so that the DDA never divides by zero.
    let mut v = opts.view_dir;
    for c in &mut v {
        if c.abs() < 1e-4 {
            *c = 1e-4;
        }
    }
    let dir = normalize(v).ok_or_else(bad)?;
    let right = normalize(cross(dir, [0.0, 0.0, 1.0]))
        .or_else(|| normalize(cross(dir, [0.0, 1.0, 0.0])))
        .ok_or_else(bad)?;
    let up = cross(right, dir);
    let center = [0, 1, 2].map(|a| (lo[a] + hi[a]) as f32 * 0.5);
    let radius = 0.5
        * [0, 1, 2]
            .map(|a| ((hi[a] - lo[a] + 1) as f32).powi(2))
            .iter()
            .sum::<f32>()
            .sqrt();
    let eye = [0, 1, 2].map(|a| center[a] - dir[a] * 2.0 * radius);
    let light =
        normalize([0, 1, 2].map(|a| -dir[a] + 0.6 * up[a] + 0.3 * right[a])).ok_or_else(bad)?;
    Ok(RenderParams {
        eye,
        half: radius * 1.1,
        dir,
        width: opts.width,
        right,
        height: opts.height,
        up,
        level: opts.level as u32,
        dims: dims.map(|n| n as u32),
        alpha: opts.sphere_alpha.clamp(0.0, 1.0),
        light,
        pad: 0.0,
    })
}

/// Ray-casts level `opts.level` of `tree` over the voxels of `grid` (the tree's input) on
/// the context's device.
pub fn render_level(
    ctx: &GpuContext,
    tree: &SphereTree,
    grid: &Grid,
    opts: &RenderOptions,
) -> Result<Image> {
    if opts.level >= tree.levels.len() {
        return Err(Error::Invalid(format!(
            "level {}: the tree has levels 0..={}",
            opts.level,
            tree.levels.len().saturating_sub(1)
        )));
    }
    if opts.width == 0 || opts.height == 0 || opts.width > 8192 || opts.height > 8192 {
        return Err(Error::Invalid(format!(
            "image size {}x{}: each side must be 1..=8192",
            opts.width, opts.height
        )));
    }
    if grid.dims() != tree.dims.as_slice() {
        return Err(Error::Invalid(format!(
            "grid {:?} is not the tree's input {:?}",
            grid.dims(),
            tree.dims
        )));
    }
    let dims = grid.dims3();
    let mut occ = vec![0u32; grid.len().div_ceil(32).max(1)];
    let (mut lo, mut hi) = (dims, [0usize; 3]);
    for i in 0..grid.len() {
        if grid.get(i) {
            occ[i >> 5] |= 1 << (i & 31);
            let c = crate::volume::coords(dims, i);
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
    }
    if lo[0] > hi[0] {
        return Err(Error::EmptyObject);
    }
    let params = camera(dims, lo, hi, opts)?;
    let (bufs, _, _) = upload(ctx, tree)?;
    let dev = ctx.device();
    let occ_buf = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("hdma render occupancy"),
        size: (occ.len() * 4) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    ctx.queue()
        .write_buffer(&occ_buf, 0, bytemuck::cast_slice(&occ));
    let pixels = opts.width as usize * opts.height as usize;
    let image = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("hdma render image"),
        size: (pixels * 4) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let words = runtime::scoped(ctx, || {
        let args = Render {
            nodes: &bufs.nodes,
            levels: &bufs.levels,
            occ: &occ_buf,
            image: &image,
        };
        runtime::dispatch_once(ctx, &args, bytemuck::bytes_of(&params), pixels)?;
        runtime::read_words(ctx, &image, 0, pixels, Some(RENDER_TIMEOUT))
    })?;
    Ok(Image {
        width: opts.width,
        height: opts.height,
        rgba: bytemuck::cast_slice(&words).to_vec(),
    })
}

/// The longest wait for one picture before reporting a hang.
const RENDER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(600);

fn crc32(chunks: &[&[u8]]) -> u32 {
    let mut table = [0u32; 256];
    for (n, t) in table.iter_mut().enumerate() {
        let mut c = n as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *t = c;
    }
    let mut crc = 0xFFFF_FFFFu32;
    for bytes in chunks {
        for &b in *bytes {
            crc = table[((crc ^ b as u32) & 0xFF) as usize] ^ (crc >> 8);
        }
    }
    crc ^ 0xFFFF_FFFF
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    out.extend_from_slice(&crc32(&[kind, data]).to_be_bytes());
}

/// The image as a PNG file (8-bit RGBA, no filtering, zlib through flate2).
pub fn encode_png(img: &Image) -> Result<Vec<u8>> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 || img.rgba.len() != w * h * 4 {
        return Err(Error::Invalid(format!(
            "image {}x{} with {} bytes",
            img.width,
            img.height,
            img.rgba.len()
        )));
    }
    let mut raw = Vec::with_capacity(h * (w * 4 + 1));
    for row in img.rgba.chunks_exact(w * 4) {
        raw.push(0);
        raw.extend_from_slice(row);
    }
    let zerr = |e: std::io::Error| Error::Invalid(format!("PNG compression: {e}"));
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(&raw).map_err(zerr)?;
    let idat = z.finish().map_err(zerr)?;
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&img.width.to_be_bytes());
    ihdr.extend_from_slice(&img.height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 6, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &idat);
    chunk(&mut out, b"IEND", &[]);
    Ok(out)
}

/// Writes [`encode_png`] of `img` to `path` (through a temporary name, renamed).
pub fn write_png(path: &Path, img: &Image) -> Result<()> {
    let bytes = encode_png(img)?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, &bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
