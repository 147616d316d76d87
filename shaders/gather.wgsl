// Labels at given linear indices (validated by the host). One thread per point.
// Twin of CpuBackend::labels_at.
// Bindings: lab (u32, read), points (u32, read), out (u32, write).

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
    out[i] = lab_ld(points[i]);
}
