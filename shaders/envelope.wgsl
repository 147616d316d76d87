// The 1-D lower envelope of parabolas, line for line as src/cpu/envelope.rs. Prepended (after
// params.wgsl) to the line kernels edt_pass, power_pass and reverse_pass, which define:
//   site_g(j: u32) -> i32         value of site j (INF = no site)
//   line_ld(k: u32) -> i32        element k of the output line (the stack lives there)
//   line_st(k: u32, v: i32)
//   emit(k: u32, s: i32, v: i32)  query k has value v and winning site s (-1: none); it must
//                                 store v (or what the kernel makes of it) at line element k.
// The stack entry q is packed `s | t << 16` and sits at line element q; entry q is only read at
// queries k >= q, and k = q is read before emit overwrites it.

struct Scale {
    qs: i32,
    ps: i32,
    po: i32,
}

// ceil(a / b) for b > 0, with truncating division.
fn ceil_div(a: i32, b: i32) -> i32 {
    if (a >= 0) {
        return (a + b - 1) / b;
    }
    return -((-a) / b);
}

fn power(sc: Scale, k: i32, j: i32, g: i32) -> i32 {
    let d = sc.qs * k - (sc.ps * j + sc.po);
    return d * d + g;
}

fn separator(sc: Scale, i: i32, gi: i32, u: i32, gu: i32) -> i32 {
    let pi = sc.ps * i + sc.po;
    let pu = sc.ps * u + sc.po;
    let num = pu * pu - pi * pi + gu - gi;
    let den = 2 * sc.qs * (pu - pi);
    return ceil_div(num, den);
}

// Phase 1 alone: the stack of sites that own a part of the line, from left to right; returns
// its length (at most the number of sites). As envelope.rs::envelope_stack. The top entry is
// kept in registers (ts, tt, tg = site, start, value) and only re-read after a pop.
fn envelope_stack(sc: Scale, n_in: u32, n_out: u32) -> u32 {
    var nq: u32 = 0u;
    var ts: i32 = 0;
    var tt: i32 = 0;
    var tg: i32 = 0;
    for (var j: u32 = 0u; j < n_in; j = j + 1u) {
        let gj = site_g(j);
        if (gj == INF) {
            continue;
        }
        let ju = i32(j);
        loop {
            if (nq == 0u) {
                break;
            }
            if (power(sc, tt, ju, gj) <= power(sc, tt, ts, tg)) {
                nq = nq - 1u;
                if (nq > 0u) {
                    let e = line_ld(nq - 1u);
                    ts = e & 0xFFFF;
                    tt = e >> 16u;
                    tg = site_g(u32(ts));
                }
            } else {
                break;
            }
        }
        if (nq == 0u) {
            line_st(0u, ju);
            nq = 1u;
            ts = ju;
            tt = 0;
            tg = gj;
        } else {
            let w = separator(sc, ts, tg, ju, gj);
            // `(w as usize) < n_out` on the CPU: a negative w never fits.
            if (bitcast<u32>(w) < n_out) {
                line_st(nq, ju | (w << 16u));
                nq = nq + 1u;
                ts = ju;
                tt = w;
                tg = gj;
            }
        }
    }
    return nq;
}

// The queries k of [a, b] with power(sc, k, s, gs) < 0 as (lo, hi), lo > hi when none: one
// interval around the integer minimum of the convex parabola; the float estimate of its ends is
// corrected by exact integer tests. As envelope.rs::inside_interval.
fn inside_interval(sc: Scale, a: i32, b: i32, s: i32, gs: i32) -> vec2<i32> {
    if (gs >= 0) {
        return vec2<i32>(1, 0);
    }
    let p = sc.ps * s + sc.po;
    var km = clamp(p / sc.qs, a, b);
    if (km < b && power(sc, km + 1, s, gs) < power(sc, km, s, gs)) {
        km = km + 1;
    }
    if (power(sc, km, s, gs) >= 0) {
        return vec2<i32>(1, 0);
    }
    let r = sqrt(f32(-gs));
    var hi = i32(floor((f32(p) + r) / f32(sc.qs)));
    hi = clamp(hi, km, b);
    loop {
        if (!(hi < b && power(sc, hi + 1, s, gs) < 0)) {
            break;
        }
        hi = hi + 1;
    }
    loop {
        if (power(sc, hi, s, gs) < 0) {
            break;
        }
        hi = hi - 1;
    }
    var lo = i32(ceil((f32(p) - r) / f32(sc.qs)));
    lo = clamp(lo, a, km);
    loop {
        if (!(lo > a && power(sc, lo - 1, s, gs) < 0)) {
            break;
        }
        lo = lo - 1;
    }
    loop {
        if (power(sc, lo, s, gs) < 0) {
            break;
        }
        lo = lo + 1;
    }
    return vec2<i32>(lo, hi);
}

fn envelope_line(sc: Scale, n_in: u32, n_out: u32) {
    // Phase 1: the stack of sites that own a part of the line, from left to right.
    let nq = envelope_stack(sc, n_in, n_out);
    // Phase 2: from right to left, each query takes the site whose region holds it.
    if (nq == 0u) {
        for (var k: u32 = 0u; k < n_out; k = k + 1u) {
            emit(k, -1, INF);
        }
        return;
    }
    // The current entry (s, t, gs) is re-read only when q moves: entry q - 1 is read after
    // query k >= q has been written, and q - 1 < k, so it is still intact.
    var q: u32 = nq - 1u;
    var e = line_ld(q);
    var s = e & 0xFFFF;
    var t = e >> 16u;
    var gs = site_g(u32(s));
    for (var kk: u32 = n_out; kk > 0u; kk = kk - 1u) {
        let k = kk - 1u;
        emit(k, s, power(sc, i32(k), s, gs));
        if (i32(k) == t && q > 0u) {
            q = q - 1u;
            e = line_ld(q);
            s = e & 0xFFFF;
            t = e >> 16u;
            gs = site_g(u32(s));
        }
    }
}
