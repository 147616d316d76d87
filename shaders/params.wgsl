// Shared prelude: prepended by src/gpu/kernels.rs to every kernel (WGSL has no includes).
// The storage bindings and their accessors (`name_ld`, `name_st`, ...) are generated there
// too, so that a buffer may be split into several bindings (chunks) on devices whose largest
// storage binding is smaller than the volume. Binding 0 is always these parameters.

struct Params {
    // Input extents (x, y, z, unused).
    din: vec4<u32>,
    // Output extents.
    dout: vec4<u32>,
    // Pass axis.
    axis: u32,
    // 0 = border background, 1 = border ignore.
    border: u32,
    // First power pass (sites from DT²).
    first: u32,
    // OR reduction factor.
    factor: u32,
    // Resampling scale: query k at qs·k, site j at ps·j + po.
    qs: i32,
    ps: i32,
    po: i32,
    // Number of threads doing work; the others return at once.
    threads: u32,
    // A count (sites, points) or a value (fill).
    count: u32,
    // Last power pass: also mark the RDMA (power_pass.wgsl).
    mark: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;

const INF: i32 = 2147483647;
const NONE: u32 = 4294967295u;
const WG: u32 = 64u;

// Linear thread index over a 2-D grid of workgroups (x up to 65535).
fn thread_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + li;
}

struct Line {
    base: u32,
    stride: u32,
}

// Line number `l` along `axis` in a grid of extents `d`, as envelope.rs::line_of.
fn line_of(d: vec4<u32>, axis: u32, l: u32) -> Line {
    if (axis == 0u) {
        return Line(l * d.x, 1u);
    }
    if (axis == 1u) {
        let x = l % d.x;
        let z = l / d.x;
        return Line(x + d.x * d.y * z, d.x);
    }
    return Line(l, d.x * d.y);
}
