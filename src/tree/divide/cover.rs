//! Cutting a set into pieces seeded by a greedy cover of dilated leaf balls.
use super::*;

/// One candidate's sample points, nearest first.
struct Near {
    /// Squared distances, ascending.
    d2: Vec<f64>,
    /// The points, in that order.
    idx: Vec<u32>,
    /// `sum[k]`: the weight of the first `k`.
    sum: Vec<u64>,
}

/// Cuts a set into at most `m` pieces seeded by a greedy cover: the units' seeds (leaf balls,
/// inscribed, so without excess of their own), dilated by the least `δ` for which `m` of them,
/// picked greedily by the voxels they add, reach every unit's centre; each unit then goes to
/// the seed it is nearest to in additively weighted distance `|x − c| − r`.
pub(super) fn cover_pieces(obj: &Objects, units: &Units, node: &Node, m: usize) -> Vec<Vec<Node>> {
    let ids = &node.units;
    if m < 2 || ids.len() <= m {
        return Vec::new();
    }
    // Coverage is tested on at most 4096 pieces (an even sample, weights scaled).
    let stride = ids.len().div_ceil(4096);
    let sample: Vec<u32> = ids.iter().step_by(stride).copied().collect();
    let pos: Vec<[f64; 3]> = sample
        .iter()
        .map(|&k| centre_of(&units[k as usize]))
        .collect();
    let w: Vec<u64> = sample.iter().map(|&k| units[k as usize].count).collect();
    let ball = |k: u32| {
        let b = units[k as usize].seed;
        let c: [f64; 3] = std::array::from_fn(|a| b.c[a] as f64 / Q as f64);
        (c, (b.r2.max(0) as f64).sqrt() / Q as f64)
    };
    let mut cand: Vec<u32> = ids.clone();
    cand.sort_by_key(|&k| (std::cmp::Reverse(units[k as usize].seed.r2), k));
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
    let (np, nc) = (pos.len(), cb.len());
    // Each candidate's sample points by squared distance, with running sums of
    // their weights: the points a dilated ball reaches are a prefix, its gain one look-up.
    let near: Vec<Near> = cb
        .par_iter()
        .map(|(c, _)| {
            // A square's bits order like its value. Sorted as one word each (the bits with
            // their low 12 replaced by the point, at most 4096), then put in exact order by an
            // insertion pass (only near-equal distances can be out of order). The order among
            // equal distances does not matter: every use takes all the points up to a distance.
            debug_assert!(np <= 4096);
            let d2: Vec<f64> = pos.iter().map(|p| d2f(*p, *c)).collect();
            let mut keys: Vec<u64> = d2
                .iter()
                .enumerate()
                .map(|(i, v)| (v.to_bits() & !0xfff) | i as u64)
                .collect();
            keys.sort_unstable();
            let mut idx: Vec<u32> = keys.iter().map(|&k| (k & 0xfff) as u32).collect();
            for j in 1..idx.len() {
                let mut k = j;
                while k > 0 && d2[idx[k - 1] as usize] > d2[idx[k] as usize] {
                    idx.swap(k - 1, k);
                    k -= 1;
                }
            }
            let mut sum = Vec::with_capacity(np + 1);
            sum.push(0u64);
            for &i in &idx {
                sum.push(sum.last().expect("one") + w[i as usize]);
            }
            Near {
                d2: idx.iter().map(|&i| d2[i as usize]).collect(),
                idx,
                sum,
            }
        })
        .collect();
    // Greedy: the first candidate (lowest index) of the largest weight of uncovered points in
    // reach, until every point is covered (`None` past `m` picks, or when only weightless
    // points are left). Gains only fall as points get covered, so a candidate's gain is
    // recounted only when it comes to the top of the heap (lazy greedy: the same picks).
    let greedy = |delta: f64| -> Option<Vec<usize>> {
        let reach: Vec<usize> = near
            .iter()
            .zip(&cb)
            .map(|(n, (_, r))| {
                let rr = (r + delta).powi(2);
                n.d2.partition_point(|&x| x <= rr)
            })
            .collect();
        let mut heap: BinaryHeap<(u64, std::cmp::Reverse<usize>, usize)> = (0..nc)
            .map(|j| (near[j].sum[reach[j]], std::cmp::Reverse(j), 0))
            .collect();
        let mut covered = vec![false; np];
        let mut left = np;
        let mut picks = Vec::new();
        while left > 0 {
            if picks.len() == m {
                return None;
            }
            let best = loop {
                let (g, std::cmp::Reverse(j), at) = heap.pop()?;
                if g == 0 {
                    return None;
                }
                if at == picks.len() {
                    break j;
                }
                let n = &near[j];
                let fresh: u64 = n.idx[..reach[j]]
                    .iter()
                    .filter(|&&i| !covered[i as usize])
                    .map(|&i| w[i as usize])
                    .sum();
                heap.push((fresh, std::cmp::Reverse(j), picks.len()));
            };
            for &i in &near[best].idx[..reach[best]] {
                if !covered[i as usize] {
                    covered[i as usize] = true;
                    left -= 1;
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
