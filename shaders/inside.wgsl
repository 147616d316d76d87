// Inside test of the reverse transform: 1 where the value is negative. One thread per voxel.
// Twin of src/cpu/reverse.rs::inside.
// Bindings: val (i32, read), dst (u32, write).

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = thread_id(wg, nwg, li);
    if (i >= P.threads) {
        return;
    }
    dst_st(i, select(0u, 1u, val_ld(i) < 0));
}
