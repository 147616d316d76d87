//! Error against sphere count (the fair comparison of sphere-trees: a user picks the tighter
//! tree at the budget they can afford), one curve per tree or per external series, log–log, as
//! a hand-written SVG. Levels with no error (exact leaves) sit on the bottom edge.
use crate::tree::SphereTree;

const W: f64 = 640.0;
const H: f64 = 420.0;
const PAD_L: f64 = 70.0;
const PAD_R: f64 = 20.0;
const PAD_T: f64 = 40.0;
const PAD_B: f64 = 52.0;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One curve: a legend label and its points (spheres, error %).
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (sphere count, error in percent of the object voxels), in any order.
    pub points: Vec<(f64, f64)>,
    /// Dashed line (e.g. a peer tool).
    pub dashed: bool,
}

const COLORS: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f",
];

/// The curve of a tree: one point per level.
pub fn tree_series(tree: &SphereTree, label: &str) -> Series {
    Series {
        label: label.to_string(),
        points: tree
            .levels
            .iter()
            .map(|l| (l.spheres.len() as f64, l.error_percent))
            .collect(),
        dashed: false,
    }
}

/// Error against spheres of `series` as an SVG document titled `title`.
pub fn plot_series(series: &[Series], title: &str) -> String {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    let xs: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|&v| ok(v))
        .collect();
    let ys: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|&v| ok(v))
        .collect();
    let range = |v: &[f64]| -> (f64, f64) {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !lo.is_finite() {
            return (0.0, 1.0);
        }
        let (lo, hi) = (lo.log10().floor(), hi.log10().ceil());
        (lo, hi.max(lo + 1.0))
    };
    let (x0, x1) = range(&xs);
    let (y0, y1) = range(&ys);
    let (y0, y1) = (y0 - 0.25, y1);
    let pw = W - PAD_L - PAD_R;
    let ph = H - PAD_T - PAD_B;
    let px = |x: f64| PAD_L + pw * ((x.max(1e-300).log10() - x0) / (x1 - x0));
    // Zero error: on the bottom edge.
    let py = |y: f64| {
        let v = if ok(y) { y.log10() } else { y0 };
        PAD_T + ph * (1.0 - (v.max(y0) - y0) / (y1 - y0))
    };
    let mut out = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W:.0}\" height=\"{H:.0}\" viewBox=\"0 0 {W:.0} {H:.0}\" font-family=\"sans-serif\">\n<title>{}</title>\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
        esc(title)
    );
    out.push_str(&format!(
        "<text x=\"{:.1}\" y=\"22\" font-size=\"15\" text-anchor=\"middle\">{}</text>\n",
        PAD_L + pw / 2.0,
        esc(title)
    ));
    out.push_str(&format!(
        "<rect x=\"{PAD_L}\" y=\"{PAD_T}\" width=\"{pw:.1}\" height=\"{ph:.1}\" fill=\"none\" stroke=\"#888\"/>\n"
    ));
    for e in x0 as i64..=x1 as i64 {
        let x = px(10f64.powi(e as i32));
        out.push_str(&format!(
            "<line x1=\"{x:.1}\" y1=\"{PAD_T}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#eee\"/>\n<text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"middle\">{}</text>\n",
            PAD_T + ph,
            PAD_T + ph + 15.0,
            10f64.powi(e as i32)
        ));
    }
    for e in y0.ceil() as i64..=y1 as i64 {
        let y = py(10f64.powi(e as i32));
        out.push_str(&format!(
            "<line x1=\"{PAD_L}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#eee\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"end\">{}</text>\n",
            PAD_L + pw,
            PAD_L - 5.0,
            y + 4.0,
            10f64.powi(e as i32)
        ));
    }
    out.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\" text-anchor=\"middle\">spheres in the level</text>\n<text transform=\"translate(18,{:.1}) rotate(-90)\" font-size=\"12\" text-anchor=\"middle\">excess (% of the object voxels)</text>\n",
        PAD_L + pw / 2.0,
        H - 14.0,
        PAD_T + ph / 2.0
    ));
    for (k, se) in series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let mut pts: Vec<(f64, f64)> = se
            .points
            .iter()
            .copied()
            .filter(|p| ok(p.0) && p.1.is_finite())
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let line: Vec<String> = pts
            .iter()
            .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        out.push_str(&format!(
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"{}/>\n",
            line.join(" "),
            if se.dashed {
                " stroke-dasharray=\"6 4\""
            } else {
                ""
            }
        ));
        for &(x, y) in &pts {
            out.push_str(&format!(
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"><title>{} spheres: {y:.2} %</title></circle>\n",
                px(x),
                py(y),
                x
            ));
        }
        let ly = PAD_T + 16.0 + 16.0 * k as f64;
        let lx = PAD_L + pw - 230.0;
        out.push_str(&format!(
            "<line x1=\"{lx:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{color}\" stroke-width=\"2\"{}/><text x=\"{:.1}\" y=\"{ly:.1}\" font-size=\"12\">{}</text>\n",
            ly - 4.0,
            lx + 20.0,
            ly - 4.0,
            if se.dashed { " stroke-dasharray=\"6 4\"" } else { "" },
            lx + 25.0,
            esc(&se.label)
        ));
    }
    out.push_str("</svg>\n");
    out
}

/// The curve of `tree` as a standalone SVG document titled `title`.
pub fn plot_svg(tree: &SphereTree, title: &str) -> String {
    plot_series(&[tree_series(tree, "")], title)
}

/// Error against spheres of several trees, one curve per tree, as an SVG document.
pub fn plot_svg_many(trees: &[(&SphereTree, &str)], title: &str) -> String {
    let series: Vec<Series> = trees.iter().map(|(t, l)| tree_series(t, l)).collect();
    plot_series(&series, title)
}

/// External series from CSV text: lines `label,spheres,error_percent` (a `#` starts a
/// comment), one curve per label in order of appearance, drawn dashed.
pub fn parse_series_csv(text: &str) -> Result<Vec<Series>, String> {
    let mut out: Vec<Series> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = || format!("line {}: expected label,spheres,error_percent", n + 1);
        if f.len() != 3 {
            return Err(bad());
        }
        let x: f64 = f[1].parse().map_err(|_| bad())?;
        let y: f64 = f[2].parse().map_err(|_| bad())?;
        if !(x.is_finite() && y.is_finite() && x > 0.0 && y >= 0.0) {
            return Err(bad());
        }
        match out.iter_mut().find(|s| s.label == f[0]) {
            Some(s) => s.points.push((x, y)),
            None => out.push(Series {
                label: f[0].to_string(),
                points: vec![(x, y)],
                dashed: true,
            }),
        }
    }
    Ok(out)
}
