//! Curves of a tree as a hand-written SVG: spheres per level (log scale) and error per level
//! (percent of the object voxels), one point per level from the root to the leaves.
use crate::tree::SphereTree;

/// Width and height of each of the two panels.
const W: f64 = 420.0;
const H: f64 = 280.0;
const PAD_L: f64 = 64.0;
const PAD_R: f64 = 16.0;
const PAD_T: f64 = 36.0;
const PAD_B: f64 = 48.0;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One panel at horizontal offset `x0`: `ys` per level, `log` for a log10 y axis.
#[allow(clippy::too_many_arguments)]
fn panel(
    out: &mut String,
    x0: f64,
    title: &str,
    ylabel: &str,
    xs: &[String],
    ys: &[f64],
    log: bool,
    color: &str,
) {
    let n = ys.len().max(1);
    let f = |v: f64| if log { v.max(1.0).log10() } else { v };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &y in ys {
        lo = lo.min(f(y));
        hi = hi.max(f(y));
    }
    if log {
        lo = lo.floor();
        hi = hi.ceil().max(lo + 1.0);
    } else {
        lo = 0.0;
        hi = if hi > 0.0 { hi * 1.1 } else { 1.0 };
    }
    let pw = W - PAD_L - PAD_R;
    let ph = H - PAD_T - PAD_B;
    let px = |i: usize| {
        x0 + PAD_L
            + if n > 1 {
                pw * i as f64 / (n - 1) as f64
            } else {
                pw / 2.0
            }
    };
    let py = |v: f64| PAD_T + ph * (1.0 - (f(v) - lo) / (hi - lo));
    out.push_str(&format!(
        "<text x=\"{:.1}\" y=\"20\" font-size=\"14\" text-anchor=\"middle\">{}</text>\n",
        x0 + PAD_L + pw / 2.0,
        esc(title)
    ));
    out.push_str(&format!(
        "<rect x=\"{:.1}\" y=\"{PAD_T}\" width=\"{pw:.1}\" height=\"{ph:.1}\" fill=\"none\" stroke=\"#888\"/>\n",
        x0 + PAD_L
    ));
    // y ticks
    let ticks: Vec<f64> = if log {
        (lo as i64..=hi as i64)
            .map(|e| 10f64.powi(e as i32))
            .collect()
    } else {
        (0..=4).map(|k| hi * k as f64 / 4.0).collect()
    };
    for t in ticks {
        let y = if log {
            PAD_T + ph * (1.0 - (t.log10() - lo) / (hi - lo))
        } else {
            py(t)
        };
        out.push_str(&format!(
            "<line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"end\">{}</text>\n",
            x0 + PAD_L,
            x0 + PAD_L + pw,
            x0 + PAD_L - 4.0,
            y + 3.0,
            if log { format!("{t}") } else { format!("{t:.0}") }
        ));
    }
    for (i, l) in xs.iter().enumerate() {
        out.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"middle\">{}</text>\n",
            px(i),
            PAD_T + ph + 14.0,
            esc(l)
        ));
    }
    out.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"middle\">level scale (root → leaves)</text>\n",
        x0 + PAD_L + pw / 2.0,
        H - 12.0
    ));
    out.push_str(&format!(
        "<text transform=\"translate({:.1},{:.1}) rotate(-90)\" font-size=\"11\" text-anchor=\"middle\">{}</text>\n",
        x0 + 14.0,
        PAD_T + ph / 2.0,
        esc(ylabel)
    ));
    let pts: Vec<String> = ys
        .iter()
        .enumerate()
        .map(|(i, &y)| format!("{:.1},{:.1}", px(i), py(y)))
        .collect();
    out.push_str(&format!(
        "<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"/>\n",
        pts.join(" ")
    ));
    for (i, &y) in ys.iter().enumerate() {
        out.push_str(&format!(
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"><title>{}</title></circle>\n",
            px(i),
            py(y),
            if log { format!("{y:.0}") } else { format!("{y:.3}") }
        ));
    }
}

/// The two curves of `tree` as a standalone SVG document titled `title`.
pub fn plot_svg(tree: &SphereTree, title: &str) -> String {
    let xs: Vec<String> = tree.levels.iter().map(|l| l.scale.to_string()).collect();
    let spheres: Vec<f64> = tree.levels.iter().map(|l| l.spheres.len() as f64).collect();
    let errors: Vec<f64> = tree.levels.iter().map(|l| l.error_percent).collect();
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{:.0}\" height=\"{:.0}\" viewBox=\"0 0 {:.0} {:.0}\" font-family=\"sans-serif\">\n<title>{}</title>\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
        2.0 * W,
        H,
        2.0 * W,
        H,
        esc(title)
    );
    panel(
        &mut s,
        0.0,
        &format!("{title}: spheres per level"),
        "spheres",
        &xs,
        &spheres,
        true,
        "#1f77b4",
    );
    panel(
        &mut s,
        W,
        &format!("{title}: error per level"),
        "error (% of object voxels)",
        &xs,
        &errors,
        false,
        "#d62728",
    );
    s.push_str("</svg>\n");
    s
}
