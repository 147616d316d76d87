//! An offscreen picture of one level of a sphere-tree over its object, ray-cast by a WGSL
//! compute kernel that reads the flat layout of [`crate::layout`] (the way a renderer would),
//! and a small PNG encoder. Used by `examples/render.rs`.
//!
//! The camera is orthographic, looking at the centre of the grid from `view_dir`. The object's
//! voxels are drawn grey (a 3-D DDA through a bit-packed occupancy buffer), the spheres of the
//! chosen level in one colour each, semi-transparent over the voxels, both with Lambert shading.
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use crate::layout::{upload, NODE_WGSL};
use crate::tree::SphereTree;
use crate::volume::Grid;
use bytemuck::{Pod, Zeroable};
use std::io::Write;
use std::path::Path;

/// What to draw and how big.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Level of the tree (0 = root level).
    pub level: usize,
    pub width: u32,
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
    pub width: u32,
    pub height: u32,
    /// `width * height * 4` bytes.
    pub rgba: Vec<u8>,
}

/// The background colour (RGBA) of [`render_level`].
pub const BACKGROUND: [u8; 4] = [28, 30, 38, 255];

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    eye: [f32; 3],
    half: f32,
    dir: [f32; 3],
    width: u32,
    right: [f32; 3],
    height: u32,
    up: [f32; 3],
    level: u32,
    dims: [u32; 3],
    alpha: f32,
    light: [f32; 3],
    _pad: f32,
}

const SHADER: &str = r#"
struct Params {
    eye: vec3<f32>,
    half: f32,
    dir: vec3<f32>,
    width: u32,
    right: vec3<f32>,
    height: u32,
    up: vec3<f32>,
    level: u32,
    dims: vec3<u32>,
    alpha: f32,
    light: vec3<f32>,
    pad: f32,
}
@group(0) @binding(0) var<storage, read> nodes: array<Node>;
@group(0) @binding(1) var<storage, read> levels: array<LevelRange>;
@group(0) @binding(2) var<storage, read> occ: array<u32>;
@group(0) @binding(3) var<storage, read_write> image: array<u32>;
@group(0) @binding(4) var<uniform> P: Params;

const BIG: f32 = 1e30;

fn occupied(c: vec3<i32>) -> bool {
    if (any(c < vec3<i32>(0)) || any(c >= vec3<i32>(P.dims))) { return false; }
    let i = u32(c.x) + P.dims.x * (u32(c.y) + P.dims.y * u32(c.z));
    return ((occ[i >> 5u] >> (i & 31u)) & 1u) != 0u;
}

struct Hit { t: f32, n: vec3<f32> }

// Voxels in the shifted space where voxel c spans [c, c + 1] (voxel centres are at integers in
// world space).
fn march(o: vec3<f32>, d: vec3<f32>) -> Hit {
    var miss: Hit;
    miss.t = BIG;
    miss.n = vec3<f32>(0.0);
    let dims = vec3<f32>(P.dims);
    let inv = 1.0 / d;
    let t1 = (vec3<f32>(0.0) - o) * inv;
    let t2 = (dims - o) * inv;
    let tn = min(t1, t2);
    let tf = max(t1, t2);
    let t_in = max(max(tn.x, tn.y), tn.z);
    let t_out = min(min(tf.x, tf.y), tf.z);
    if (t_in > t_out || t_out < 0.0) { return miss; }
    var t = max(t_in, 0.0);
    var n = vec3<f32>(0.0);
    if (t_in == tn.x) { n.x = -sign(d.x); } else if (t_in == tn.y) { n.y = -sign(d.y); } else { n.z = -sign(d.z); }
    let p = o + d * (t + 1e-4);
    var c = clamp(vec3<i32>(floor(p)), vec3<i32>(0), vec3<i32>(P.dims) - vec3<i32>(1));
    let stp = vec3<i32>(sign(d));
    var tmax = (vec3<f32>(c) + select(vec3<f32>(0.0), vec3<f32>(1.0), d > vec3<f32>(0.0)) - o) * inv;
    let tdelta = abs(inv);
    let steps = P.dims.x + P.dims.y + P.dims.z + 3u;
    for (var i = 0u; i < steps; i++) {
        if (occupied(c)) {
            var h: Hit;
            h.t = t;
            h.n = n;
            return h;
        }
        n = vec3<f32>(0.0);
        if (tmax.x < tmax.y && tmax.x < tmax.z) {
            c.x += stp.x; t = tmax.x; tmax.x += tdelta.x; n.x = -f32(stp.x);
        } else if (tmax.y < tmax.z) {
            c.y += stp.y; t = tmax.y; tmax.y += tdelta.y; n.y = -f32(stp.y);
        } else {
            c.z += stp.z; t = tmax.z; tmax.z += tdelta.z; n.z = -f32(stp.z);
        }
        if (any(c < vec3<i32>(0)) || any(c >= vec3<i32>(P.dims))) { break; }
    }
    return miss;
}

fn palette(i: u32) -> vec3<f32> {
    var h = i * 2654435761u;
    h = h ^ (h >> 15u);
    let x = f32(h & 1023u) / 1024.0;
    return 0.55 + 0.45 * cos(6.2831853 * (vec3<f32>(x) + vec3<f32>(0.0, 0.33, 0.67)));
}

fn lambert(n: vec3<f32>) -> f32 {
    return 0.3 + 0.7 * max(dot(n, P.light), 0.0);
}

fn pack(c: vec3<f32>) -> u32 {
    let q = vec3<u32>(clamp(c, vec3<f32>(0.0), vec3<f32>(1.0)) * 255.0 + 0.5);
    return q.x | (q.y << 8u) | (q.z << 16u) | (255u << 24u);
}

@compute @workgroup_size(8, 8)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.width || id.y >= P.height) { return; }
    let aspect = f32(P.width) / f32(P.height);
    let u = ((f32(id.x) + 0.5) / f32(P.width) * 2.0 - 1.0) * aspect;
    let v = 1.0 - (f32(id.y) + 0.5) / f32(P.height) * 2.0;
    let o = P.eye + (P.right * u + P.up * v) * P.half;
    let d = P.dir;

    var col = vec3<f32>(28.0, 30.0, 38.0) / 255.0;
    let vox = march(o + vec3<f32>(0.5), d);
    if (vox.t < BIG) {
        col = vec3<f32>(0.78) * lambert(vox.n);
    }

    var best = BIG;
    var best_i = 0u;
    var best_c = vec3<f32>(0.0);
    if (P.level < arrayLength(&levels)) {
        let r = levels[P.level];
        for (var i = r.first; i < r.first + r.count; i++) {
            let s = nodes[i];
            let oc = o - s.center;
            let b = dot(oc, d);
            let h = b * b - (dot(oc, oc) - s.radius * s.radius);
            if (h >= 0.0) {
                let t = -b - sqrt(h);
                if (t > 0.0 && t < best) {
                    best = t;
                    best_i = i;
                    best_c = s.center;
                }
            }
        }
    }
    if (best < BIG) {
        let p = o + d * best;
        let n = normalize(p - best_c);
        let sc = palette(best_i) * lambert(n);
        var a = P.alpha;
        if (vox.t >= BIG) { a = min(1.0, a + 0.25); }
        if (vox.t < best) { a = a * 0.35; }
        col = mix(col, sc, a);
    }
    image[id.x + id.y * P.width] = pack(col);
}
"#;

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
) -> Result<Params> {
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
    Ok(Params {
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
        _pad: 0.0,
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
    let storage = |label: &str, bytes: &[u8], extra: wgpu::BufferUsages| {
        let b = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).next_multiple_of(4).max(16),
            usage: extra | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ctx.queue().write_buffer(&b, 0, bytes);
        b
    };
    let occ_buf = storage(
        "hdma render occupancy",
        bytemuck::cast_slice(&occ),
        wgpu::BufferUsages::STORAGE,
    );
    let uni = storage(
        "hdma render params",
        bytemuck::bytes_of(&params),
        wgpu::BufferUsages::UNIFORM,
    );
    let size = opts.width as u64 * opts.height as u64 * 4;
    let image = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("hdma render image"),
        size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let staging = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("hdma render readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("hdma render"),
        source: wgpu::ShaderSource::Wgsl(format!("{NODE_WGSL}{SHADER}").into()),
    });
    let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("hdma render"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    fn entry(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
        wgpu::BindGroupEntry {
            binding,
            resource: buf.as_entire_binding(),
        }
    }
    let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("hdma render"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            entry(0, &bufs.nodes),
            entry(1, &bufs.levels),
            entry(2, &occ_buf),
            entry(3, &image),
            entry(4, &uni),
        ],
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(opts.width.div_ceil(8), opts.height.div_ceil(8), 1);
    }
    enc.copy_buffer_to_buffer(&image, 0, &staging, 0, size);
    ctx.queue().submit([enc.finish()]);
    let (tx, rx) = std::sync::mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        let _ = tx.send(r);
    });
    dev.poll(wgpu::PollType::Wait {
        submission_index: None,
        timeout: None,
    })
    .map_err(|e| Error::Gpu(format!("render: {e}")))?;
    ctx.check_faults()?;
    rx.recv()
        .map_err(|_| Error::Gpu("render: readback never completed".into()))?
        .map_err(|e| Error::Gpu(format!("render: mapping the image: {e}")))?;
    let rgba = staging
        .get_mapped_range(..)
        .map_err(|e| Error::Gpu(format!("render: mapped range: {e}")))?
        .to_vec();
    staging.unmap();
    Ok(Image {
        width: opts.width,
        height: opts.height,
        rgba,
    })
}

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
