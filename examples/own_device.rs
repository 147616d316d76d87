//! A renderer's wgpu device, its own error handler and device-lost callback installed, lends
//! itself to hdma: hdma borrows it (installs nothing, catches its own errors in its own
//! scopes), builds off the frame thread with progress and a cancel, records a medial axis into
//! the renderer's encoder, and uploads the tree with the renderer's buffer usages:
//!
//! ```sh
//! cargo run --release --example own_device -- [torus:64]
//! ```
use hdma::backend::Backend;
use hdma::gpu::{required_features, required_limits, GpuBackend, GpuContext};
use hdma::layout::{upload_to, UploadOptions};
use std::sync::Arc;

fn main() -> hdma::Result<()> {
    let spec = std::env::args().nth(1).unwrap_or_else(|| "torus:64".into());
    let grid = hdma::shapes::parse_shape(&spec)?;

    // The renderer's device: at least what hdma needs, with its own handlers.
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default()))
        .map_err(|e| hdma::Error::NoAdapter(e.to_string()))?;
    println!(
        "memory for {:?}: {:?}",
        grid.dims(),
        hdma::gpu::estimate_memory(grid.dims())
    );
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("renderer"),
        required_limits: required_limits(),
        required_features: required_features(),
        ..Default::default()
    }))
    .map_err(|e| hdma::Error::Gpu(e.to_string()))?;
    device.on_uncaptured_error(Arc::new(|e| eprintln!("renderer's handler: {e}")));
    device.set_device_lost_callback(|reason, msg| {
        eprintln!("renderer: device lost {reason:?} {msg}")
    });

    let ctx = Arc::new(GpuContext::from_device(device.clone(), queue.clone())?);

    // A build on its own thread; the "frame loop" polls it.
    let job = hdma::tree::spawn_build(
        GpuBackend::with_context(ctx.clone())?,
        grid.clone(),
        Default::default(),
    );
    let (mut frames, mut shown) = (0, String::new());
    while !job.is_finished() {
        if let Some(p) = job.progress().filter(|p| p.message != shown) {
            eprintln!(
                "frame {frames:4}: {:3.0}% {}",
                100.0 * p.fraction,
                p.message
            );
            shown = p.message;
        }
        frames += 1;
        std::thread::sleep(std::time::Duration::from_millis(4));
    }
    let (mut gpu, result) = job.join();
    let (tree, stats) = result?;
    println!(
        "{spec}: {} levels in {:.3} s while {frames} frames went by",
        tree.levels.len(),
        stats.total.as_secs_f64()
    );

    // One level's medial axis recorded into the renderer's own encoder.
    let field = gpu.upload(&grid)?;
    let mut encoder = device.create_command_encoder(&Default::default());
    let pending = gpu.encode_medial_axis(&mut encoder, &field, hdma::Border::Background)?;
    let (_labels, balls) = gpu.finish_medial_axis(pending, queue.submit([encoder.finish()]))?;
    println!(
        "medial axis in the renderer's submit: {} balls",
        balls.len()
    );

    // The tree in buffers of the renderer's usages, in world units.
    let opts = UploadOptions::default()
        .with_usage(wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::STORAGE)
        .with_world(hdma::export::World {
            origin: [-1.0, -1.0, -1.0],
            voxel_size: 2.0 / grid.dims()[0] as f64,
        });
    let up = upload_to(&device, &tree, &opts)?;
    println!(
        "uploaded {} nodes in {} levels (VERTEX | STORAGE); root radius {:.3} world units",
        up.buffers.node_count, up.buffers.level_count, up.nodes[0].radius
    );
    Ok(())
}
