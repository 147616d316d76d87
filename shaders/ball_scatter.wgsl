// Initial values of the reverse transform: `fill` sets every voxel to P.fill (INF), then `main` puts atomicMin(-W) at each site (the largest weight wins when
// several share a voxel). One thread per voxel / per site. Twin of
// src/cpu/reverse.rs::ball_scatter.
// Bindings: sites ((index, weight) u32 pairs, read; P.threads sites), dst (atomic i32).

@compute @workgroup_size(WG)
fn fill(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = thread_id(wg, nwg, li);
    if (i >= P.threads) {
        return;
    }
    dst_store(i, P.fill);
}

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
    let index = sites[2u * i];
    let w = bitcast<i32>(sites[2u * i + 1u]);
    dst_min(index, -w);
}
