//! Draws one level of an uploaded sphere-tree as instanced sphere impostors with a plain
//! render pipeline on the caller's device: the node buffer (uploaded with `VERTEX` usage) is
//! the per-instance vertex buffer, and a level is the instance range
//! `levels[k].first .. levels[k].first + levels[k].count`. Each instance is a camera-facing
//! quad; the fragment shader keeps the pixels inside the sphere's disk and writes the depth of
//! the sphere's front point, so overlapping spheres hide each other exactly.
//!
//! Shared by `examples/instanced/main.rs` and the test that checks its picture
//! (`tests/stages/instanced.rs`).
use glam::Vec3;
use hdma::layout::{LevelRange, Node};

/// What the fragment shader writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shading {
    /// Lambert-shaded, one colour per sphere.
    Lit,
    /// The node index + 1 in the red, green and blue bytes (0 = no sphere): for tests.
    Id,
}

/// An orthographic camera: looks along `forward` at `center`; the image spans `± half`
/// along `right` and `up`.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub center: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    pub half: f32,
    /// Distance from the image plane (through `eye`) to the far plane.
    pub depth: f32,
}

impl Camera {
    /// A camera looking along `dir` that frames every sphere of `nodes`.
    pub fn framing(nodes: &[Node], dir: Vec3) -> Camera {
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        for n in nodes {
            let c = Vec3::from(n.center);
            lo = lo.min(c - n.radius);
            hi = hi.max(c + n.radius);
        }
        let center = (lo + hi) * 0.5;
        let reach = nodes
            .iter()
            .map(|n| (Vec3::from(n.center) - center).length() + n.radius)
            .fold(0.0f32, f32::max)
            .max(1e-3);
        let forward = dir.normalize();
        let helper = if forward.y.abs() > 0.9 {
            Vec3::X
        } else {
            Vec3::Y
        };
        let right = forward.cross(helper).normalize();
        let up = right.cross(forward);
        Camera {
            center,
            forward,
            right,
            up,
            half: reach * 1.05,
            depth: reach * 4.0,
        }
    }

    /// The camera's position: on the near plane, behind every sphere.
    pub fn eye(&self) -> Vec3 {
        self.center - self.forward * (self.depth * 0.5)
    }

    /// The world point on the image plane under the centre of pixel `(x, y)` of a
    /// `w × h` image (rows top to bottom).
    #[allow(dead_code)] // the picture test casts rays through it
    pub fn pixel(&self, x: u32, y: u32, w: u32, h: u32) -> Vec3 {
        let aspect = w as f32 / h as f32;
        let nx = ((x as f32 + 0.5) / w as f32 * 2.0 - 1.0) * self.half * aspect;
        let ny = (1.0 - (y as f32 + 0.5) / h as f32 * 2.0) * self.half;
        self.eye() + self.right * nx + self.up * ny
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Uniforms {
    eye: [f32; 4],
    forward: [f32; 4],
    right: [f32; 4],
    up: [f32; 4],
    /// half extent (y), aspect, depth range, shading (0 lit, 1 id)
    misc: [f32; 4],
}

const SHADER: &str = r#"
struct U { eye: vec4<f32>, forward: vec4<f32>, right: vec4<f32>, up: vec4<f32>, misc: vec4<f32> }
@group(0) @binding(0) var<uniform> u: U;

struct V {
    @builtin(position) pos: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) @interpolate(flat) center: vec3<f32>,
    @location(2) @interpolate(flat) radius: f32,
    @location(3) @interpolate(flat) id: u32,
}

@vertex
fn vs(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32,
      @location(0) center: vec3<f32>, @location(1) radius: f32) -> V {
    // Two triangles over [-1, 1]², a little larger so the disk's edge pixels are inside.
    var corners = array<vec2<f32>, 6>(vec2(-1.0, -1.0), vec2(1.0, -1.0), vec2(1.0, 1.0),
                                      vec2(-1.0, -1.0), vec2(1.0, 1.0), vec2(-1.0, 1.0));
    let uv = corners[vi] * 1.02;
    let p = center + (u.right.xyz * uv.x + u.up.xyz * uv.y) * radius;
    let rel = p - u.eye.xyz;
    let half = u.misc.x;
    let aspect = u.misc.y;
    var out: V;
    out.pos = vec4(dot(rel, u.right.xyz) / (half * aspect), dot(rel, u.up.xyz) / half, 0.5, 1.0);
    out.uv = uv;
    out.center = center;
    out.radius = radius;
    out.id = ii;
    return out;
}

struct F { @location(0) color: vec4<f32>, @builtin(frag_depth) depth: f32 }

@fragment
fn fs(v: V) -> F {
    let r2 = dot(v.uv, v.uv);
    if (r2 > 1.0) { discard; }
    let h = sqrt(1.0 - r2);
    let t = dot(v.center - u.eye.xyz, u.forward.xyz) - v.radius * h;
    var out: F;
    out.depth = clamp(t / u.misc.z, 0.0, 1.0);
    if (u.misc.w > 0.5) {
        let k = v.id + 1u;
        out.color = vec4(f32(k & 255u), f32((k >> 8u) & 255u), f32((k >> 16u) & 255u), 255.0) / 255.0;
    } else {
        let n = u.right.xyz * v.uv.x + u.up.xyz * v.uv.y - u.forward.xyz * h;
        let light = normalize(vec3(0.4, 0.8, 0.45) - u.forward.xyz);
        let shade = 0.25 + 0.75 * max(dot(n, light), 0.0);
        // A colour per sphere from its index.
        let a = f32((v.id * 2654435761u) >> 8u) / 16777216.0;
        let base = 0.55 + 0.45 * cos(6.2831853 * (vec3(a) + vec3(0.0, 0.33, 0.67)));
        out.color = vec4(base * shade, 1.0);
    }
    return out;
}
"#;

/// Draws `level` (its range in the node buffer) into a fresh `width × height` RGBA8 image
/// and reads it back (rows top to bottom). `nodes` must have been uploaded with
/// `wgpu::BufferUsages::VERTEX`.
#[allow(clippy::too_many_arguments)]
pub fn draw_level(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    nodes: &wgpu::Buffer,
    level: LevelRange,
    cam: &Camera,
    width: u32,
    height: u32,
    shading: Shading,
) -> Vec<u8> {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("instanced spheres"),
        source: wgpu::ShaderSource::Wgsl(SHADER.into()),
    });
    let uniforms = Uniforms {
        eye: cam.eye().extend(0.0).into(),
        forward: cam.forward.extend(0.0).into(),
        right: cam.right.extend(0.0).into(),
        up: cam.up.extend(0.0).into(),
        misc: [
            cam.half,
            width as f32 / height as f32,
            cam.depth,
            (shading == Shading::Id) as u32 as f32,
        ],
    };
    let ubuf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("camera"),
        size: std::mem::size_of::<Uniforms>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&ubuf, 0, bytemuck::bytes_of(&uniforms));
    let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: None,
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    });
    let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &bgl,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: ubuf.as_entire_binding(),
        }],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: None,
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    let format = wgpu::TextureFormat::Rgba8Unorm;
    let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("instanced spheres"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            // hdma's `Node` (32 bytes): centre at 0, radius at 12, one per instance.
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Node>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &[
                    wgpu::VertexAttribute {
                        format: wgpu::VertexFormat::Float32x3,
                        offset: 0,
                        shader_location: 0,
                    },
                    wgpu::VertexAttribute {
                        format: wgpu::VertexFormat::Float32,
                        offset: 12,
                        shader_location: 1,
                    },
                ],
            })],
        },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil: Some(wgpu::DepthStencilState {
            format: wgpu::TextureFormat::Depth32Float,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs"),
            compilation_options: Default::default(),
            targets: &[Some(format.into())],
        }),
        multiview_mask: None,
        cache: None,
    });
    let size = wgpu::Extent3d {
        width,
        height,
        depth_or_array_layers: 1,
    };
    let target = |format, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: None,
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let color = target(
        format,
        wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
    );
    let depth = target(
        wgpu::TextureFormat::Depth32Float,
        wgpu::TextureUsages::RENDER_ATTACHMENT,
    );
    let cv = color.create_view(&Default::default());
    let dv = depth.create_view(&Default::default());
    let row = (width * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("picture"),
        size: (row * height) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = device.create_command_encoder(&Default::default());
    {
        let clear = match shading {
            Shading::Lit => wgpu::Color {
                r: 0.11,
                g: 0.12,
                b: 0.15,
                a: 1.0,
            },
            Shading::Id => wgpu::Color::BLACK,
        };
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("spheres"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &cv,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(clear),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &dv,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.set_vertex_buffer(0, nodes.slice(..));
        // The level is an instance range of the node buffer: no copy, no index buffer.
        pass.draw(0..6, level.first..level.first + level.count);
    }
    enc.copy_texture_to_buffer(
        color.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &out,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: Some(height),
            },
        },
        size,
    );
    queue.submit([enc.finish()]);
    out.map_async(wgpu::MapMode::Read, .., |r| r.expect("map the picture"));
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .expect("poll");
    let mapped = out.get_mapped_range(..).expect("mapped picture");
    let mut rgba = Vec::with_capacity((width * height * 4) as usize);
    for y in 0..height as usize {
        let start = y * row as usize;
        rgba.extend_from_slice(&mapped[start..start + width as usize * 4]);
    }
    rgba
}
