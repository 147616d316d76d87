//! Reading and writing the toolkit's text layout.
use super::super::io_err;
use super::{node_count, SphNode, SphTree, ROUND_MARGIN};
use crate::error::{Error, Result};
use std::io::{BufRead, Write};
use std::path::Path;

/// Writes `t` in the toolkit's layout (padding slots `0 0 0 -1 0`); `path` names the file in
/// errors.
pub fn write_sph(w: &mut dyn Write, path: &Path, t: &SphTree) -> Result<()> {
    t.node_count()?;
    let e = io_err(path);
    let nlev = t.levels.len();
    writeln!(w, "{} {}", nlev, t.branch).map_err(&e)?;
    let mut row: u64 = 1;
    for (i, level) in t.levels.iter().enumerate() {
        let margin = ROUND_MARGIN * (nlev - i) as f64;
        let mut next = level.iter().peekable();
        for slot in 0..row {
            match next.peek() {
                Some((s, n)) if *s == slot => {
                    let r = ((n.radius + margin) * 1e6).ceil() / 1e6;
                    writeln!(
                        w,
                        "{:.6} {:.6} {:.6} {:.6} {:.6}",
                        n.center[0], n.center[1], n.center[2], r, n.occupancy
                    )
                    .map_err(&e)?;
                    next.next();
                }
                _ => w
                    .write_all(b"0.000000 0.000000 0.000000 -1.000000 0.000000\n")
                    .map_err(&e)?,
            }
        }
        row = row.saturating_mul(t.branch as u64);
    }
    Ok(())
}

/// Reads a `.sph` file the way the toolkit's `loadSphereTree` does (blank lines skipped, lines
/// of 4, 5 or 9 numbers, the 9-number form's auxiliary sphere ignored); slots with a radius
/// ≤ 0 are empty. Malformed input is one error naming the file.
pub fn read_sph(path: &Path) -> Result<SphTree> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    parse_sph(path, &bytes)
}

/// Parses the bytes of a `.sph` file; `path` only names it in errors.
pub fn parse_sph(path: &Path, bytes: &[u8]) -> Result<SphTree> {
    let bad = |m: String| Error::format(path, m);
    let mut lines = bytes.lines().enumerate();
    let mut next_line = || -> Result<Option<(usize, String)>> {
        for (i, l) in lines.by_ref() {
            let l = l.map_err(io_err(path))?;
            if !l.trim().is_empty() {
                return Ok(Some((i + 1, l)));
            }
        }
        Ok(None)
    };
    let (_, header) =
        next_line()?.ok_or_else(|| bad("empty file: expected a header 'LEVELS BRANCH'".into()))?;
    let h: Vec<&str> = header.split_whitespace().collect();
    let (levels, branch) = match h.as_slice() {
        [l, b] => match (l.parse::<usize>(), b.parse::<usize>()) {
            (Ok(l), Ok(b)) if l >= 1 && b >= 1 => (l, b),
            _ => {
                return Err(bad(format!(
                    "header '{header}': expected two positive integers LEVELS BRANCH"
                )))
            }
        },
        _ => return Err(bad(format!("header '{header}': expected 'LEVELS BRANCH'"))),
    };
    node_count(levels, branch).map_err(|e| bad(e.to_string()))?;
    let mut out = SphTree {
        branch,
        levels: Vec::with_capacity(levels),
    };
    let mut row: u64 = 1;
    for li in 0..levels {
        let mut level = Vec::new();
        for slot in 0..row {
            let (no, l) = next_line()?.ok_or_else(|| {
                bad(format!(
                    "truncated: level {li} needs {row} nodes, the file ends at slot {slot}"
                ))
            })?;
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|t| t.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| bad(format!("line {no}: '{}': expected numbers", l.trim())))?;
            if v.len() < 4 || v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!(
                    "line {no}: '{}': expected 'x y z r [occupancy]'",
                    l.trim()
                )));
            }
            if v[3] > 0.0 {
                level.push((
                    slot,
                    SphNode {
                        center: [v[0], v[1], v[2]],
                        radius: v[3],
                        occupancy: if v.len() == 5 { v[4] } else { 0.0 },
                    },
                ));
            }
        }
        out.levels.push(level);
        row = row.saturating_mul(branch as u64);
    }
    Ok(out)
}
