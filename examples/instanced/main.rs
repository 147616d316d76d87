//! A renderer's use of hdma, start to end, on the renderer's own wgpu device: build a tree
//! on it (hdma borrows the device: the renderer's error handler stays in place), upload the
//! tree with `VERTEX` usage and draw one level as instanced spheres with a render pipeline:
//!
//! ```sh
//! cargo run --release --example instanced -- [--shape torus:64 | FILE] [--level K] [--size WxH] --out spheres.png
//! ```
mod draw;

use draw::{draw_level, Camera, Shading};
use hdma::layout::{upload_to, UploadOptions};
use std::path::PathBuf;
use std::sync::Arc;

fn usage() -> ! {
    eprintln!(
        "usage: instanced [--shape NAME[:SIZE[:SEED]] | FILE] [--level K] [--size WxH] --out OUT.png"
    );
    std::process::exit(2)
}

fn main() {
    let (mut shape, mut file, mut level, mut out) = (None, None, None::<usize>, None);
    let mut size = (640u32, 480u32);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| usage());
        match a.as_str() {
            "--shape" => shape = Some(value()),
            "--level" => level = Some(value().parse().unwrap_or_else(|_| usage())),
            "--out" | "-o" => out = Some(PathBuf::from(value())),
            "--size" => {
                let v = value();
                let (w, h) = v.split_once('x').unwrap_or_else(|| usage());
                size = (
                    w.parse().unwrap_or_else(|_| usage()),
                    h.parse().unwrap_or_else(|_| usage()),
                );
            }
            s if s.starts_with('-') => usage(),
            s => file = Some(PathBuf::from(s)),
        }
    }
    let Some(out) = out else { usage() };
    if let Err(e) = run(shape, file, level, size, &out) {
        eprintln!("instanced: {e}");
        std::process::exit(1);
    }
    println!("wrote {}", out.display());
}

fn run(
    shape: Option<String>,
    file: Option<PathBuf>,
    level: Option<usize>,
    (width, height): (u32, u32),
    out: &std::path::Path,
) -> hdma::Result<()> {
    let grid = match (&shape, &file) {
        (Some(_), Some(_)) => usage(),
        (_, Some(f)) => hdma::io::read_grid(f, &Default::default(), 0)?,
        (s, None) => hdma::shapes::parse_shape(s.as_deref().unwrap_or("torus:64"))?,
    };
    // The renderer's device, created with what hdma says it needs, and its own handler.
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default()))
        .map_err(|e| hdma::Error::NoAdapter(e.to_string()))?;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("renderer"),
        required_limits: hdma::gpu::required_limits().using_resolution(adapter.limits()),
        required_features: hdma::gpu::required_features(),
        ..Default::default()
    }))
    .map_err(|e| hdma::Error::Gpu(e.to_string()))?;
    device.on_uncaptured_error(Arc::new(|e| eprintln!("renderer: uncaptured {e}")));

    let ctx = Arc::new(hdma::gpu::GpuContext::from_device(
        device.clone(),
        queue.clone(),
    )?);
    let mut gpu = hdma::gpu::GpuBackend::with_context(ctx)?;
    let (tree, _) = hdma::tree::build(&mut gpu, &grid, &Default::default(), &mut |_| {})?;
    let up = upload_to(
        &device,
        &tree,
        &UploadOptions::default().with_usage(wgpu::BufferUsages::VERTEX),
    )?;
    let k = level.unwrap_or(tree.levels.len().saturating_sub(2).min(3));
    let Some(&range) = up.levels.get(k) else {
        return Err(hdma::Error::Invalid(format!(
            "level {k}: the tree has {} levels",
            tree.levels.len()
        )));
    };
    let nodes = &up.nodes[range.first as usize..][..range.count as usize];
    let cam = Camera::framing(nodes, glam::Vec3::new(-1.0, -0.8, -0.6));
    let rgba = draw_level(
        &device,
        &queue,
        &up.buffers.nodes,
        range,
        &cam,
        width,
        height,
        Shading::Lit,
    );
    eprintln!(
        "level {k}: {} spheres, {}×{} pixels",
        range.count, width, height
    );
    hdma::render::write_png(
        out,
        &hdma::render::Image {
            width,
            height,
            rgba,
        },
    )
}
