// RDMA compaction, when the list filled by the last power pass overflowed: every marked site
// (bit i of `rdma.words`, see power_pass.wgsl) is appended as (index, dt) to `list` at a
// slot taken from `cursor`; the host sorts the list by index, which gives the CPU order.
// One thread per voxel. Twin of the bit scan in src/cpu/power.rs::power_labels_rdma.
// Bindings: rdma (RdmaMarksRead), dt (i32, read), list (u32 pairs, write), cursor (atomic u32).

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
    if ((rdma.words[i >> 5u] & (1u << (i & 31u))) != 0u) {
        let slot = atomicAdd(&cursor[0], 1u);
        if (slot < P.list_cap) {
            list[2u * slot] = i;
            list[2u * slot + 1u] = bitcast<u32>(dt_ld(i));
        }
    }
}
