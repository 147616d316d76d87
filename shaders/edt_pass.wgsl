// Squared EDT, passes along y and z: lower envelope of the parabolas of the previous pass,
// and in background mode also the squared distance to the two ends of the line. One thread
// per line. Twin of src/cpu/edt.rs::edt_pass.
// Bindings: src (i32, read), dst (i32, write; holds the stack).

var<private> L: Line;

fn site_g(j: u32) -> i32 {
    return src_ld(L.base + j * L.stride);
}

fn line_ld(k: u32) -> i32 {
    return dst_ld(L.base + k * L.stride);
}

fn line_st(k: u32, v: i32) {
    dst_st(L.base + k * L.stride, v);
}

fn emit(k: u32, s: i32, v: i32) {
    var r = v;
    if (P.border == 0u) {
        let kk = i32(k);
        let e = min(kk + 1, i32(P.din[P.axis]) - kk);
        r = min(r, e * e);
    }
    dst_st(L.base + k * L.stride, r);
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
    L = line_of(P.din, P.axis, l);
    let n = P.din[P.axis];
    envelope_line(Scale(1, 1, 0), n, n);
}
