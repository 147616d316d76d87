// Power labeling, one separable pass. In the first pass the sites are the voxels with dt > 0,
// valued -dt and labelled by their linear index; later passes take the previous pass's
// (val_in, lab_in). One thread per line. Twin of src/cpu/power.rs::power_pass.
// Bindings: dt (i32, read), val_in (i32, read), lab_in (u32, read), val_out (i32, write; holds
// the stack), lab_out (u32, write).

var<private> L: Line;

fn site_g(j: u32) -> i32 {
    let p = L.base + j * L.stride;
    if (P.first != 0u) {
        let d = dt_ld(p);
        if (d > 0) {
            return -d;
        }
        return INF;
    }
    return val_in_ld(p);
}

fn line_ld(k: u32) -> i32 {
    return val_out_ld(L.base + k * L.stride);
}

fn line_st(k: u32, v: i32) {
    val_out_st(L.base + k * L.stride, v);
}

fn emit(k: u32, s: i32, v: i32) {
    let p = L.base + k * L.stride;
    val_out_st(p, v);
    var label: u32 = NONE;
    if (s >= 0) {
        let ps = L.base + u32(s) * L.stride;
        if (P.first != 0u) {
            label = ps;
        } else {
            label = lab_in_ld(ps);
        }
    }
    lab_out_st(p, label);
}

@compute @workgroup_size(64)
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
