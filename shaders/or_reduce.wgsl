// OR pyramid: coarse voxel v is inside iff any voxel of its factor^d block of the fine grid is.
// One thread per coarse voxel. Twin of src/cpu/or_reduce.rs::or_reduce.
// Bindings: fine (u32, read; extents din), coarse (u32, write; extents dout).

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
    let c = P.dout;
    let d = P.din;
    let f = P.factor;
    let v = vec3<u32>(i % c.x, (i / c.x) % c.y, i / (c.x * c.y));
    let lo = v * f;
    let hi = min(lo + vec3<u32>(f), d.xyz);
    var any: u32 = 0u;
    for (var z: u32 = lo.z; z < hi.z && any == 0u; z = z + 1u) {
        for (var y: u32 = lo.y; y < hi.y && any == 0u; y = y + 1u) {
            for (var x: u32 = lo.x; x < hi.x; x = x + 1u) {
                if (fine_ld(x + d.x * (y + d.y * z)) != 0u) {
                    any = 1u;
                    break;
                }
            }
        }
    }
    coarse_st(i, any);
}
