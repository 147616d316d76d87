// Power labeling, one separable pass. In the first pass the sites are the voxels with dt > 0,
// valued -dt and labelled by their linear index; later passes take the previous pass's
// (val_in, lab_in). One thread per line. Twin of src/cpu/power.rs::power_pass.
// With P.mark (the last pass) it also marks the RDMA, as rdma_mark fused: every site labelling
// a voxel of negative power gets its bit in `rdma` (RdmaMarks, generated from the Rust
// RdmaHeader: `marked` counts the marked sites; words 0 .. bit_words: the bits; then up to
// list_cap (index, dt) pairs, appended by the thread that set the bit; the host sorts them).
// Twin of src/cpu/power.rs::power_pass_marking.
// Bindings: dt (i32, read), val_in (i32, read), lab_in (u32, read), val_out (i32, write; holds
// the stack), lab_out (u32, write), rdma (RdmaMarks).

var<private> L: Line;
// The label of site LS (the last one emitted), looked up again only when the site changes
// (the envelope emits each site for a run of consecutive queries).
var<private> LS: i32 = -1;
var<private> LL: u32 = 4294967295u;
// The label this line marked last: not tested again until another one is marked.
var<private> LM: u32 = 4294967295u;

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
    if (s != LS) {
        LS = s;
        LL = NONE;
        if (s >= 0) {
            let ps = L.base + u32(s) * L.stride;
            if (P.first != 0u) {
                LL = ps;
            } else {
                LL = lab_in_ld(ps);
            }
        }
    }
    let label = LL;
    lab_out_st(p, label);
    if (P.mark != 0u && v < 0 && label != NONE && label != LM) {
        LM = label;
        let wi = label >> 5u;
        let bit = 1u << (label & 31u);
        if ((atomicLoad(&rdma.words[wi]) & bit) == 0u) {
            let old = atomicOr(&rdma.words[wi], bit);
            if ((old & bit) == 0u) {
                let slot = atomicAdd(&rdma.marked, 1u);
                if (slot < rdma.list_cap) {
                    let o = rdma.bit_words + 2u * slot;
                    atomicStore(&rdma.words[o], label);
                    atomicStore(&rdma.words[o + 1u], bitcast<u32>(dt_ld(label)));
                }
            }
        }
    }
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
