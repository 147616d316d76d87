// Lattice points and object voxels inside a union of closed balls with free centres
// (|Q·q − c|² ≤ r2, 1/Q voxel units): the error count and coverage check (G1) of a fitted
// level. The host lists each row's balls (src/cpu/union_count.rs, row_lists) and cuts the
// rows into segments of SEG = 64 points, one workgroup each; one thread per point tests the
// balls of its row, and the workgroup adds up its segment's counts. Twin of src/cpu/union_count.rs::union_count_segment,
// with the same i32 arithmetic (the host keeps centres below 2^29 and squared radii below
// 2^30, so FQ·x − cx stays below 2^31, and dx² is formed only for dx ≤ rx ≤ 2^15).
// Bindings: object (the field's bits, voxel v at bit v % 32 of word v / 32; read), rows (4 i32
// per row: y, z, first, count; read), list (5 i32 per entry: cx, rem = r2 − dy² − dz²,
// rx ≥ √rem, the entry's x range a..=b; read), segs (3 i32 per segment: row, x0, x1; read),
// out (2 u32 per segment: lattice points, object voxels; write). P.dout: the grid's extents;
// P.threads: 64 · segments.

const FQ: i32 = 8;
const SEG: u32 = 64u;

// The segment's counts (one segment per workgroup: SEG = WG).
var<workgroup> seg_counts: array<atomic<u32>, 2>;

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    // Whole workgroups return here (the barriers below need every thread of one).
    let s = wg.y * nwg.x + wg.x;
    if (s >= P.threads / SEG) {
        return;
    }
    if (li == 0u) {
        atomicStore(&seg_counts[0], 0u);
        atomicStore(&seg_counts[1], 0u);
    }
    workgroupBarrier();
    let row = u32(segs[3u * s]);
    let x = segs[3u * s + 1u] + i32(li);
    let first = u32(rows[4u * row + 2u]);
    let n = u32(rows[4u * row + 3u]);
    var inside = false;
    if (x <= segs[3u * s + 2u]) {
        // Entries in increasing start: none after the first that starts past x holds it.
        for (var j = first; j < first + n; j++) {
            let e = 5u * j;
            if (list[e + 3u] > x) {
                break;
            }
            let dx = abs(FQ * x - list[e]);
            if (x <= list[e + 4u] && dx <= list[e + 2u] && dx * dx <= list[e + 1u]) {
                inside = true;
                break;
            }
        }
    }
    if (inside) {
        atomicAdd(&seg_counts[0], 1u);
        let y = rows[4u * row];
        let z = rows[4u * row + 1u];
        let dims = vec3<i32>(P.dout.xyz);
        if (x >= 0 && x < dims.x && y >= 0 && y < dims.y && z >= 0 && z < dims.z) {
            let v = u32(x) + u32(dims.x) * (u32(y) + u32(dims.y) * u32(z));
            if (((object_ld(v >> 5u) >> (v & 31u)) & 1u) != 0u) {
                atomicAdd(&seg_counts[1], 1u);
            }
        }
    }
    workgroupBarrier();
    if (li == 0u) {
        out[2u * s] = atomicLoad(&seg_counts[0]);
        out[2u * s + 1u] = atomicLoad(&seg_counts[1]);
    }
}
