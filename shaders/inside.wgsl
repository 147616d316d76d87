// Inside test of the reverse transform: 1 where the value is negative, packed 1 bit per voxel
// (bit i & 31 of word i >> 5; P.dout the extents). One thread per word (32 voxels).
// Twin of src/cpu/reverse.rs::inside.
// Bindings: val (i32, read), dst (bits, write).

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
    let n = P.dout.x * P.dout.y * P.dout.z;
    var word: u32 = 0u;
    for (var b: u32 = 0u; b < 32u; b = b + 1u) {
        let i = 32u * w + b;
        if (i >= n) {
            break;
        }
        if (val_ld(i) < 0) {
            word = word | (1u << b);
        }
    }
    dst_st(w, word);
}
