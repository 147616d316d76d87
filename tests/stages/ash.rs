//! The application owns Vulkan: it creates the instance and device with ash, hands them to
//! hdma, builds a tree on them, uploads the flat layout, and reads the node buffer back through
//! its own Vulkan commands (vkCmdCopyBuffer into its own host-visible buffer, on its own queue).
use ash::vk;
use hdma::gpu::interop::{self, RawVulkan};
use hdma::gpu::GpuBackend;
use hdma::layout::upload;
use hdma::tree::{build, BuildOptions};
use std::ffi::CStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

struct App {
    entry: ash::Entry,
    instance: ash::Instance,
    api_version: u32,
    instance_extensions: Vec<&'static CStr>,
    physical_device: vk::PhysicalDevice,
}

fn skip_or_panic(msg: String) -> Option<App> {
    if crate::common::may_skip_gpu() {
        eprintln!("skipped: {msg}");
        None
    } else {
        panic!("{msg} (install mesa-vulkan-drivers, or set HDMA_SKIP_GPU_TESTS=1)");
    }
}

/// The application's instance, and a physical device with a compute queue.
fn app() -> Option<App> {
    let entry = match unsafe { ash::Entry::load() } {
        Ok(e) => e,
        Err(e) => return skip_or_panic(format!("no Vulkan loader: {e}")),
    };
    let api_version = vk::API_VERSION_1_2;
    let instance_extensions = interop::instance_extensions(&entry, api_version).unwrap();
    let names: Vec<*const i8> = instance_extensions.iter().map(|e| e.as_ptr()).collect();
    let app_info = vk::ApplicationInfo::default()
        .application_name(c"hdma ash test")
        .api_version(api_version);
    let info = vk::InstanceCreateInfo::default()
        .application_info(&app_info)
        .enabled_extension_names(&names);
    let instance = unsafe { entry.create_instance(&info, None) }.unwrap();
    let phds = unsafe { instance.enumerate_physical_devices() }.unwrap();
    // Prefer the adapter named by WGPU_ADAPTER_NAME, else the first one.
    let want = std::env::var("WGPU_ADAPTER_NAME")
        .ok()
        .map(|s| s.to_lowercase());
    let pick = phds.iter().copied().find(|&p| {
        let props = unsafe { instance.get_physical_device_properties(p) };
        let name = props
            .device_name_as_c_str()
            .map(|c| c.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        want.as_ref().is_none_or(|w| name.contains(w))
    });
    let Some(physical_device) = pick else {
        unsafe { instance.destroy_instance(None) };
        return skip_or_panic("no Vulkan physical device".into());
    };
    Some(App {
        entry,
        instance,
        api_version,
        instance_extensions,
        physical_device,
    })
}

fn find_memory(
    instance: &ash::Instance,
    phd: vk::PhysicalDevice,
    bits: u32,
    flags: vk::MemoryPropertyFlags,
) -> u32 {
    let props = unsafe { instance.get_physical_device_memory_properties(phd) };
    (0..props.memory_type_count)
        .find(|&i| {
            bits & (1 << i) != 0
                && props.memory_types[i as usize]
                    .property_flags
                    .contains(flags)
        })
        .expect("a host-visible coherent memory type")
}

#[test]
fn tree_on_the_applications_vulkan_device_read_back_through_ash() {
    let Some(app) = app() else { return };
    let App {
        entry,
        instance,
        api_version,
        instance_extensions,
        physical_device,
    } = app;

    // The device, with what wgpu needs, and one compute+transfer queue.
    let mut req = unsafe {
        interop::device_requirements(
            &entry,
            &instance,
            api_version,
            &instance_extensions,
            physical_device,
        )
    }
    .unwrap();
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
    let family = families
        .iter()
        .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
        .expect("a compute queue family") as u32;
    let device_extensions = req.extensions.clone();
    let ext_names: Vec<*const i8> = device_extensions.iter().map(|e| e.as_ptr()).collect();
    let priorities = [1.0f32];
    let queue_infos = [vk::DeviceQueueCreateInfo::default()
        .queue_family_index(family)
        .queue_priorities(&priorities)];
    let info = vk::DeviceCreateInfo::default()
        .queue_create_infos(&queue_infos)
        .enabled_extension_names(&ext_names);
    let info = req.add_to_device_create(info);
    let device = unsafe { instance.create_device(physical_device, &info, None) }.unwrap();
    let queue = unsafe { device.get_device_queue(family, 0) };

    // Hand it over.
    let device_released = Arc::new(AtomicBool::new(false));
    let instance_released = Arc::new(AtomicBool::new(false));
    let (dr, ir) = (device_released.clone(), instance_released.clone());
    let ctx = unsafe {
        interop::context_from_raw_vulkan(RawVulkan {
            entry: entry.clone(),
            instance: instance.clone(),
            api_version,
            instance_extensions: instance_extensions.clone(),
            physical_device,
            device: device.clone(),
            device_extensions,
            queue_family_index: family,
            queue_index: 0,
            on_device_released: Some(Box::new(move || dr.store(true, Ordering::SeqCst))),
            on_instance_released: Some(Box::new(move || ir.store(true, Ordering::SeqCst))),
        })
    }
    .unwrap();
    let ctx = Arc::new(ctx);
    let (raw_dev, raw_q, raw_family) = unsafe { interop::raw_queue(&ctx) }.unwrap();
    assert_eq!(raw_dev, device.handle());
    assert_eq!(raw_q, queue);
    assert_eq!(raw_family, family);

    // A tree built by hdma on that device, and its flat layout uploaded there.
    let grid = hdma::shapes::parse_shape("torus:40").unwrap();
    let mut backend = GpuBackend::with_context(ctx.clone()).unwrap();
    let (tree, _) = build(&mut backend, &grid, &BuildOptions::default(), &mut |_| {}).unwrap();
    assert!(tree.levels.len() >= 2);
    let (bufs, nodes, _ranges) = upload(&ctx, &tree).unwrap();
    // Let wgpu finish its writes before the application's commands read the buffer.
    interop::finish(&ctx).unwrap();
    let src = unsafe { interop::raw_buffer(&ctx, &bufs.nodes) }.expect("a Vulkan buffer");
    let size = std::mem::size_of_val(nodes.as_slice()) as u64;
    assert!(size > 0);

    // The application's host-visible buffer, command pool, copy, fence.
    let dst = unsafe {
        device.create_buffer(
            &vk::BufferCreateInfo::default()
                .size(size)
                .usage(vk::BufferUsageFlags::TRANSFER_DST)
                .sharing_mode(vk::SharingMode::EXCLUSIVE),
            None,
        )
    }
    .unwrap();
    let mreq = unsafe { device.get_buffer_memory_requirements(dst) };
    let mem_type = find_memory(
        &instance,
        physical_device,
        mreq.memory_type_bits,
        vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
    );
    let memory = unsafe {
        device.allocate_memory(
            &vk::MemoryAllocateInfo::default()
                .allocation_size(mreq.size)
                .memory_type_index(mem_type),
            None,
        )
    }
    .unwrap();
    unsafe { device.bind_buffer_memory(dst, memory, 0) }.unwrap();
    let pool = unsafe {
        device.create_command_pool(
            &vk::CommandPoolCreateInfo::default().queue_family_index(family),
            None,
        )
    }
    .unwrap();
    let cmd = unsafe {
        device.allocate_command_buffers(
            &vk::CommandBufferAllocateInfo::default()
                .command_pool(pool)
                .level(vk::CommandBufferLevel::PRIMARY)
                .command_buffer_count(1),
        )
    }
    .unwrap()[0];
    unsafe {
        device
            .begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .unwrap();
        // wgpu's writes (earlier submissions on this queue) before the copy reads.
        let before = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::MEMORY_WRITE)
            .dst_access_mask(vk::AccessFlags::TRANSFER_READ)];
        device.cmd_pipeline_barrier(
            cmd,
            vk::PipelineStageFlags::ALL_COMMANDS,
            vk::PipelineStageFlags::TRANSFER,
            vk::DependencyFlags::empty(),
            &before,
            &[],
            &[],
        );
        device.cmd_copy_buffer(
            cmd,
            src,
            dst,
            &[vk::BufferCopy {
                src_offset: 0,
                dst_offset: 0,
                size,
            }],
        );
        let after = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ)];
        device.cmd_pipeline_barrier(
            cmd,
            vk::PipelineStageFlags::TRANSFER,
            vk::PipelineStageFlags::HOST,
            vk::DependencyFlags::empty(),
            &after,
            &[],
            &[],
        );
        device.end_command_buffer(cmd).unwrap();
    }
    let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.unwrap();
    let cmds = [cmd];
    unsafe {
        device
            .queue_submit(
                queue,
                &[vk::SubmitInfo::default().command_buffers(&cmds)],
                fence,
            )
            .unwrap();
        device.wait_for_fences(&[fence], true, u64::MAX).unwrap();
    }
    let bytes: Vec<u8> = unsafe {
        let p = device
            .map_memory(memory, 0, size, vk::MemoryMapFlags::empty())
            .unwrap() as *const u8;
        let v = std::slice::from_raw_parts(p, size as usize).to_vec();
        device.unmap_memory(memory);
        v
    };
    let host: &[u8] = bytemuck::cast_slice(&nodes);
    let differ = bytes.iter().zip(host).filter(|(a, b)| a != b).count();
    assert!(
        bytes.len() == host.len() && differ == 0,
        "node buffer read through ash: {differ} of {} bytes differ",
        host.len()
    );
    let back: &[hdma::layout::Node] = bytemuck::cast_slice(&bytes);
    assert_eq!(back[0].parent, u32::MAX);

    // hdma does not destroy the application's objects; it says when it is done with them.
    unsafe {
        device.destroy_fence(fence, None);
        device.destroy_command_pool(pool, None);
        device.destroy_buffer(dst, None);
        device.free_memory(memory, None);
    }
    drop(bufs);
    drop(backend);
    assert_eq!(Arc::strong_count(&ctx), 1);
    drop(ctx);
    assert!(
        device_released.load(Ordering::SeqCst),
        "wgpu released the device"
    );
    assert!(
        instance_released.load(Ordering::SeqCst),
        "wgpu released the instance"
    );
    unsafe {
        // Still valid: hdma did not destroy them; the application does.
        device.device_wait_idle().unwrap();
        device.destroy_device(None);
        instance.destroy_instance(None);
    }
}
