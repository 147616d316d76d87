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

/// One curve: a legend label, the scale of each point (root first) and its value.
pub struct Series<'a> {
    pub label: &'a str,
    pub scales: Vec<u64>,
    pub values: Vec<f64>,
}

const COLORS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
];

/// One panel at horizontal offset `x0`, `log` for a log10 y axis. Points are placed by
/// log(scale), coarsest on the left, so trees with different depths line up by scale.
fn panel(out: &mut String, x0: f64, title: &str, ylabel: &str, series: &[Series], log: bool) {
    let f = |v: f64| if log { v.max(1.0).log10() } else { v };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut smax: u64 = 1;
    let mut scales: Vec<u64> = Vec::new();
    for se in series {
        for (&sc, &y) in se.scales.iter().zip(&se.values) {
            lo = lo.min(f(y));
            hi = hi.max(f(y));
            smax = smax.max(sc);
            if !scales.contains(&sc) {
                scales.push(sc);
            }
        }
    }
    if !lo.is_finite() {
        lo = 0.0;
        hi = 1.0;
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
    let lmax = (smax as f64).ln().max(1e-9);
    let px = |sc: u64| {
        if smax <= 1 {
            x0 + PAD_L + pw / 2.0
        } else {
            x0 + PAD_L + pw * (1.0 - (sc.max(1) as f64).ln() / lmax)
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
    for &sc in &scales {
        out.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"middle\">{sc}</text>\n",
            px(sc),
            PAD_T + ph + 14.0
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
    for (k, se) in series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let pts: Vec<String> = se
            .scales
            .iter()
            .zip(&se.values)
            .map(|(&sc, &y)| format!("{:.1},{:.1}", px(sc), py(y)))
            .collect();
        out.push_str(&format!(
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"/>\n",
            pts.join(" ")
        ));
        for (&sc, &y) in se.scales.iter().zip(&se.values) {
            out.push_str(&format!(
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"><title>{}</title></circle>\n",
                px(sc),
                py(y),
                if log { format!("{y:.0}") } else { format!("{y:.3}") }
            ));
        }
        if series.len() > 1 || !se.label.is_empty() {
            let ly = PAD_T + 14.0 + 14.0 * k as f64;
            // The legend sits in the top-right corner of either panel.
            let lx = x0 + PAD_L + pw - 150.0;
            out.push_str(&format!(
                "<line x1=\"{lx:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{color}\" stroke-width=\"2\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{}</text>\n",
                ly - 4.0,
                lx + 18.0,
                ly - 4.0,
                lx + 22.0,
                ly,
                esc(se.label)
            ));
        }
    }
}

/// The two curves of `tree` as a standalone SVG document titled `title`.
pub fn plot_svg(tree: &SphereTree, title: &str) -> String {
    plot_svg_many(&[(tree, "")], title)
}

/// Spheres and error per level of several trees (e.g. the reversible and the extended tree of
/// one object, the paper's Figures 6 and 7), one curve per tree, as an SVG document.
pub fn plot_svg_many(trees: &[(&SphereTree, &str)], title: &str) -> String {
    let series = |value: &dyn Fn(&crate::tree::Level) -> f64| -> Vec<Series> {
        trees
            .iter()
            .map(|(t, label)| Series {
                label,
                scales: t.levels.iter().map(|l| l.scale).collect(),
                values: t.levels.iter().map(value).collect(),
            })
            .collect()
    };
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
        &series(&|l| l.spheres.len() as f64),
        true,
    );
    panel(
        &mut s,
        W,
        &format!("{title}: error per level"),
        "error (% of object voxels)",
        &series(&|l| l.error_percent),
        false,
    );
    s.push_str("</svg>\n");
    s
}
