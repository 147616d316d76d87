// Shared prelude: prepended by src/gpu/kernels.rs to every volume kernel (WGSL has no
// includes), after the generated one (src/gpu/wgsl.rs: `WG`, `thread_id`, the uniform
// `Params` at binding 0 as `P`, the RDMA-marks structs). The storage bindings and their
// accessors (`name_ld`, `name_st`, ...) are generated there too, so that a buffer may be split
// into several bindings (chunks) on devices whose largest storage binding is smaller than the
// volume.

const INF: i32 = 2147483647;
const NONE: u32 = 4294967295u;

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
