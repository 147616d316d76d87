// Hamming counts of the union `val < 0` against the object: counts[0] = inside but not object
// (extra), counts[1] = object but not inside (missed). Counted per workgroup, then one global
// atomic per workgroup. One thread per voxel. Twin of src/cpu/reverse.rs::hamming.
// Bindings: val (i32, read), object (u32, read), counts (atomic u32, 2 elements).

var<workgroup> w_extra: atomic<u32>;
var<workgroup> w_missed: atomic<u32>;

@compute @workgroup_size(64)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = thread_id(wg, nwg, li);
    if (li == 0u) {
        atomicStore(&w_extra, 0u);
        atomicStore(&w_missed, 0u);
    }
    workgroupBarrier();
    if (i < P.threads) {
        let inside = val_ld(i) < 0;
        let o = object_ld(i) != 0u;
        if (inside && !o) {
            atomicAdd(&w_extra, 1u);
        }
        if (!inside && o) {
            atomicAdd(&w_missed, 1u);
        }
    }
    workgroupBarrier();
    if (li == 0u) {
        let e = atomicLoad(&w_extra);
        let m = atomicLoad(&w_missed);
        if (e != 0u) {
            atomicAdd(&counts[0], e);
        }
        if (m != 0u) {
            atomicAdd(&counts[1], m);
        }
    }
}
