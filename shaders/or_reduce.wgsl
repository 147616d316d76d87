// OR pyramid: coarse voxel v is inside iff any voxel of its factor^d block of the fine grid is.
// Both fields hold 1 bit per voxel (bit i & 31 of word i >> 5). One thread per coarse word
// (32 coarse voxels). Twin of src/cpu/or_reduce.rs::or_reduce.
// Bindings: fine (bits, read; extents din), coarse (bits, write; extents dout).

fn fine_bit(p: u32) -> u32 {
    return (fine_ld(p >> 5u) >> (p & 31u)) & 1u;
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let w = thread_id(wg, nwg, li);
    if (w >= P.threads) {
        return;
    }
    let c = P.dout;
    let d = P.din;
    let f = P.factor;
    let nc = c.x * c.y * c.z;
    var word: u32 = 0u;
    for (var b: u32 = 0u; b < 32u; b = b + 1u) {
        let i = 32u * w + b;
        if (i >= nc) {
            break;
        }
        let v = vec3<u32>(i % c.x, (i / c.x) % c.y, i / (c.x * c.y));
        let lo = v * f;
        let hi = min(lo + vec3<u32>(f), d.xyz);
        var any: u32 = 0u;
        for (var z: u32 = lo.z; z < hi.z && any == 0u; z = z + 1u) {
            for (var y: u32 = lo.y; y < hi.y && any == 0u; y = y + 1u) {
                for (var x: u32 = lo.x; x < hi.x; x = x + 1u) {
                    if (fine_bit(x + d.x * (y + d.y * z)) != 0u) {
                        any = 1u;
                        break;
                    }
                }
            }
        }
        if (any != 0u) {
            word = word | (1u << b);
        }
    }
    coarse_st(w, word);
}
