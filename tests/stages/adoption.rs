//! hdma as a renderer adopts it: on the renderer's own device (its error handler and
//! device-lost callback left in place), with stated limits, recording into the renderer's
//! encoder, building off its thread with progress and cancel, uploading without a context.
use crate::common::{gpu_context, own_device};
use hdma::backend::{Backend, CpuBackend};
use hdma::gpu::{required_limits, GpuBackend, GpuContext};
use hdma::layout::{upload_to, UploadOptions};
use hdma::medial::Border;
use hdma::tree::{build, build_with, spawn_build, BuildOptions, CancelToken, Phase};
use hdma::Error;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// Every byte of `buf` (it needs COPY_SRC), through the test's own staging buffer.
fn read_back(device: &wgpu::Device, queue: &wgpu::Queue, buf: &wgpu::Buffer) -> Vec<u8> {
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: buf.size(),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(buf, 0, &staging, 0, buf.size());
    queue.submit([enc.finish()]);
    staging.map_async(wgpu::MapMode::Read, .., |r| r.unwrap());
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let bytes = staging.get_mapped_range(..).unwrap().to_vec();
    staging.unmap();
    bytes
}

fn shape(spec: &str) -> hdma::volume::Grid {
    hdma::shapes::parse_shape(spec).expect("shape")
}

#[test]
fn the_renderers_handlers_stay_its_own() {
    let Some((device, queue)) = own_device(required_limits()) else {
        return;
    };
    let seen: Arc<Mutex<Vec<String>>> = Arc::default();
    let s = seen.clone();
    device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
        s.lock().unwrap().push(e.to_string());
    }));
    let lost = Arc::new(AtomicUsize::new(0));
    let l = lost.clone();
    device.set_device_lost_callback(move |_, _| {
        l.fetch_add(1, Ordering::SeqCst);
    });

    let ctx = Arc::new(GpuContext::from_device(device.clone(), queue.clone()).expect("context"));
    let mut gpu = GpuBackend::with_context(ctx).expect("backend");
    let grid = shape("torus:24");
    let opts = BuildOptions::default();
    let (first, _) = build(&mut gpu, &grid, &opts, &mut |_| {}).expect("first build");
    assert!(
        seen.lock().unwrap().is_empty(),
        "hdma's build reached the renderer's handler: {:?}",
        seen.lock().unwrap()
    );

    // The renderer's own mistake (MAP_READ may only go with COPY_DST), outside any scope.
    let _bad = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("the renderer's invalid buffer"),
        size: 64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let _ = device.poll(wgpu::PollType::wait_indefinitely());
    {
        let got = seen.lock().unwrap();
        assert_eq!(got.len(), 1, "the renderer's handler saw {got:?}");
        assert!(got[0].contains("invalid buffer"), "{got:?}");
    }

    // hdma's next build is not blamed for it, and gives the same tree.
    let (second, _) =
        build(&mut gpu, &grid, &opts, &mut |_| {}).expect("build after the renderer's error");
    assert_eq!(
        serde_json::to_string(&first).unwrap(),
        serde_json::to_string(&second).unwrap()
    );
    let (cpu, _) = build(&mut CpuBackend, &grid, &opts, &mut |_| {}).unwrap();
    assert_eq!(
        serde_json::to_string(&cpu).unwrap(),
        serde_json::to_string(&second).unwrap()
    );
    assert_eq!(seen.lock().unwrap().len(), 1);

    // The device-lost callback is still the renderer's.
    drop(gpu);
    device.destroy();
    let _ = device.poll(wgpu::PollType::wait_indefinitely());
    assert_eq!(
        lost.load(Ordering::SeqCst),
        1,
        "the renderer's device-lost callback"
    );
}

#[test]
fn a_device_below_the_required_limits_is_refused_naming_the_limit() {
    // No GPU needed to check the figures themselves.
    let need = required_limits();
    assert!(hdma::gpu::check_limits(&need).is_ok());
    assert!(hdma::gpu::check_limits(&wgpu::Limits::default()).is_ok());
    match hdma::gpu::check_limits(&wgpu::Limits::downlevel_defaults()) {
        Err(Error::LimitsTooLow {
            limit,
            needed,
            have,
        }) => {
            assert_eq!(limit, "max_storage_buffers_per_shader_stage");
            assert_eq!(have, 4);
            assert_eq!(needed, need.max_storage_buffers_per_shader_stage as u64);
        }
        r => panic!("expected LimitsTooLow, got {r:?}"),
    }
    let Some((device, queue)) = own_device(wgpu::Limits::downlevel_defaults()) else {
        return;
    };
    let e = GpuContext::from_device(device, queue).unwrap_err();
    assert!(matches!(e, Error::LimitsTooLow { .. }), "{e}");
    assert_eq!(
        e.to_string(),
        format!(
            "the device's limit max_storage_buffers_per_shader_stage is 4, this needs {}",
            need.max_storage_buffers_per_shader_stage
        )
    );
    // On exactly the required limits, a build runs and matches the CPU twin.
    let (device, queue) = own_device(required_limits()).unwrap();
    let ctx = Arc::new(GpuContext::from_device(device, queue).expect("context"));
    let mut gpu = GpuBackend::with_context(ctx).unwrap();
    let g = shape("balls:40");
    let opts = BuildOptions::default();
    let (a, _) = build(&mut gpu, &g, &opts, &mut |_| {}).unwrap();
    let (b, _) = build(&mut CpuBackend, &g, &opts, &mut |_| {}).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn a_medial_axis_recorded_into_the_callers_encoder_matches_the_cpu() {
    let Some(ctx) = gpu_context() else { return };
    let mut gpu = GpuBackend::with_context(ctx.clone()).unwrap();
    let (device, queue) = (ctx.device().clone(), ctx.queue().clone());
    for spec in ["ball:17", "balls:33", "ring:20"] {
        let g = shape(spec);
        for border in [Border::Background, Border::Ignore] {
            let want = match CpuBackend.medial_axis(&g, border) {
                Ok(w) => w,
                Err(Error::NoBackground) => continue,
                Err(e) => panic!("{e}"),
            };
            let f = gpu.upload(&g).unwrap();
            let mut enc = device.create_command_encoder(&Default::default());
            // The caller's own work before and after hdma's passes.
            let mine = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("caller"),
                size: 16,
                usage: wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            enc.clear_buffer(&mine, 0, None);
            let pending = gpu.encode_medial_axis(&mut enc, &f, border).unwrap();
            enc.clear_buffer(&mine, 0, None);
            let idx = queue.submit([enc.finish()]);
            let (labels, balls) = gpu.finish_medial_axis(pending, idx).unwrap();
            assert_eq!(balls, want.1, "{spec} {border:?}");
            assert_eq!(
                gpu.read_dt(&labels).unwrap(),
                CpuBackend.read_dt(&want.0).unwrap()
            );
            assert_eq!(
                gpu.read_labels(&labels).unwrap(),
                CpuBackend.read_labels(&want.0).unwrap()
            );
        }
    }
}

#[test]
fn structured_progress_counts_up_to_done_and_cancel_stops_a_build() {
    for algorithm in [
        hdma::tree::Algorithm::Tight,
        hdma::tree::Algorithm::Extended,
        hdma::tree::Algorithm::Reversible,
    ] {
        let g = shape("torus:40");
        let opts = BuildOptions {
            algorithm,
            ..Default::default()
        };
        let mut seen = Vec::new();
        let (tree, _) = build_with(
            &mut CpuBackend,
            &g,
            &opts,
            &mut |p| seen.push(p.clone()),
            None,
        )
        .unwrap();
        assert!(seen.windows(2).all(|w| w[0].fraction <= w[1].fraction));
        let last = seen.last().unwrap();
        assert_eq!((last.phase, last.fraction), (Phase::Done, 1.0));
        // A note first (what is being done), then the leaves.
        assert_eq!(seen[0].phase, Phase::Note);
        assert_eq!(
            seen.iter()
                .find(|p| p.phase != Phase::Note)
                .map(|p| p.phase),
            Some(Phase::Leaves)
        );
        // Each level report names its level counted from the finest, with its sphere count.
        let n = tree.levels.len();
        for p in seen
            .iter()
            .filter(|p| matches!(p.phase, Phase::Leaves | Phase::Pyramid | Phase::Fitting))
        {
            assert!(p.level < n, "{p:?}");
            assert_eq!(
                tree.levels[n - 1 - p.level].spheres.len(),
                p.spheres,
                "{algorithm:?} {p:?}"
            );
        }

        // Cancel from the progress callback after the leaves: Cancelled, not a tree.
        let cancel = CancelToken::new();
        let c = cancel.clone();
        let r = build_with(
            &mut CpuBackend,
            &g,
            &opts,
            &mut |p| {
                if p.phase == Phase::Leaves {
                    c.cancel()
                }
            },
            Some(&cancel),
        );
        assert!(matches!(r, Err(Error::Cancelled)), "{algorithm:?}");
    }
}

#[test]
fn a_build_on_its_own_thread_reports_and_cancels() {
    // The GPU backend moves to the build's thread and comes back.
    fn is_send<T: Send>() {}
    is_send::<GpuBackend>();
    let g = shape("balls:48");
    let job = spawn_build(CpuBackend, g.clone(), BuildOptions::default());
    let (_, r) = job.join();
    let (tree, _) = r.unwrap();
    assert!(hdma::verify::verify(&tree, &g).ok());

    let job = spawn_build(CpuBackend, shape("balls:96"), BuildOptions::default());
    job.cancel();
    let (_, r) = job.join();
    assert!(matches!(r, Err(Error::Cancelled)));

    if let Some(ctx) = gpu_context() {
        let gpu = GpuBackend::with_context(ctx).unwrap();
        let job = spawn_build(gpu, g.clone(), BuildOptions::default());
        while !job.is_finished() {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let last = job.progress().expect("a report");
        assert_eq!(last.phase, Phase::Done);
        let (mut gpu, r) = job.join();
        assert_eq!(
            serde_json::to_string(&r.unwrap().0).unwrap(),
            serde_json::to_string(&tree).unwrap()
        );
        // The backend still works after coming back.
        assert!(build(&mut gpu, &g, &Default::default(), &mut |_| {}).is_ok());
    }
}

#[test]
fn upload_without_a_context_in_world_units_with_the_callers_usages() {
    let g = shape("ellipsoid:30");
    let (tree, _) = build(&mut CpuBackend, &g, &Default::default(), &mut |_| {}).unwrap();
    let world = hdma::export::World {
        origin: [-1.5, 2.25, 1e3],
        voxel_size: 0.013,
    };
    let (plain, _) = hdma::layout::flatten(&tree).unwrap();
    let (nodes, _) = hdma::layout::flatten_in(&tree, Some(&world)).unwrap();
    assert_eq!(nodes.len(), plain.len());
    // Same structure; every f32 world sphere holds its exact world sphere (nodes are in
    // level order, ordered by parent node within a level).
    for (n, p) in nodes.iter().zip(&plain) {
        assert_eq!(
            (n.parent, n.first_child, n.child_count, n.level),
            (p.parent, p.first_child, p.child_count, p.level)
        );
    }
    let mut prev_pos: Vec<u32> = Vec::new();
    let mut k = 0usize;
    for (li, l) in tree.levels.iter().enumerate() {
        let par = |i: usize| {
            l.spheres[i]
                .parent
                .map_or(u32::MAX, |p| prev_pos[p as usize])
        };
        let mut order: Vec<usize> = (0..l.spheres.len()).collect();
        order.sort_by_key(|&i| (par(i), i));
        let mut pos = vec![0u32; l.spheres.len()];
        for &i in &order {
            let (n, s) = (&nodes[k], &l.spheres[i]);
            assert_eq!(n.level as usize, li);
            let c = world.point(&s.center);
            let d: f64 = (0..3)
                .map(|a| (n.center[a] as f64 - c[a]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(
                d + world.voxel_size * s.radius <= n.radius as f64,
                "level {li} sphere {i}: {n:?} does not hold {c:?} r {}",
                world.voxel_size * s.radius
            );
            pos[i] = k as u32;
            k += 1;
        }
        prev_pos = pos;
    }
    assert_eq!(k, nodes.len());
    let bad = hdma::export::World {
        origin: [0.0; 3],
        voxel_size: -1.0,
    };
    assert!(hdma::layout::flatten_in(&tree, Some(&bad)).is_err());

    let Some((device, queue)) = own_device(required_limits()) else {
        return;
    };
    let opts = UploadOptions::default()
        .with_usage(wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_SRC)
        .with_world(world);
    let up = upload_to(&device, &tree, &opts).unwrap();
    assert_eq!(up.nodes, nodes);
    assert!(up
        .buffers
        .nodes
        .usage()
        .contains(wgpu::BufferUsages::VERTEX));
    // Read the node buffer back: the bytes of the host copy.
    let bytes = read_back(&device, &queue, &up.buffers.nodes);
    assert_eq!(
        &bytes[..std::mem::size_of_val(nodes.as_slice())],
        bytemuck::cast_slice::<_, u8>(&nodes)
    );
}

#[test]
fn a_field_of_another_device_is_refused_before_anything_is_recorded() {
    let Some((d1, q1)) = own_device(required_limits()) else {
        return;
    };
    let (d2, q2) = own_device(required_limits()).unwrap();
    let seen: Arc<Mutex<Vec<String>>> = Arc::default();
    let s = seen.clone();
    d1.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
        s.lock().unwrap().push(e.to_string())
    }));
    let mut gpu1 = GpuBackend::with_context(Arc::new(
        GpuContext::from_device(d1.clone(), q1.clone()).unwrap(),
    ))
    .unwrap();
    let mut gpu2 =
        GpuBackend::with_context(Arc::new(GpuContext::from_device(d2, q2).unwrap())).unwrap();
    let g = shape("ball:12");
    let field2 = gpu2.upload(&g).unwrap();
    for r in [
        gpu1.medial_axis(&field2, Border::Background).map(|_| ()),
        gpu1.download(&field2).map(|_| ()),
        gpu1.or_reduce(&field2, 2).map(|_| ()),
    ] {
        match r {
            Err(Error::Invalid(m)) => assert!(m.contains("another device"), "{m}"),
            r => panic!("expected a refusal, got {r:?}"),
        }
    }
    let mut enc = d1.create_command_encoder(&Default::default());
    let mine = d1.create_buffer(&wgpu::BufferDescriptor {
        label: Some("caller"),
        size: 16,
        usage: wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    enc.clear_buffer(&mine, 0, None);
    assert!(matches!(
        gpu1.encode_medial_axis(&mut enc, &field2, Border::Background),
        Err(Error::Invalid(_))
    ));
    // The caller's encoder is untouched: it finishes and submits cleanly.
    q1.submit([enc.finish()]);
    let _ = d1.poll(wgpu::PollType::wait_indefinitely());
    assert!(
        seen.lock().unwrap().is_empty(),
        "{:?}",
        seen.lock().unwrap()
    );
}

#[test]
fn finishing_a_medial_axis_whose_commands_never_ran_is_an_error() {
    let Some(ctx) = gpu_context() else { return };
    let mut gpu = GpuBackend::with_context(ctx.clone()).unwrap();
    let g = shape("balls:24");
    let f = gpu.upload(&g).unwrap();
    let device = ctx.device();
    // Dropped encoder, another submission's index.
    let mut enc = device.create_command_encoder(&Default::default());
    let p = gpu
        .encode_medial_axis(&mut enc, &f, Border::Background)
        .unwrap();
    drop(enc);
    let idx = ctx.queue().submit([]);
    match gpu.finish_medial_axis(p, idx) {
        Err(Error::Invalid(m)) => assert!(m.contains("submit the encoder"), "{m}"),
        r => panic!("expected an error, got {:?}", r.map(|x| x.1.len())),
    }
    // Submitted only after the finish: refused too; the next proper round works.
    let mut enc = device.create_command_encoder(&Default::default());
    let p = gpu
        .encode_medial_axis(&mut enc, &f, Border::Background)
        .unwrap();
    let idx = ctx.queue().submit([]);
    assert!(gpu.finish_medial_axis(p, idx).is_err());
    ctx.queue().submit([enc.finish()]);
    let mut enc = device.create_command_encoder(&Default::default());
    let p = gpu
        .encode_medial_axis(&mut enc, &f, Border::Background)
        .unwrap();
    let idx = ctx.queue().submit([enc.finish()]);
    let (_, balls) = gpu.finish_medial_axis(p, idx).unwrap();
    assert_eq!(
        balls,
        CpuBackend.medial_axis(&g, Border::Background).unwrap().1
    );
}

#[test]
fn a_lost_borrowed_device_is_device_lost() {
    let Some((device, queue)) = own_device(required_limits()) else {
        return;
    };
    let ctx = Arc::new(GpuContext::from_device(device.clone(), queue.clone()).unwrap());
    let mut gpu = GpuBackend::with_context(ctx).unwrap();
    let g = shape("torus:24");
    assert!(build(&mut gpu, &g, &Default::default(), &mut |_| {}).is_ok());
    device.destroy();
    let e = build(&mut gpu, &g, &Default::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(e, Error::DeviceLost { .. }), "{e}");
    let e = GpuContext::from_device(device, queue).unwrap_err();
    assert!(matches!(e, Error::DeviceLost { .. }), "{e}");
}

#[test]
fn the_limits_check_names_every_limit_the_kernels_use() {
    let need = required_limits();
    let cases: [(&str, wgpu::Limits); 4] = [
        (
            "max_bindings_per_bind_group",
            wgpu::Limits {
                max_bindings_per_bind_group: 4,
                ..need.clone()
            },
        ),
        (
            "max_uniform_buffer_binding_size",
            wgpu::Limits {
                max_uniform_buffer_binding_size: 16,
                ..need.clone()
            },
        ),
        (
            "max_storage_buffer_binding_size",
            wgpu::Limits {
                max_storage_buffer_binding_size: 256,
                ..need.clone()
            },
        ),
        (
            "max_compute_workgroup_size_x",
            wgpu::Limits {
                max_compute_workgroup_size_x: 16,
                ..need.clone()
            },
        ),
    ];
    for (name, lim) in cases {
        match hdma::gpu::check_limits(&lim) {
            Err(Error::LimitsTooLow { limit, .. }) => assert_eq!(limit, name),
            r => panic!("{name}: {r:?}"),
        }
    }
}

#[test]
fn upload_takes_exactly_the_callers_usages_and_refuses_infinite_world_units() {
    let g = shape("ball:10");
    let (tree, _) = build(&mut CpuBackend, &g, &Default::default(), &mut |_| {}).unwrap();
    let huge = hdma::export::World {
        origin: [0.0; 3],
        voxel_size: 1e300,
    };
    assert!(matches!(
        hdma::layout::flatten_in(&tree, Some(&huge)),
        Err(Error::Invalid(_))
    ));
    let Some((device, queue)) = own_device(required_limits()) else {
        return;
    };
    let usage = wgpu::BufferUsages::MAP_WRITE | wgpu::BufferUsages::COPY_SRC;
    let up = upload_to(&device, &tree, &UploadOptions::default().with_usage(usage)).unwrap();
    assert_eq!(up.buffers.nodes.usage(), usage);
    // Ready without any submission: copy it out and compare.
    let bytes = read_back(&device, &queue, &up.buffers.nodes);
    assert_eq!(bytes, bytemuck::cast_slice::<_, u8>(&up.nodes));
}
