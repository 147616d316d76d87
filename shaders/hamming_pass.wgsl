// The last reverse pass fused with the Hamming counts: each output line builds its envelope
// stack (in `stack`, laid out like the input) and, region by region, counts the queries inside
// the union (power < 0) that are not object voxels (counts[0], extra) and the object voxels
// outside it (counts[1], missed), with the object's packed bits along the axis. Input extents
// din, output extents dout. One thread per output line.
// Twin of src/cpu/reverse.rs::hamming_pass.
// Bindings: src (i32, read), stack (i32, read-write), bits (u32, read), counts (atomic u32, 2).

var<private> LI: Line;
var<private> NL: u32;
var<private> LN: u32;

fn site_g(j: u32) -> i32 {
    return src_ld(LI.base + j * LI.stride);
}

fn line_ld(k: u32) -> i32 {
    return stack_ld(LI.base + k * LI.stride);
}

fn line_st(k: u32, v: i32) {
    stack_st(LI.base + k * LI.stride, v);
}

// Phase 2 of envelope_line is not used here.
fn emit(k: u32, s: i32, v: i32) {}

// Object voxels among the queries a..=b of this line (as reverse.rs::bit_count).
fn bit_count(a: u32, b: u32) -> u32 {
    var c: u32 = 0u;
    for (var w: u32 = a >> 5u; w <= (b >> 5u); w = w + 1u) {
        var word = bits_ld(w * NL + LN);
        if (w == (a >> 5u)) {
            word = word & (0xFFFFFFFFu << (a & 31u));
        }
        if (w == (b >> 5u)) {
            word = word & (0xFFFFFFFFu >> (31u - (b & 31u)));
        }
        c = c + countOneBits(word);
    }
    return c;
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
    LI = line_of(P.din, P.axis, l);
    NL = P.threads;
    LN = l;
    let sc = Scale(P.qs, P.ps, P.po);
    let n_out = P.dout[P.axis];
    let nq = envelope_stack(sc, P.din[P.axis], n_out);
    let all = bit_count(0u, n_out - 1u);
    var extra: u32 = 0u;
    var inside_obj: u32 = 0u;
    var hi_q = i32(n_out) - 1;
    for (var qq: u32 = nq; qq > 0u; qq = qq - 1u) {
        let e = line_ld(qq - 1u);
        let s = e & 0xFFFF;
        let t = e >> 16u;
        let r = inside_interval(sc, t, hi_q, s, site_g(u32(s)));
        if (r.x <= r.y) {
            let o = bit_count(u32(r.x), u32(r.y));
            extra = extra + u32(r.y - r.x + 1) - o;
            inside_obj = inside_obj + o;
        }
        hi_q = t - 1;
    }
    if (extra != 0u) {
        atomicAdd(&counts[0], extra);
    }
    if (all != inside_obj) {
        atomicAdd(&counts[1], all - inside_obj);
    }
}
