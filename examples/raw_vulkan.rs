//! An application that owns Vulkan through ash hands its instance and device to hdma, builds
//! a tree on them, and destroys them itself once hdma has let go:
//!
//! ```sh
//! cargo run --release --example raw_vulkan -- [torus:64]
//! ```
//!
//! `tests/stages/ash.rs` goes further: it reads the node buffer back with its own Vulkan
//! commands (`interop::raw_buffer`).
use ash::vk;
use hdma::gpu::interop::{self, RawVulkan};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

fn main() {
    let spec = std::env::args().nth(1).unwrap_or_else(|| "torus:64".into());
    // SAFETY: every handle below is created here, valid, and destroyed only after hdma's
    // release callbacks ran.
    if let Err(e) = unsafe { run(&spec) } {
        eprintln!("raw_vulkan: {e}");
        std::process::exit(1);
    }
}

unsafe fn run(spec: &str) -> Result<(), Box<dyn std::error::Error>> {
    let entry = unsafe { ash::Entry::load()? };
    let api_version = vk::API_VERSION_1_2;
    // The instance, with the extensions wgpu-hal needs.
    let instance_extensions = interop::instance_extensions(&entry, api_version)?;
    let names: Vec<*const i8> = instance_extensions.iter().map(|e| e.as_ptr()).collect();
    let app = vk::ApplicationInfo::default()
        .application_name(c"hdma raw_vulkan example")
        .api_version(api_version);
    let instance = unsafe {
        entry.create_instance(
            &vk::InstanceCreateInfo::default()
                .application_info(&app)
                .enabled_extension_names(&names),
            None,
        )?
    };
    let physical_device = *unsafe { instance.enumerate_physical_devices()? }
        .first()
        .ok_or("no Vulkan physical device")?;
    // The device, with what hdma needs (its extensions, its feature chain) and one queue
    // that computes and transfers.
    let mut req = unsafe {
        interop::device_requirements(
            &entry,
            &instance,
            api_version,
            &instance_extensions,
            physical_device,
        )?
    };
    let family = unsafe { instance.get_physical_device_queue_family_properties(physical_device) }
        .iter()
        .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
        .ok_or("no compute queue")? as u32;
    let device_extensions = req.extensions.clone();
    let ext_names: Vec<*const i8> = device_extensions.iter().map(|e| e.as_ptr()).collect();
    let priorities = [1.0f32];
    let queues = [vk::DeviceQueueCreateInfo::default()
        .queue_family_index(family)
        .queue_priorities(&priorities)];
    let info = vk::DeviceCreateInfo::default()
        .queue_create_infos(&queues)
        .enabled_extension_names(&ext_names);
    let device =
        unsafe { instance.create_device(physical_device, &req.add_to_device_create(info), None)? };

    // Hand over: hdma never destroys them; it says when it is done with them.
    let released = Arc::new(AtomicBool::new(false));
    let r = released.clone();
    let ctx = unsafe {
        interop::context_from_raw_vulkan(RawVulkan {
            entry: entry.clone(),
            instance: instance.clone(),
            api_version,
            instance_extensions,
            physical_device,
            device: device.clone(),
            device_extensions,
            queue_family_index: family,
            queue_index: 0,
            on_device_released: Some(Box::new(move || r.store(true, Ordering::SeqCst))),
            on_instance_released: None,
        })?
    };
    let ctx = Arc::new(ctx);
    let grid = hdma::shapes::parse_shape(spec)?;
    let mut gpu = hdma::gpu::GpuBackend::with_context(ctx.clone())?;
    let (tree, stats) = hdma::tree::build(&mut gpu, &grid, &Default::default(), &mut |_| {})?;
    let report = hdma::verify::verify(&tree, &grid);
    println!(
        "{spec}: {} levels, finest {} spheres, built in {:.3} s on {}; verify: {}",
        tree.levels.len(),
        tree.levels.last().map_or(0, |l| l.spheres.len()),
        stats.total.as_secs_f64(),
        ctx.describe(),
        if report.ok() { "ok" } else { "FAILED" }
    );
    drop(gpu);
    drop(ctx);
    if !released.load(Ordering::SeqCst) {
        return Err("hdma still holds the device".into());
    }
    unsafe {
        device.destroy_device(None);
        instance.destroy_instance(None);
    }
    Ok(())
}
