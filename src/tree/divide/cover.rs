//! Cutting a set into pieces seeded by a greedy cover of dilated leaf balls.
use super::*;

/// Cuts a set into at most `m` pieces seeded by a greedy cover: the leaf balls (inscribed,
/// so without excess of their own), dilated by the least `δ` for which `m` of them, picked
/// greedily by the voxels they add, reach every leaf set's centre; each leaf set then goes to
/// the seed it is nearest to in additively weighted distance `|x − c| − r`.
pub(super) fn cover_pieces(obj: &Objects, units: &Units, node: &Node, m: usize) -> Vec<Vec<Node>> {
    let ids = &node.units;
    if m < 2 || ids.len() <= m {
        return Vec::new();
    }
    // Coverage is tested on at most 4096 leaf sets (an even sample, weights scaled).
    let stride = ids.len().div_ceil(4096);
    let sample: Vec<u32> = ids.iter().step_by(stride).copied().collect();
    let pos: Vec<[f64; 3]> = sample
        .iter()
        .map(|&k| centre_of(&units[k as usize]))
        .collect();
    let w: Vec<u64> = sample.iter().map(|&k| units[k as usize].count).collect();
    let ball = |k: u32| {
        let b = units[k as usize].ball;
        let c: [f64; 3] = std::array::from_fn(|a| b.c[a] as f64 / Q as f64);
        (c, (b.r2.max(0) as f64).sqrt() / Q as f64)
    };
    let mut cand: Vec<u32> = ids.clone();
    cand.sort_by_key(|&k| (std::cmp::Reverse(units[k as usize].ball.r2), k));
    // The largest inscribed balls, and an even sample of the rest (thin parts have only
    // small ones).
    let top = if m <= 16 { 192 } else { 96 };
    if cand.len() > 2 * top {
        let rest: Vec<u32> = cand[top..]
            .iter()
            .step_by((cand.len() - top) / top)
            .copied()
            .collect();
        cand.truncate(top);
        cand.extend(rest);
    }
    let cb: Vec<([f64; 3], f64)> = cand.iter().map(|&k| ball(k)).collect();
    // Squared distances from every candidate to every sample point, once: each greedy run
    // then only compares them (lazy gains: a point covered is taken off every candidate's
    // gain, so a run costs one pass over the table instead of one per pick).
    let (np, nc) = (pos.len(), cb.len());
    // Point-major: row i holds point i's squared distance to every candidate.
    let d2: Vec<f64> = pos
        .par_iter()
        .flat_map_iter(|p| cb.iter().map(move |(c, _)| d2f(*p, *c)))
        .collect();
    // The same table candidate-major: a pick scans its own column contiguously.
    let by_cand: Vec<f64> = cb
        .par_iter()
        .flat_map_iter(|(c, _)| pos.iter().map(move |p| d2f(*p, *c)))
        .collect();
    let greedy = |delta: f64| -> Option<Vec<usize>> {
        let reach: Vec<f64> = cb.iter().map(|(_, r)| (r + delta).powi(2)).collect();
        let mut gain = vec![0u64; nc];
        for (i, row) in d2.chunks_exact(nc).enumerate() {
            for j in 0..nc {
                if row[j] <= reach[j] {
                    gain[j] += w[i];
                }
            }
        }
        let mut covered = vec![false; np];
        let mut left = np;
        let mut picks = Vec::new();
        while left > 0 {
            if picks.len() == m {
                return None;
            }
            // The first candidate of the largest gain.
            let (mut best, mut bw) = (usize::MAX, 0u64);
            for (j, &g) in gain.iter().enumerate() {
                if g > bw {
                    bw = g;
                    best = j;
                }
            }
            if best == usize::MAX {
                return None;
            }
            let col = &by_cand[best * np..(best + 1) * np];
            for i in 0..np {
                if !covered[i] && col[i] <= reach[best] {
                    covered[i] = true;
                    left -= 1;
                    let row = &d2[i * nc..(i + 1) * nc];
                    for j in 0..nc {
                        if row[j] <= reach[j] {
                            gain[j] -= w[i];
                        }
                    }
                }
            }
            picks.push(best);
        }
        Some(picks)
    };
    let (lo0, hi0) = {
        let mut lo = [f64::MAX; 3];
        let mut hi = [f64::MIN; 3];
        for p in &pos {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        (lo, hi)
    };
    let diam = d2f(lo0, hi0).sqrt() + 1.0;
    let (mut lo, mut hi) = (0.0, diam);
    let Some(mut picks) = greedy(hi) else {
        return Vec::new();
    };
    for _ in 0..10 {
        let mid = (lo + hi) / 2.0;
        match greedy(mid) {
            Some(p) => {
                picks = p;
                hi = mid;
            }
            None => lo = mid,
        }
    }
    // Small cuts (the coarse levels) also try wider margins: fewer, larger seeds.
    let mut alts = vec![picks];
    if m <= 16 {
        for f in [1.1, 1.2, 1.35, 1.5, 1.7] {
            if let Some(p) = greedy(hi * f) {
                if !alts.contains(&p) {
                    alts.push(p);
                }
            }
        }
    }
    let all_pos: Vec<[f64; 3]> = ids.iter().map(|&k| centre_of(&units[k as usize])).collect();
    alts.into_iter()
        .filter(|p| p.len() >= 2)
        .filter_map(|picks| {
            let mut sets: Vec<Vec<u32>> = vec![Vec::new(); picks.len()];
            for (i, p) in all_pos.iter().enumerate() {
                let s = (0..picks.len())
                    .min_by(|&a, &b| {
                        let (ca, ra) = cb[picks[a]];
                        let (cbb, rb) = cb[picks[b]];
                        (d2f(*p, ca).sqrt() - ra).total_cmp(&(d2f(*p, cbb).sqrt() - rb))
                    })
                    .expect("picks");
                sets[s].push(ids[i]);
            }
            let nodes: Vec<Node> = sets
                .into_par_iter()
                .filter(|s| !s.is_empty())
                .map(|s| make(obj, units, s, node.anc, true))
                .collect();
            (nodes.len() >= 2).then_some(nodes)
        })
        .collect()
}
