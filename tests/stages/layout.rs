//! The flat GPU layout of a tree: the Rust and WGSL structs agree (naga's layout), children
//! are contiguous, f32 spheres contain the f64 ones, and a WGSL kernel reading the buffers
//! finds every child inside its parent.
use crate::common;
use hdma::backend::CpuBackend;
use hdma::layout::{flatten, upload, LevelRange, Node, NODE_WGSL};
use hdma::tree::{build, BuildOptions};
use std::mem::{offset_of, size_of};

fn tree() -> hdma::tree::SphereTree {
    let grid = hdma::shapes::parse_shape("torus:40").unwrap();
    build(
        &mut CpuBackend,
        &grid,
        &BuildOptions {
            // The kernel checks that every node lies inside its parent (G2).
            algorithm: hdma::tree::Algorithm::Extended,
            ..Default::default()
        },
        &mut |_| {},
    )
    .unwrap()
    .0
}

#[test]
fn rust_and_wgsl_layouts_agree() {
    let src = format!("{NODE_WGSL}\n@group(0) @binding(0) var<storage, read> nodes: array<Node>;\n@group(0) @binding(1) var<storage, read> levels: array<LevelRange>;\n@compute @workgroup_size(1) fn main() {{ let n = nodes[0]; let l = levels[0]; }}\n");
    let module = naga::front::wgsl::parse_str(&src).unwrap();
    let mut checked = 0;
    for (_, ty) in module.types.iter() {
        if let naga::TypeInner::Struct { members, span } = &ty.inner {
            let name = ty.name.as_deref().unwrap_or("");
            let rust: Vec<(&str, usize)> = match name {
                "Node" => vec![
                    ("center", offset_of!(Node, center)),
                    ("radius", offset_of!(Node, radius)),
                    ("first_child", offset_of!(Node, first_child)),
                    ("child_count", offset_of!(Node, child_count)),
                    ("parent", offset_of!(Node, parent)),
                    ("level", offset_of!(Node, level)),
                ],
                "LevelRange" => vec![
                    ("first", offset_of!(LevelRange, first)),
                    ("count", offset_of!(LevelRange, count)),
                ],
                _ => continue,
            };
            let size = if name == "Node" {
                size_of::<Node>()
            } else {
                size_of::<LevelRange>()
            };
            assert_eq!(*span as usize, size, "{name}: size");
            assert_eq!(members.len(), rust.len(), "{name}: members");
            for (m, (rname, off)) in members.iter().zip(rust) {
                assert_eq!(m.name.as_deref(), Some(rname), "{name}: member order");
                assert_eq!(m.offset as usize, off, "{name}.{rname}: offset");
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 2);
}

#[test]
fn flat_tree_is_consistent_and_conservative() {
    let t = tree();
    let (nodes, levels) = flatten(&t).unwrap();
    assert_eq!(levels.len(), t.levels.len());
    assert_eq!(
        nodes.len(),
        t.levels.iter().map(|l| l.spheres.len()).sum::<usize>()
    );
    for (li, r) in levels.iter().enumerate() {
        for i in r.first..r.first + r.count {
            let n = &nodes[i as usize];
            assert_eq!(n.level as usize, li);
            for c in n.first_child..n.first_child + n.child_count {
                assert_eq!(
                    nodes[c as usize].parent, i,
                    "children contiguous and pointing back"
                );
            }
        }
    }
    // Every sphere of the tree has an f32 node that contains it.
    for (l, r) in t.levels.iter().zip(&levels) {
        let mut found = 0;
        for s in &l.spheres {
            let hit = nodes[r.first as usize..(r.first + r.count) as usize]
                .iter()
                .any(|n| {
                    let d: f64 = (0..3)
                        .map(|a| (n.center[a] as f64 - s.center[a]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    d + s.radius <= n.radius as f64 && (n.radius as f64 - s.radius) < 1e-3
                });
            found += hit as usize;
        }
        assert_eq!(found, l.spheres.len());
    }
}

const CHECK: &str = "
@group(0) @binding(0) var<storage, read> nodes: array<Node>;
@group(0) @binding(1) var<storage, read> levels: array<LevelRange>;
@group(0) @binding(2) var<storage, read_write> flags: array<u32>;
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if (i >= arrayLength(&nodes)) { return; }
    let n = nodes[i];
    var ok = 1u;
    if (n.parent != 0xffffffffu) {
        let p = nodes[n.parent];
        if (length(n.center - p.center) + n.radius > p.radius * 1.0001 + 1e-3) { ok = 0u; }
        if (n.level != p.level + 1u) { ok = 0u; }
        let r = levels[n.level];
        if (i < r.first || i >= r.first + r.count) { ok = 0u; }
    }
    flags[i] = ok;
}
";

#[test]
fn a_wgsl_kernel_reads_the_flat_tree() {
    let Some(ctx) = common::gpu_context() else {
        return;
    };
    let t = tree();
    let (bufs, nodes, _) = upload(&ctx, &t).unwrap();
    let dev = ctx.device();
    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("layout check"),
        source: wgpu::ShaderSource::Wgsl(format!("{NODE_WGSL}{CHECK}").into()),
    });
    let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("layout check"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let size = 4 * nodes.len() as u64;
    let flags = dev.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let staging = dev.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: bufs.nodes.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: bufs.levels.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: flags.as_entire_binding(),
            },
        ],
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(bufs.node_count.div_ceil(64), 1, 1);
    }
    enc.copy_buffer_to_buffer(&flags, 0, &staging, 0, size);
    ctx.queue().submit([enc.finish()]);
    staging.map_async(wgpu::MapMode::Read, .., |r| r.unwrap());
    dev.poll(wgpu::PollType::Wait {
        submission_index: None,
        timeout: None,
    })
    .unwrap();
    let data = staging.get_mapped_range(..).unwrap();
    let flags: Vec<u32> = bytemuck::cast_slice(&data).to_vec();
    assert_eq!(flags.len(), nodes.len());
    assert!(
        flags.iter().all(|&f| f == 1),
        "{} nodes fail the kernel's check",
        flags.iter().filter(|&&f| f != 1).count()
    );
}
