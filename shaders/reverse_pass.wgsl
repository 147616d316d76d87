// Reverse EDT / resampled error pass along one axis: out(k) = min_j (qs·k − ps·j − po)² + inp(j)
// along each line; input extents din, output extents dout (equal except along the axis).
// One thread per output line. Twin of src/cpu/reverse.rs::reverse_pass.
// Bindings: src (i32, read), dst (i32, write; holds the stack).

var<private> LI: Line;
var<private> LO: Line;

fn site_g(j: u32) -> i32 {
    return src_ld(LI.base + j * LI.stride);
}

fn line_ld(k: u32) -> i32 {
    return dst_ld(LO.base + k * LO.stride);
}

fn line_st(k: u32, v: i32) {
    dst_st(LO.base + k * LO.stride, v);
}

fn emit(k: u32, s: i32, v: i32) {
    dst_st(LO.base + k * LO.stride, v);
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let l = thread_id(wg, nwg, li);
    if (l >= P.threads) {
        return;
    }
    LI = line_of(P.din, P.axis, l);
    LO = line_of(P.dout, P.axis, l);
    envelope_line(Scale(P.qs, P.ps, P.po), P.din[P.axis], P.dout[P.axis]);
}
