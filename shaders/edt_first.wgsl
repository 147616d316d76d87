// Squared EDT, first pass (along x): squared distance to the nearest background voxel of the
// line. One thread per line. Twin of src/cpu/edt.rs::edt_first; the forward distances are kept
// in the output line (the CPU keeps them in a scratch vector).
// Bindings: field (occupancy, 1 bit per voxel: bit p & 31 of word p >> 5; read), dst (i32,
// write).

fn field_bit(p: u32) -> u32 {
    return (field_ld(p >> 5u) >> (p & 31u)) & 1u;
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
    let n = P.din.x;
    let base = l * n;
    // Forward: distance to the last background voxel on the left (position -1 counts in
    // background mode).
    var last: i32 = select(INF, -1, P.border == 0u);
    for (var i: u32 = 0u; i < n; i = i + 1u) {
        let p = base + i;
        var fw: i32 = INF;
        if (field_bit(p) == 0u) {
            last = i32(i);
            fw = 0;
        } else if (last != INF) {
            fw = i32(i) - last;
        }
        dst_st(p, fw);
    }
    last = select(INF, i32(n), P.border == 0u);
    for (var ii: u32 = n; ii > 0u; ii = ii - 1u) {
        let i = ii - 1u;
        let p = base + i;
        if (field_bit(p) == 0u) {
            last = i32(i);
        }
        var dist = dst_ld(p);
        if (last != INF) {
            dist = min(dist, last - i32(i));
        }
        var v = INF;
        if (dist != INF) {
            v = dist * dist;
        }
        dst_st(p, v);
    }
}
