//! Netpbm grey maps: 2-D `.pgm` (`P2` ASCII, `P5` binary) and DGtal's 3-D `.pgm3d`
//! (`P2-3D` ASCII, `P3D` binary).
//!
//! Header: magic, `W H` (or `W H D`), maxval, separated by whitespace, `#` comments to the end
//! of the line. Binary data follows the single whitespace byte after maxval: one byte per
//! value when maxval ≤ 255, two bytes big-endian otherwise. Rows are stored in file order
//! (the first row of the file is y = 0), x fastest. Values above maxval are an error, except
//! in binary `P3D` data, where DGtal ignores maxval (its own `cat10.pgm3d` says maxval 1 and
//! stores 0/96). Trailing whitespace after binary data is accepted.
use std::path::Path;

use super::{checked_bytes, checked_voxels, read_file, size_mismatch};
use crate::error::{Error, Result};
use crate::volume::{Image, Values};

/// Reads a 2-D `.pgm` (`P2` or `P5`).
pub fn read_pgm(path: &Path) -> Result<Image> {
    parse_pgm(path, &read_declared(path, b"P5", 2)?)
}

/// Reads a `.pgm3d` (`P2-3D` or `P3D`).
pub fn read_pgm3d(path: &Path) -> Result<Image> {
    parse_pgm3d(path, &read_declared(path, b"P3D", 3)?)
}

/// The longest header read on its own (magic, extents, maxval and comments).
const MAX_HEADER_BYTES: u64 = 1 << 16;
/// The most whitespace accepted after binary data (the whole file is read only within it).
const MAX_TRAILING: u64 = 1 << 16;

/// Reads the file; a binary one (`magic`) whose header says fewer bytes than the file holds
/// (beyond [`MAX_TRAILING`] bytes of whitespace) is refused after reading the header alone.
/// Anything the header alone cannot settle is left to the full parse, which names it.
fn read_declared(path: &Path, magic: &[u8], d: usize) -> Result<Vec<u8>> {
    let (head, size) = super::read_prefix(path, MAX_HEADER_BYTES)?;
    let mut c = Cursor { b: &head, pos: 0 };
    if c.token() == Some(magic) {
        let dims: Option<Vec<usize>> = (0..d).map(|_| c.token().and_then(parse_value)).collect();
        let maxval = c.token().and_then(parse_value);
        // The single whitespace byte after maxval, then the data.
        if let (Some(dims), Some(maxval), true) = (dims, maxval, c.pos < head.len()) {
            let offset = c.pos as u64 + 1;
            let bpv = if maxval > 255 { 2u64 } else { 1 };
            let expected = dims.iter().try_fold(bpv, |a, &x| a.checked_mul(x as u64));
            if let Some(expected) = expected {
                let found = size.saturating_sub(offset);
                if (1..=65535).contains(&maxval) && found > expected.saturating_add(MAX_TRAILING) {
                    return Err(size_mismatch(
                        path,
                        usize::try_from(expected).unwrap_or(usize::MAX),
                        usize::try_from(found).unwrap_or(usize::MAX),
                    ));
                }
            }
        }
    }
    read_file(path)
}

/// Parses the bytes of a 2-D `.pgm`; `path` only names it in errors.
pub fn parse_pgm(path: &Path, bytes: &[u8]) -> Result<Image> {
    let mut c = Cursor { b: bytes, pos: 0 };
    let magic = c.token().unwrap_or(b"");
    let ascii = match magic {
        b"P2" => true,
        b"P5" => false,
        m => return Err(bad_magic(path, m, "P2 or P5")),
    };
    parse_body(path, c, ascii, 2)
}

/// Parses the bytes of a `.pgm3d`; `path` only names it in errors.
pub fn parse_pgm3d(path: &Path, bytes: &[u8]) -> Result<Image> {
    let mut c = Cursor { b: bytes, pos: 0 };
    let magic = c.token().unwrap_or(b"");
    let ascii = match magic {
        b"P2-3D" => true,
        b"P3D" => false,
        m => return Err(bad_magic(path, m, "P2-3D or P3D")),
    };
    parse_body(path, c, ascii, 3)
}

fn bad_magic(path: &Path, m: &[u8], want: &str) -> Error {
    if m.starts_with(b"\xef\xbb\xbf") {
        return Error::format(
            path,
            format!("the file starts with a UTF-8 byte-order mark (EF BB BF) before {want}: save it without one"),
        );
    }
    if m.is_empty() {
        return Error::format(
            path,
            format!("the file is empty or blank (expected {want})"),
        );
    }
    let shown: String = String::from_utf8_lossy(&m[..m.len().min(12)]).into_owned();
    Error::format(
        path,
        format!("unknown magic '{}' (expected {want})", shown.escape_debug()),
    )
}

/// Parses extents, maxval and data after the magic.
fn parse_body(path: &Path, mut c: Cursor, ascii: bool, d: usize) -> Result<Image> {
    let names = ["width", "height", "depth"];
    let mut dims = Vec::with_capacity(d);
    for name in &names[..d] {
        dims.push(c.number(path, name)?);
    }
    let maxval = c.number(path, "maxval")?;
    if maxval == 0 || maxval > 65535 {
        return Err(Error::format(
            path,
            format!("maxval {maxval} is out of range (1 to 65535)"),
        ));
    }
    let n = checked_voxels(path, &dims)?;
    let wide = maxval > 255;
    let values = if ascii {
        ascii_values(path, &mut c, n, maxval, wide)?
    } else {
        // Binary P3D follows DGtal and ignores maxval; P5 follows netpbm.
        let check_max = d == 2;
        binary_values(path, &mut c, n, maxval, wide, check_max)?
    };
    Ok(Image {
        dims,
        values,
        voxel_size: [1.0; 3],
    })
}

/// The ASCII values after the header: exactly `n` decimal numbers ≤ maxval.
fn ascii_values(
    path: &Path,
    c: &mut Cursor,
    n: usize,
    maxval: usize,
    wide: bool,
) -> Result<Values> {
    let rest = c.b.len().saturating_sub(c.pos);
    // Every value takes a digit and a separator (the last one may lack the separator).
    if n > rest / 2 + 1 {
        return Err(Error::format(
            path,
            format!("expected {n} values, but only {rest} bytes of data follow the header"),
        ));
    }
    let mut out: Vec<u16> = Vec::with_capacity(n);
    while let Some(tok) = c.token() {
        if out.len() == n {
            return Err(Error::format(
                path,
                format!("more than the expected {n} values"),
            ));
        }
        let v = parse_value(tok).ok_or_else(|| {
            let shown = String::from_utf8_lossy(&tok[..tok.len().min(20)]).into_owned();
            Error::format(
                path,
                format!(
                    "value {} is not a non-negative integer (voxel {})",
                    shown.escape_debug(),
                    out.len()
                ),
            )
        })?;
        if v > maxval {
            return Err(Error::format(
                path,
                format!("value {v} exceeds maxval {maxval} (voxel {})", out.len()),
            ));
        }
        // v ≤ maxval ≤ 65535.
        out.push(v as u16);
    }
    if out.len() < n {
        return Err(Error::format(
            path,
            format!("expected {n} values, found {}", out.len()),
        ));
    }
    Ok(if wide {
        Values::U16(out)
    } else {
        Values::U8(out.into_iter().map(|v| v as u8).collect())
    })
}

/// The binary values after the header's single whitespace byte.
fn binary_values(
    path: &Path,
    c: &mut Cursor,
    n: usize,
    maxval: usize,
    wide: bool,
    check_max: bool,
) -> Result<Values> {
    match c.b.get(c.pos) {
        None => {}
        Some(b) if b.is_ascii_whitespace() => c.pos += 1,
        Some(_) => {
            return Err(Error::format(
                path,
                "maxval must be followed by a single whitespace byte",
            ))
        }
    }
    let data = c.b.get(c.pos..).unwrap_or(&[]);
    let bpv = if wide { 2 } else { 1 };
    let expected = checked_bytes(path, n, bpv)?;
    let ok = data.len() >= expected && data[expected..].iter().all(|b| b.is_ascii_whitespace());
    if !ok {
        return Err(size_mismatch(path, expected, data.len()));
    }
    let data = &data[..expected];
    let values = if wide {
        Values::U16(
            data.chunks_exact(2)
                .map(|p| u16::from_be_bytes([p[0], p[1]]))
                .collect(),
        )
    } else {
        Values::U8(data.to_vec())
    };
    if check_max {
        if let Some(i) = (0..values.len()).find(|&i| values.get(i) > maxval as u64) {
            return Err(Error::format(
                path,
                format!(
                    "value {} exceeds maxval {maxval} (voxel {i})",
                    values.get(i)
                ),
            ));
        }
    }
    Ok(values)
}

/// A decimal number of at most 9 digits (values are ≤ 65535 anyway).
fn parse_value(tok: &[u8]) -> Option<usize> {
    if tok.is_empty() || !tok.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let digits = tok.iter().skip_while(|&&b| b == b'0').count();
    if digits > 9 {
        return Some(usize::MAX);
    }
    Some(
        tok.iter()
            .fold(0usize, |a, &b| a * 10 + (b - b'0') as usize),
    )
}

/// A position in the header, skipping whitespace and `#` comments.
struct Cursor<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn skip(&mut self) {
        loop {
            while self.b.get(self.pos).is_some_and(u8::is_ascii_whitespace) {
                self.pos += 1;
            }
            if self.b.get(self.pos) == Some(&b'#') {
                while self.b.get(self.pos).is_some_and(|&b| b != b'\n') {
                    self.pos += 1;
                }
            } else {
                return;
            }
        }
    }

    /// The next token, or `None` at the end of the input.
    fn token(&mut self) -> Option<&'a [u8]> {
        self.skip();
        let start = self.pos;
        while self
            .b
            .get(self.pos)
            .is_some_and(|&b| !b.is_ascii_whitespace() && b != b'#')
        {
            self.pos += 1;
        }
        (self.pos > start).then(|| &self.b[start..self.pos])
    }

    /// A header number called `name` in messages.
    fn number(&mut self, path: &Path, name: &str) -> Result<usize> {
        let tok = self
            .token()
            .ok_or_else(|| Error::format(path, format!("header ends before the {name}")))?;
        match parse_value(tok) {
            Some(usize::MAX) => Err(Error::format(path, format!("{name} is too large"))),
            Some(v) => Ok(v),
            None => {
                let shown = String::from_utf8_lossy(&tok[..tok.len().min(20)]).into_owned();
                Err(Error::format(
                    path,
                    format!(
                        "{name} '{}' is not a non-negative integer",
                        shown.escape_debug()
                    ),
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("t.pgm3d")
    }

    #[test]
    fn ascii_and_binary() {
        let a = parse_pgm3d(p(), b"P2-3D\n# c\n2 1 2\n255\n0 1\n# mid\n2 255\n").unwrap();
        let b = parse_pgm3d(p(), b"P3D\n2 1 2\n255\n\x00\x01\x02\xff\n").unwrap();
        assert_eq!(a, b);
        assert_eq!(a.dims, vec![2, 1, 2]);
        let w = parse_pgm(Path::new("t.pgm"), b"P5 2 1 1000 \x03\xe8\x00\x07").unwrap();
        assert_eq!(w.values, Values::U16(vec![1000, 7]));
    }

    #[test]
    fn errors() {
        let cases: &[(&[u8], &str)] = &[
            (b"P2-3D 2 1 1 9 1 10", "exceeds maxval 9"),
            (b"P2-3D 2 1 1 9 1", "expected 2 values, found 1"),
            (b"P2-3D 2 1 1 9 1 2 3", "more than the expected 2"),
            (b"P2-3D 2 1 1 9 1 x", "not a non-negative integer"),
            (b"P2-3D 2 1", "header ends before the depth"),
            (b"P2-3D 2 1 1 0 1 1", "maxval 0"),
            (
                b"P3D 2 1 1 255\n\x00",
                "expected 2 bytes of voxel data, found 1",
            ),
            (
                b"P3D 2 1 1 255\n\x00\x00\x00",
                "expected 2 bytes of voxel data, found 3",
            ),
            (b"P7 2 1 1 255\n", "unknown magic"),
            (b"P2-3D 0 1 1 9\n", "at least one voxel"),
            (b"P2-3D 4096 4096 200 9\n1", "only 2 bytes of data"),
        ];
        for (bytes, want) in cases {
            let e = parse_pgm3d(p(), bytes).unwrap_err().to_string();
            assert!(
                e.contains(want) && e.starts_with("t.pgm3d: "),
                "{want}: {e}"
            );
        }
    }

    #[test]
    fn prefixes_never_panic() {
        let full = b"P2-3D\n# c\n2 1 2\n255\n0 1\n2 255\n";
        for n in 0..full.len() {
            let _ = parse_pgm3d(p(), &full[..n]);
        }
        let bin = b"P5\n2 2\n65535\n\x00\x01\x02\x03\x04\x05\x06\x07";
        for n in 0..bin.len() {
            let _ = parse_pgm(p(), &bin[..n]);
        }
    }
}
