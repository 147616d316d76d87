// The object packed 32 voxels to a word along P.axis, word-major: bit (k & 31) of word
// (k >> 5) * lines + l is voxel k of line l (lines = P.lines, numbered as line_of over the
// extents P.dout). One thread per word. Twin of src/cpu/reverse.rs::object_bits.
// Bindings: object (1 bit per voxel, linear order; read), bits (u32, write).

fn object_bit(p: u32) -> u32 {
    return (object_ld(p >> 5u) >> (p & 31u)) & 1u;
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
    let lines = P.lines;
    let w = i / lines;
    let l = i % lines;
    let line = line_of(P.dout, P.axis, l);
    let n = P.dout[P.axis];
    var word: u32 = 0u;
    for (var b: u32 = 0u; b < 32u; b = b + 1u) {
        let k = 32u * w + b;
        if (k >= n) {
            break;
        }
        if (object_bit(line.base + k * line.stride) != 0u) {
            word = word | (1u << b);
        }
    }
    bits_st(i, word);
}
