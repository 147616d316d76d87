// The renderer's ray caster (src/render.rs): an orthographic picture of one level of a
// sphere-tree over its object's voxels. One thread per pixel. Prepended by src/gpu/kernels.rs:
// the thread prelude, the flat-tree structs of src/layout.rs (Node, LevelRange), the uniform
// RenderParams (generated from the Rust struct) at binding 0 as `P`, and the bindings.
// Bindings: nodes (Node, read), levels (LevelRange, read), occ (the object's voxels, 1 bit
// each, read), image (RGBA8 pixels, write).

const BIG: f32 = 1e30;

fn occupied(c: vec3<i32>) -> bool {
    if (any(c < vec3<i32>(0)) || any(c >= vec3<i32>(P.dims))) { return false; }
    let i = u32(c.x) + P.dims.x * (u32(c.y) + P.dims.y * u32(c.z));
    return ((occ[i >> 5u] >> (i & 31u)) & 1u) != 0u;
}

struct Hit { t: f32, n: vec3<f32> }

// Voxels in the shifted space where voxel c spans [c, c + 1] (voxel centres are at integers in
// world space).
fn march(o: vec3<f32>, d: vec3<f32>) -> Hit {
    var miss: Hit;
    miss.t = BIG;
    miss.n = vec3<f32>(0.0);
    let dims = vec3<f32>(P.dims);
    let inv = 1.0 / d;
    let t1 = (vec3<f32>(0.0) - o) * inv;
    let t2 = (dims - o) * inv;
    let tn = min(t1, t2);
    let tf = max(t1, t2);
    let t_in = max(max(tn.x, tn.y), tn.z);
    let t_out = min(min(tf.x, tf.y), tf.z);
    if (t_in > t_out || t_out < 0.0) { return miss; }
    var t = max(t_in, 0.0);
    var n = vec3<f32>(0.0);
    if (t_in == tn.x) { n.x = -sign(d.x); } else if (t_in == tn.y) { n.y = -sign(d.y); } else { n.z = -sign(d.z); }
    let p = o + d * (t + 1e-4);
    var c = clamp(vec3<i32>(floor(p)), vec3<i32>(0), vec3<i32>(P.dims) - vec3<i32>(1));
    let stp = vec3<i32>(sign(d));
    var tmax = (vec3<f32>(c) + select(vec3<f32>(0.0), vec3<f32>(1.0), d > vec3<f32>(0.0)) - o) * inv;
    let tdelta = abs(inv);
    let steps = P.dims.x + P.dims.y + P.dims.z + 3u;
    for (var i = 0u; i < steps; i++) {
        if (occupied(c)) {
            var h: Hit;
            h.t = t;
            h.n = n;
            return h;
        }
        n = vec3<f32>(0.0);
        if (tmax.x < tmax.y && tmax.x < tmax.z) {
            c.x += stp.x; t = tmax.x; tmax.x += tdelta.x; n.x = -f32(stp.x);
        } else if (tmax.y < tmax.z) {
            c.y += stp.y; t = tmax.y; tmax.y += tdelta.y; n.y = -f32(stp.y);
        } else {
            c.z += stp.z; t = tmax.z; tmax.z += tdelta.z; n.z = -f32(stp.z);
        }
        if (any(c < vec3<i32>(0)) || any(c >= vec3<i32>(P.dims))) { break; }
    }
    return miss;
}

fn palette(i: u32) -> vec3<f32> {
    var h = i * 2654435761u;
    h = h ^ (h >> 15u);
    let x = f32(h & 1023u) / 1024.0;
    return 0.55 + 0.45 * cos(6.2831853 * (vec3<f32>(x) + vec3<f32>(0.0, 0.33, 0.67)));
}

fn lambert(n: vec3<f32>) -> f32 {
    return 0.3 + 0.7 * max(dot(n, P.light), 0.0);
}

fn pack(c: vec3<f32>) -> u32 {
    let q = vec3<u32>(clamp(c, vec3<f32>(0.0), vec3<f32>(1.0)) * 255.0 + 0.5);
    return q.x | (q.y << 8u) | (q.z << 16u) | (255u << 24u);
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let pix = thread_id(wg, nwg, li);
    if (pix >= P.width * P.height) { return; }
    let id = vec2<u32>(pix % P.width, pix / P.width);
    let aspect = f32(P.width) / f32(P.height);
    let u = ((f32(id.x) + 0.5) / f32(P.width) * 2.0 - 1.0) * aspect;
    let v = 1.0 - (f32(id.y) + 0.5) / f32(P.height) * 2.0;
    let o = P.eye + (P.right * u + P.up * v) * P.half;
    let d = P.dir;

    var col = vec3<f32>(28.0, 30.0, 38.0) / 255.0;
    let vox = march(o + vec3<f32>(0.5), d);
    if (vox.t < BIG) {
        col = vec3<f32>(0.78) * lambert(vox.n);
    }

    var best = BIG;
    var best_i = 0u;
    var best_c = vec3<f32>(0.0);
    if (P.level < arrayLength(&levels)) {
        let r = levels[P.level];
        for (var i = r.first; i < r.first + r.count; i++) {
            let s = nodes[i];
            let oc = o - s.center;
            let b = dot(oc, d);
            let h = b * b - (dot(oc, oc) - s.radius * s.radius);
            if (h >= 0.0) {
                let t = -b - sqrt(h);
                if (t > 0.0 && t < best) {
                    best = t;
                    best_i = i;
                    best_c = s.center;
                }
            }
        }
    }
    if (best < BIG) {
        let p = o + d * best;
        let n = normalize(p - best_c);
        let sc = palette(best_i) * lambert(n);
        var a = P.alpha;
        if (vox.t >= BIG) { a = min(1.0, a + 0.25); }
        if (vox.t < best) { a = a * 0.35; }
        col = mix(col, sc, a);
    }
    image[id.x + id.y * P.width] = pack(col);
}
