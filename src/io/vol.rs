//! `.vol` and `.longvol` volumes (DGtal / simplevol).
//!
//! An ASCII header of `Key: value` lines ends with a line `.`; the voxels follow, x fastest.
//! `.vol` voxels are one byte each, stored raw (`Version: 2`) or as one zlib stream
//! (`Version: 3`). `.longvol` voxels are u64 little-endian (8 bytes) whatever the header's
//! `Lvoxel-Size` says (DGtal writes `Lvoxel-Size: 4`). `Voxel-Size` is the byte size of a
//! voxel in this format, not a spacing, so images read from here have a voxel size of 1.
use std::io::{Read, Write};
use std::path::Path;

use flate2::bufread::ZlibDecoder;

use super::{checked_bytes, checked_voxels, decode_le, read_file, size_mismatch};
use crate::error::{Error, Result};
use crate::volume::{Grid, Image, Values};

/// The most header lines accepted before the `.` line.
const MAX_HEADER_LINES: usize = 64;
/// The longest header line accepted, in bytes.
const MAX_LINE: usize = 256;
/// An upper bound on zlib's compression ratio (deflate tops out near 1032:1).
const MAX_ZLIB_RATIO: usize = 1100;

/// A parsed header: keys in file order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    /// `(key, value)` pairs, values trimmed.
    pub fields: Vec<(String, String)>,
    /// Offset of the first data byte.
    pub data_offset: usize,
}

impl Header {
    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.fields
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Parses the `Key: value` header of a `.vol`/`.longvol` file held in `bytes`.
pub fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    if bytes.is_empty() {
        return Err(Error::format(path, "the file is empty"));
    }
    if bytes.starts_with(b"\xef\xbb\xbf") {
        return Err(Error::format(
            path,
            "the header starts with a UTF-8 byte-order mark (EF BB BF): save it without one",
        ));
    }
    let mut fields: Vec<(String, String)> = Vec::new();
    let mut pos = 0;
    for lineno in 1..=MAX_HEADER_LINES + 1 {
        let rest = bytes.get(pos..).unwrap_or(&[]);
        let window = &rest[..rest.len().min(MAX_LINE + 1)];
        let Some(nl) = window.iter().position(|&b| b == b'\n') else {
            let msg = if rest.len() > MAX_LINE {
                format!("header line {lineno} is longer than {MAX_LINE} bytes (not a .vol header?)")
            } else {
                "header has no end line '.' before the end of the file".to_string()
            };
            return Err(Error::format(path, msg));
        };
        let raw = &window[..nl];
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        if let Some(at) = raw.iter().position(|&b| b == 0) {
            return Err(Error::format(
                path,
                format!(
                    "header line {lineno} holds a NUL byte (at column {})",
                    at + 1
                ),
            ));
        }
        pos += nl + 1;
        if raw == b"." {
            return Ok(Header {
                fields,
                data_offset: pos,
            });
        }
        if lineno > MAX_HEADER_LINES {
            break;
        }
        let line = std::str::from_utf8(raw).map_err(|_| {
            Error::format(
                path,
                format!("header line {lineno} is not text (not a .vol header?)"),
            )
        })?;
        let Some((key, value)) = line.split_once(':') else {
            return Err(Error::format(
                path,
                format!("header line {lineno} '{}' is not 'Key: value'", short(line)),
            ));
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(Error::format(
                path,
                format!("header line {lineno} has an empty key"),
            ));
        }
        if fields.iter().any(|(k, _)| k == key) {
            return Err(Error::format(path, format!("duplicate header key {key}")));
        }
        fields.push((key.to_string(), value.trim().to_string()));
    }
    Err(Error::format(
        path,
        format!("header has no end line '.' within {MAX_HEADER_LINES} lines"),
    ))
}

/// The first 40 characters of `s`, for messages.
fn short(s: &str) -> String {
    let t: String = s.chars().take(40).collect();
    if t.len() < s.len() {
        format!("{t}...")
    } else {
        t
    }
}

/// The value of a required integer key.
fn int_key(path: &Path, h: &Header, key: &str) -> Result<usize> {
    let v = h
        .get(key)
        .ok_or_else(|| Error::format(path, format!("missing header key {key}")))?;
    parse_int(path, key, v)
}

/// Checks that an optional key, when present, is an integer; returns it.
fn opt_int_key(path: &Path, h: &Header, key: &str) -> Result<Option<usize>> {
    h.get(key).map(|v| parse_int(path, key, v)).transpose()
}

/// Parses a header value as a non-negative integer.
fn parse_int(path: &Path, key: &str, v: &str) -> Result<usize> {
    if !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit()) {
        v.parse::<usize>()
            .map_err(|_| Error::format(path, format!("header key {key}: value {v} is too large")))
    } else {
        Err(Error::format(
            path,
            format!(
                "header key {key}: '{}' is not a non-negative integer",
                short(v)
            ),
        ))
    }
}

/// The checked header of a volume: dims, voxel count, version.
struct VolInfo {
    dims: Vec<usize>,
    n: usize,
    version: usize,
    data_offset: usize,
}

/// Validates the keys shared by `.vol` and `.longvol`; `long` selects the `Lvoxel-` names.
fn check_header(path: &Path, bytes: &[u8], long: bool) -> Result<VolInfo> {
    let h = parse_header(path, bytes)?;
    let x = int_key(path, &h, "X")?;
    let y = int_key(path, &h, "Y")?;
    let z = int_key(path, &h, "Z")?;
    let version = int_key(path, &h, "Version")?;
    let (size_key, endian_key) = if long {
        ("Lvoxel-Size", "Lvoxel-Endian")
    } else {
        ("Voxel-Size", "Voxel-Endian")
    };
    // Informative keys: checked to be numbers, otherwise unused.
    for key in [size_key, "Alpha-Color", "Center-X", "Center-Y", "Center-Z"] {
        if let Some(v) = h.get(key) {
            if v.parse::<f64>().map_or(true, |x| !x.is_finite()) {
                return Err(Error::format(
                    path,
                    format!("header key {key}: '{}' is not a number", short(v)),
                ));
            }
        }
    }
    if let Some(e) = opt_int_key(path, &h, endian_key)? {
        if e != 0 {
            return Err(Error::format(
                path,
                format!("{endian_key}: {e} is not supported (only 0, little-endian)"),
            ));
        }
    }
    if let Some(v) = h.get("Int-Endian") {
        if v != "0123" {
            return Err(Error::format(
                path,
                format!("Int-Endian: '{}' is not supported (only 0123)", short(v)),
            ));
        }
    }
    let supported: &[usize] = if long { &[2] } else { &[2, 3] };
    if !supported.contains(&version) {
        let list: Vec<String> = supported.iter().map(|v| v.to_string()).collect();
        return Err(Error::format(
            path,
            format!(
                "unsupported Version {version} (supported: {})",
                list.join(", ")
            ),
        ));
    }
    let dims = vec![x, y, z];
    let n = checked_voxels(path, &dims)?;
    Ok(VolInfo {
        dims,
        n,
        version,
        data_offset: h.data_offset,
    })
}

/// The most bytes a header can take: every accepted line at its longest, and the `.` line.
const MAX_HEADER_BYTES: u64 = ((MAX_HEADER_LINES + 2) * (MAX_LINE + 2)) as u64;

/// Reads the header alone and, for raw voxels (`bytes_per_voxel` per voxel; `None`:
/// compressed), refuses a file whose size is not exactly the header's before its data is
/// read: an 8³ header padded to gigabytes costs one header read, not gigabytes.
fn read_declared(path: &Path, long: bool, bytes_per_voxel: usize) -> Result<Vec<u8>> {
    let (head, size) = super::read_prefix(path, MAX_HEADER_BYTES)?;
    let info = check_header(path, &head, long)?;
    if info.version != 3 || long {
        let expected = checked_bytes(path, info.n, bytes_per_voxel)?;
        let found = size.saturating_sub(info.data_offset as u64);
        if found != expected as u64 {
            return Err(size_mismatch(
                path,
                expected,
                usize::try_from(found).unwrap_or(usize::MAX),
            ));
        }
    }
    read_file(path)
}

/// Reads a `.vol` file (Version 2 or 3).
pub fn read_vol(path: &Path) -> Result<Image> {
    parse_vol(path, &read_declared(path, false, 1)?)
}

/// Parses the bytes of a `.vol` file; `path` only names it in errors.
pub fn parse_vol(path: &Path, bytes: &[u8]) -> Result<Image> {
    let info = check_header(path, bytes, false)?;
    let data = bytes.get(info.data_offset..).unwrap_or(&[]);
    let voxels = if info.version == 3 {
        inflate_exact(path, data, info.n)?
    } else {
        if data.len() != info.n {
            return Err(size_mismatch(path, info.n, data.len()));
        }
        data.to_vec()
    };
    Ok(Image {
        dims: info.dims,
        values: Values::U8(voxels),
        voxel_size: [1.0; 3],
    })
}

/// Reads a `.longvol` file (Version 2, u64 little-endian voxels).
pub fn read_longvol(path: &Path) -> Result<Image> {
    parse_longvol(path, &read_declared(path, true, 8)?)
}

/// Parses the bytes of a `.longvol` file; `path` only names it in errors.
pub fn parse_longvol(path: &Path, bytes: &[u8]) -> Result<Image> {
    let info = check_header(path, bytes, true)?;
    let data = bytes.get(info.data_offset..).unwrap_or(&[]);
    let expected = checked_bytes(path, info.n, 8)?;
    if data.len() != expected {
        return Err(size_mismatch(path, expected, data.len()));
    }
    Ok(Image {
        dims: info.dims,
        values: decode_le(data, 8),
        voxel_size: [1.0; 3],
    })
}

/// Inflates one zlib stream that must hold exactly `expected` bytes.
fn inflate_exact(path: &Path, data: &[u8], expected: usize) -> Result<Vec<u8>> {
    let most = data
        .len()
        .saturating_mul(MAX_ZLIB_RATIO)
        .saturating_add(1024);
    if expected > most {
        return Err(Error::format(
            path,
            format!(
                "expected {expected} bytes of voxel data, but a zlib stream of {} bytes cannot hold more than {most}",
                data.len()
            ),
        ));
    }
    super::check_image_memory(path, expected)?;
    let mut dec = ZlibDecoder::new(data);
    // `expected` is now within what the stream could hold; reserving it up front only maps
    // pages, which stay untouched until the data is actually decoded.
    let mut out = Vec::with_capacity(expected);
    let limit = u64::try_from(expected)
        .unwrap_or(u64::MAX)
        .saturating_add(1);
    (&mut dec)
        .take(limit)
        .read_to_end(&mut out)
        .map_err(|e| Error::format(path, format!("corrupt zlib stream: {e}")))?;
    if out.len() < expected {
        return Err(Error::format(
            path,
            format!(
                "expected {expected} bytes of voxel data, the zlib stream holds only {}",
                out.len()
            ),
        ));
    }
    if out.len() > expected {
        return Err(Error::format(
            path,
            format!("expected {expected} bytes of voxel data, the zlib stream holds more"),
        ));
    }
    let trailing = dec.into_inner().len();
    if trailing > 0 {
        return Err(Error::format(
            path,
            format!("{trailing} bytes of trailing data after the zlib stream"),
        ));
    }
    Ok(out)
}

/// Writes `grid` as a Version 2 `.vol` (values 0/255) through [`super::write_atomic`].
/// Grids of fewer than 3 axes get extents 1 on the missing ones.
pub fn write_vol(path: &Path, grid: &Grid, overwrite: bool) -> Result<()> {
    let [x, y, z] = grid.dims3();
    super::write_atomic(path, overwrite, |w| {
        let header = format!(
            "X: {x}\nY: {y}\nZ: {z}\nVoxel-Size: 1\nAlpha-Color: 0\nVoxel-Endian: 0\nInt-Endian: 0123\nVersion: 2\n.\n"
        );
        let body: Vec<u8> = grid
            .data()
            .iter()
            .map(|&v| if v != 0 { 255 } else { 0 })
            .collect();
        w.write_all(header.as_bytes())
            .and_then(|_| w.write_all(&body))
            .map_err(|e| Error::io(path, e))
    })
}

/// Writes the voxel bytes of a `.vol` with the given version (2 raw, 3 zlib) to `w`;
/// used by tests and tools that need either encoding.
pub fn encode_vol(
    dims: [usize; 3],
    voxels: &[u8],
    version: u32,
    w: &mut dyn Write,
) -> std::io::Result<()> {
    let [x, y, z] = dims;
    write!(
        w,
        "X: {x}\nY: {y}\nZ: {z}\nVoxel-Size: 1\nAlpha-Color: 0\nVoxel-Endian: 0\nInt-Endian: 0123\nVersion: {version}\n.\n"
    )?;
    if version == 3 {
        let mut enc = flate2::write::ZlibEncoder::new(w, flate2::Compression::default());
        enc.write_all(voxels)?;
        enc.finish()?;
        Ok(())
    } else {
        w.write_all(voxels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("t.vol")
    }

    fn vol(header: &str, data: &[u8]) -> Vec<u8> {
        let mut v = header.as_bytes().to_vec();
        v.extend_from_slice(data);
        v
    }

    #[test]
    fn header_parses_and_reads() {
        let bytes = vol("X: 2\nY: 1\nZ: 1\nVersion: 2\n.\n", &[0, 7]);
        let img = parse_vol(p(), &bytes).unwrap();
        assert_eq!(img.dims, vec![2, 1, 1]);
        assert_eq!(img.values, Values::U8(vec![0, 7]));
    }

    #[test]
    fn crlf_header() {
        let bytes = vol("X: 1\r\nY: 1\r\nZ: 1\r\nVersion: 2\r\n.\r\n", &[1]);
        assert!(parse_vol(p(), &bytes).is_ok());
    }

    #[test]
    fn zlib_round_trip() {
        let mut bytes = Vec::new();
        encode_vol([3, 2, 1], &[1, 2, 3, 4, 5, 6], 3, &mut bytes).unwrap();
        let img = parse_vol(p(), &bytes).unwrap();
        assert_eq!(img.values, Values::U8(vec![1, 2, 3, 4, 5, 6]));
        // One byte short in the header: the stream holds more.
        let mut short = Vec::new();
        encode_vol([5, 1, 1], &[1, 2, 3, 4, 5, 6], 3, &mut short).unwrap();
        let e = parse_vol(p(), &short).unwrap_err().to_string();
        assert!(e.contains("holds more"), "{e}");
    }

    #[test]
    fn every_prefix_errors_cleanly() {
        let mut bytes = Vec::new();
        encode_vol([4, 4, 4], &[9; 64], 3, &mut bytes).unwrap();
        for n in 0..bytes.len() {
            assert!(parse_vol(p(), &bytes[..n]).is_err(), "prefix {n}");
        }
        let mut raw = Vec::new();
        encode_vol([4, 4, 4], &[9; 64], 2, &mut raw).unwrap();
        for n in 0..raw.len() {
            assert!(parse_vol(p(), &raw[..n]).is_err(), "prefix {n}");
            assert!(parse_longvol(p(), &raw[..n]).is_err(), "prefix {n}");
        }
    }

    #[test]
    fn header_errors() {
        let cases: &[(&str, &str)] = &[
            ("X: 1\nY: 1\nVersion: 2\n.\n", "missing header key Z"),
            ("X: 1\nY: 1\nZ: 1\n.\n", "missing header key Version"),
            (
                "X: -1\nY: 1\nZ: 1\nVersion: 2\n.\n",
                "not a non-negative integer",
            ),
            (
                "X: 1\nX: 1\nY: 1\nZ: 1\nVersion: 2\n.\n",
                "duplicate header key X",
            ),
            ("X 1\nY: 1\nZ: 1\nVersion: 2\n.\n", "is not 'Key: value'"),
            ("X: 1\nY: 1\nZ: 1\nVersion: 7\n.\n", "unsupported Version 7"),
            (
                "X: 1\nY: 1\nZ: 1\nVersion: 2\nVoxel-Endian: 1\n.\n",
                "Voxel-Endian",
            ),
            ("X: 1\nY: 1\nZ: 1\nVersion: 2\n", "no end line"),
        ];
        for (h, want) in cases {
            let e = parse_vol(p(), &vol(h, &[0])).unwrap_err().to_string();
            assert!(e.contains(want) && e.starts_with("t.vol: "), "{h:?}: {e}");
        }
    }
}
