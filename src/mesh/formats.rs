//! Mesh readers: Wavefront `.obj`, `.stl` (ASCII and binary), `.off`, `.ply` (ASCII and binary
//! little-endian). Polygons are fan-triangulated. Every malformed input is one
//! [`Error::Format`] naming the file; nothing input-dependent panics.
use super::Mesh;
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::path::Path;

fn bad(path: &Path, msg: impl Into<String>) -> Error {
    Error::format(path, msg)
}

fn parse_f(path: &Path, t: &str, what: &str) -> Result<f64> {
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(bad(path, format!("{what}: '{t}' is not a finite number"))),
    }
}

/// Appends the fan triangulation of polygon `idx` (already 0-based and checked).
fn fan(tris: &mut Vec<[u32; 3]>, idx: &[u32]) {
    for k in 1..idx.len().saturating_sub(1) {
        tris.push([idx[0], idx[k], idx[k + 1]]);
    }
}

fn check_index(path: &Path, i: i64, nv: usize, where_: &str) -> Result<u32> {
    if i < 0 || i as usize >= nv {
        return Err(bad(
            path,
            format!("{where_}: vertex index {i} out of range (the mesh has {nv} vertices)"),
        ));
    }
    Ok(i as u32)
}

/// Reads a Wavefront `.obj`: `v x y z` and `f` lines (`i`, `i/t`, `i//n`, `i/t/n`, negative
/// indices relative to the end); other lines are ignored.
pub fn read_obj(path: &Path, bytes: &[u8]) -> Result<Mesh> {
    let text = String::from_utf8_lossy(bytes);
    let mut m = Mesh::default();
    for (no, line) in text.lines().enumerate() {
        let at = format!("line {}", no + 1);
        let mut t = line.split_whitespace();
        match t.next() {
            Some("v") => {
                let c: Vec<&str> = t.collect();
                if c.len() < 3 {
                    return Err(bad(path, format!("{at}: a vertex needs 3 coordinates")));
                }
                m.vertices.push([
                    parse_f(path, c[0], &at)?,
                    parse_f(path, c[1], &at)?,
                    parse_f(path, c[2], &at)?,
                ]);
            }
            Some("f") => {
                let nv = m.vertices.len();
                let mut idx = Vec::new();
                for tok in t {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first
                        .parse()
                        .map_err(|_| bad(path, format!("{at}: bad face index '{tok}'")))?;
                    let i0 = if i > 0 {
                        i - 1
                    } else if i < 0 {
                        nv as i64 + i
                    } else {
                        return Err(bad(
                            path,
                            format!("{at}: face index 0 (indices start at 1)"),
                        ));
                    };
                    idx.push(check_index(path, i0, nv, &at)?);
                }
                if idx.len() < 3 {
                    return Err(bad(path, format!("{at}: a face needs at least 3 vertices")));
                }
                fan(&mut m.triangles, &idx);
            }
            _ => {}
        }
    }
    Ok(m)
}

/// Reads an `.stl`, binary when the size matches `84 + 50·n`, else ASCII (`solid` …
/// `vertex x y z` …). Coincident corners are merged so that shared edges are shared.
pub fn read_stl(path: &Path, bytes: &[u8]) -> Result<Mesh> {
    let mut corners: Vec<[f64; 3]> = Vec::new();
    let binary_n = if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        (n.checked_mul(50).and_then(|b| b.checked_add(84)) == Some(bytes.len())).then_some(n)
    } else {
        None
    };
    if let Some(n) = binary_n {
        for t in 0..n {
            let rec = &bytes[84 + 50 * t..84 + 50 * t + 50];
            for v in 0..3 {
                let mut p = [0.0; 3];
                for (a, pa) in p.iter_mut().enumerate() {
                    let o = 12 + 12 * v + 4 * a;
                    let x = f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]) as f64;
                    if !x.is_finite() {
                        return Err(bad(path, format!("triangle {t}: non-finite coordinate")));
                    }
                    *pa = x;
                }
                corners.push(p);
            }
        }
    } else {
        let text = std::str::from_utf8(bytes).map_err(|_| {
            bad(
                path,
                "neither binary STL (size is not 84 + 50·triangles) nor ASCII STL (not text)",
            )
        })?;
        if !text.trim_start().starts_with("solid") {
            return Err(bad(
                path,
                "neither binary STL (size is not 84 + 50·triangles) nor ASCII STL (no 'solid')",
            ));
        }
        for (no, line) in text.lines().enumerate() {
            let mut t = line.split_whitespace();
            if t.next() == Some("vertex") {
                let at = format!("line {}", no + 1);
                let c: Vec<&str> = t.collect();
                if c.len() != 3 {
                    return Err(bad(path, format!("{at}: 'vertex' needs 3 coordinates")));
                }
                corners.push([
                    parse_f(path, c[0], &at)?,
                    parse_f(path, c[1], &at)?,
                    parse_f(path, c[2], &at)?,
                ]);
            }
        }
        if !corners.len().is_multiple_of(3) {
            return Err(bad(
                path,
                format!(
                    "{} vertices: not a multiple of 3 (a facet has 3)",
                    corners.len()
                ),
            ));
        }
    }
    let mut m = Mesh::default();
    let mut seen: HashMap<[u64; 3], u32> = HashMap::new();
    let mut idx = Vec::with_capacity(corners.len());
    for p in corners {
        let key = [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()];
        let i = *seen.entry(key).or_insert_with(|| {
            m.vertices.push(p);
            (m.vertices.len() - 1) as u32
        });
        idx.push(i);
    }
    for c in idx.chunks_exact(3) {
        m.triangles.push([c[0], c[1], c[2]]);
    }
    Ok(m)
}

/// Reads an `.off`: `OFF`, then `nv nf ne`, the vertices, the faces `n i1 … in` (colours after
/// the indices ignored); `#` comments.
pub fn read_off(path: &Path, bytes: &[u8]) -> Result<Mesh> {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty());
    let first = lines.next().ok_or_else(|| bad(path, "empty file"))?;
    let rest_of_first = first
        .strip_prefix("OFF")
        .ok_or_else(|| bad(path, "no 'OFF' header"))?
        .trim()
        .to_string();
    let counts_line = if rest_of_first.is_empty() {
        lines
            .next()
            .ok_or_else(|| bad(path, "missing the counts line 'nv nf ne'"))?
            .to_string()
    } else {
        rest_of_first
    };
    let counts: Vec<usize> = counts_line
        .split_whitespace()
        .map(|t| {
            t.parse()
                .map_err(|_| bad(path, format!("counts '{counts_line}': expected 'nv nf ne'")))
        })
        .collect::<Result<_>>()?;
    if counts.len() < 2 {
        return Err(bad(
            path,
            format!("counts '{counts_line}': expected 'nv nf ne'"),
        ));
    }
    let (nv, nf) = (counts[0], counts[1]);
    if nv > bytes.len() || nf > bytes.len() {
        return Err(bad(
            path,
            format!("{nv} vertices and {nf} faces announced: more than the file can hold"),
        ));
    }
    let mut m = Mesh::default();
    for i in 0..nv {
        let l = lines
            .next()
            .ok_or_else(|| bad(path, format!("truncated: vertex {i} of {nv} missing")))?;
        let c: Vec<&str> = l.split_whitespace().collect();
        if c.len() < 3 {
            return Err(bad(path, format!("vertex {i}: expected 3 coordinates")));
        }
        let at = format!("vertex {i}");
        m.vertices.push([
            parse_f(path, c[0], &at)?,
            parse_f(path, c[1], &at)?,
            parse_f(path, c[2], &at)?,
        ]);
    }
    for f in 0..nf {
        let l = lines
            .next()
            .ok_or_else(|| bad(path, format!("truncated: face {f} of {nf} missing")))?;
        let at = format!("face {f}");
        let t: Vec<&str> = l.split_whitespace().collect();
        let n: usize = t
            .first()
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| bad(path, format!("{at}: expected 'n i1 … in'")))?;
        if n < 3 || t.len() < n + 1 {
            return Err(bad(
                path,
                format!("{at}: expected at least 3 indices after the count, got '{l}'"),
            ));
        }
        let idx = t[1..=n]
            .iter()
            .map(|v| {
                let i: i64 = v
                    .parse()
                    .map_err(|_| bad(path, format!("{at}: bad index '{v}'")))?;
                check_index(path, i, nv, &at)
            })
            .collect::<Result<Vec<_>>>()?;
        fan(&mut m.triangles, &idx);
    }
    Ok(m)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::F64 => 8,
        }
    }
    fn read(self, b: &[u8]) -> f64 {
        match self {
            Ty::I8 => b[0] as i8 as f64,
            Ty::U8 => b[0] as f64,
            Ty::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Ty::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Ty::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Ty::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Ty::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Ty::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

#[derive(Clone, Debug)]
struct Prop {
    name: String,
    /// `Some(count type)` for a list.
    list: Option<Ty>,
    ty: Ty,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

/// Value source for PLY bodies: ASCII tokens or little-endian bytes.
enum Body<'a> {
    Ascii(std::str::SplitWhitespace<'a>),
    Binary(&'a [u8], usize),
}

impl Body<'_> {
    fn next(&mut self, path: &Path, ty: Ty) -> Result<f64> {
        match self {
            Body::Ascii(t) => {
                let tok = t
                    .next()
                    .ok_or_else(|| bad(path, "truncated: the body ends early"))?;
                tok.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(path, format!("body: '{tok}' is not a number")))
            }
            Body::Binary(b, pos) => {
                let n = ty.size();
                if *pos + n > b.len() {
                    return Err(bad(path, "truncated: the binary body ends early"));
                }
                let v = ty.read(&b[*pos..*pos + n]);
                *pos += n;
                if !v.is_finite() {
                    return Err(bad(path, "body: non-finite number"));
                }
                Ok(v)
            }
        }
    }
}

/// Reads a `.ply` (ASCII or binary little-endian): `vertex` x, y, z and `face`
/// `vertex_indices` (or `vertex_index`); other elements and properties are skipped.
pub fn read_ply(path: &Path, bytes: &[u8]) -> Result<Mesh> {
    // Header: up to and including the "end_header" line.
    let marker = b"end_header";
    let hend = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .ok_or_else(|| bad(path, "no 'end_header' line"))?;
    let mut body_start = hend + marker.len();
    while body_start < bytes.len() && bytes[body_start] != b'\n' {
        body_start += 1;
    }
    body_start = (body_start + 1).min(bytes.len());
    let header = String::from_utf8_lossy(&bytes[..hend]);
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(bad(path, "no 'ply' magic line"));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for l in lines {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.as_slice() {
            ["format", f, _] => format = Some(f.to_string()),
            ["element", name, count] => {
                let count: usize = count
                    .parse()
                    .map_err(|_| bad(path, format!("header '{l}': bad element count")))?;
                if count > bytes.len() {
                    return Err(bad(
                        path,
                        format!("header '{l}': more elements than the file can hold"),
                    ));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            ["property", "list", ct, it, name] => {
                let (Some(ct), Some(it)) = (Ty::parse(ct), Ty::parse(it)) else {
                    return Err(bad(path, format!("header '{l}': unknown type")));
                };
                let e = elements.last_mut().ok_or_else(|| {
                    bad(path, format!("header '{l}': property before any element"))
                })?;
                e.props.push(Prop {
                    name: name.to_string(),
                    list: Some(ct),
                    ty: it,
                });
            }
            ["property", ty, name] => {
                let ty = Ty::parse(ty)
                    .ok_or_else(|| bad(path, format!("header '{l}': unknown type")))?;
                let e = elements.last_mut().ok_or_else(|| {
                    bad(path, format!("header '{l}': property before any element"))
                })?;
                e.props.push(Prop {
                    name: name.to_string(),
                    list: None,
                    ty,
                });
            }
            [] | ["comment", ..] | ["obj_info", ..] => {}
            _ => return Err(bad(path, format!("header line '{l}' not understood"))),
        }
    }
    let mut body = match format.as_deref() {
        Some("ascii") => Body::Ascii(
            std::str::from_utf8(&bytes[body_start..])
                .map_err(|_| bad(path, "ASCII body is not text"))?
                .split_whitespace(),
        ),
        Some("binary_little_endian") => Body::Binary(&bytes[body_start..], 0),
        Some(f) => {
            return Err(bad(
                path,
                format!("format '{f}' not supported (ascii and binary_little_endian are)"),
            ))
        }
        None => return Err(bad(path, "no 'format' line in the header")),
    };
    let mut m = Mesh::default();
    let mut faces: Vec<Vec<i64>> = Vec::new();
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let pos: Vec<Option<usize>> = ["x", "y", "z"]
            .iter()
            .map(|n| {
                e.props
                    .iter()
                    .position(|p| p.name == *n && p.list.is_none())
            })
            .collect();
        if is_vertex && pos.iter().any(|p| p.is_none()) {
            return Err(bad(path, "the vertex element lacks an x, y or z property"));
        }
        for _ in 0..e.count {
            let mut v = [0.0; 3];
            for (pi, p) in e.props.iter().enumerate() {
                match p.list {
                    None => {
                        let x = body.next(path, p.ty)?;
                        for a in 0..3 {
                            if pos[a] == Some(pi) {
                                v[a] = x;
                            }
                        }
                    }
                    Some(ct) => {
                        let n = body.next(path, ct)?;
                        if !(0.0..=1e6).contains(&n) {
                            return Err(bad(
                                path,
                                format!("list of {n} items in element '{}'", e.name),
                            ));
                        }
                        let mut items = Vec::with_capacity(n as usize);
                        for _ in 0..n as usize {
                            items.push(body.next(path, p.ty)? as i64);
                        }
                        if is_face && (p.name == "vertex_indices" || p.name == "vertex_index") {
                            faces.push(items);
                        }
                    }
                }
            }
            if is_vertex {
                m.vertices.push(v);
            }
        }
    }
    let nv = m.vertices.len();
    for (f, idx) in faces.iter().enumerate() {
        let at = format!("face {f}");
        if idx.len() < 3 {
            return Err(bad(path, format!("{at}: fewer than 3 vertices")));
        }
        let idx = idx
            .iter()
            .map(|&i| check_index(path, i, nv, &at))
            .collect::<Result<Vec<_>>>()?;
        fan(&mut m.triangles, &idx);
    }
    Ok(m)
}
