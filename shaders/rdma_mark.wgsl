// RDMA marking: the site of every voxel that lies strictly inside its site's ball is marked;
// `count` receives the number of distinct marked sites. One thread per voxel.
// Twin of src/cpu/rdma.rs::rdma_mark.
// Bindings: val (i32, read), lab (u32, read), mark (atomic u32), count (atomic u32, 1 element).

@compute @workgroup_size(64)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = thread_id(wg, nwg, li);
    if (p >= P.threads) {
        return;
    }
    let l = lab_ld(p);
    if (val_ld(p) < 0 && l != NONE) {
        if (mark_xchg(l, 1u) == 0u) {
            atomicAdd(&count[0], 1u);
        }
    }
}
