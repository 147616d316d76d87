//! Readers and writers of volume files.
//!
//! Reading dispatches on the file extension: `.vol` (DGtal/simplevol, Version 2 raw bytes or
//! Version 3 zlib), `.longvol` (u64 voxels), `.pgm3d` (`P2-3D` ASCII, `P3D` binary), `.pgm`
//! (2-D `P2`/`P5`) and `.raw` (headerless, dims and voxel size given in [`ReadOptions`]).
//! Every malformed input gives one [`Error::Format`] line naming the file and the problem;
//! sizes announced by a header are validated with [`check_dims`] and against the bytes
//! actually present before anything is allocated.
use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{check_dims, Grid, Image};

pub mod atomic;
pub mod pgm;
pub mod raw;
pub mod vol;

pub use atomic::{check_writable, same_file, stage, stage_output, write_atomic, Staged};
pub use vol::write_vol;

/// The file extensions [`read_image`] understands (lower case, without the dot).
pub const EXTENSIONS: &[&str] = &["vol", "longvol", "pgm3d", "pgm", "raw"];

/// Options for inputs whose header does not say everything (`.raw`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Extents of a `.raw` volume (2 or 3 axes, x first).
    pub raw_dims: Option<Vec<usize>>,
    /// Bytes per voxel of a `.raw` volume: 1, 2, 4 or 8 (little-endian).
    pub raw_bytes: Option<usize>,
}

/// Reads a grey-level image, choosing the format from the extension of `path`.
pub fn read_image(path: &Path, opts: &ReadOptions) -> Result<Image> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("vol") => vol::read_vol(path),
        Some("longvol") => vol::read_longvol(path),
        Some("pgm3d") => pgm::read_pgm3d(path),
        Some("pgm") => pgm::read_pgm(path),
        Some("raw") => raw::read_raw(path, opts),
        other => {
            let what = match other {
                Some(e) => format!("unknown extension '.{e}'"),
                None => "no file extension".to_string(),
            };
            let list: Vec<String> = EXTENSIONS.iter().map(|e| format!(".{e}")).collect();
            Err(Error::format(
                path,
                format!("{what}: supported formats are {}", list.join(", ")),
            ))
        }
    }
}

/// Reads an image and keeps the voxels whose value is above `threshold`.
pub fn read_grid(path: &Path, opts: &ReadOptions, threshold: u64) -> Result<Grid> {
    read_image(path, opts)?.threshold(threshold)
}

/// Reads a whole regular file, mapping failures to [`Error::Io`]. A FIFO or device is refused
/// before it is read (it could block or never end), the size is checked against the host
/// memory budget before anything is allocated, and never more than the size it had when it
/// was opened is read.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>> {
    let (f, meta) = crate::provenance::open_regular(path)?;
    read_opened(path, f, meta.len())
}

/// Reads at most `len` bytes of an opened file (the whole of it, once its size is checked).
fn read_opened(path: &Path, f: std::fs::File, len: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    crate::limits::check_host(&format!("reading {}", path.display()), len)?;
    let cap = usize::try_from(len)
        .map_err(|_| Error::format(path, format!("{len} bytes do not fit the address space")))?;
    let mut buf = Vec::new();
    buf.try_reserve_exact(cap)
        .map_err(|_| Error::Memory(format!("reading {} needs {len} bytes", path.display())))?;
    f.take(len)
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(path, e))?;
    Ok(buf)
}

/// Reads the first `len` bytes of a regular file at most (a header), with its full size.
pub(crate) fn read_prefix(path: &Path, len: u64) -> Result<(Vec<u8>, u64)> {
    use std::io::Read;
    let (f, meta) = crate::provenance::open_regular(path)?;
    let mut buf = Vec::new();
    f.take(len.min(meta.len()))
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(path, e))?;
    Ok((buf, meta.len()))
}

/// [`check_dims`], with its error turned into a format error of `path`.
pub(crate) fn checked_voxels(path: &Path, dims: &[usize]) -> Result<usize> {
    check_dims(dims).map_err(|e| Error::format(path, e.to_string()))
}

/// `n * bytes`, as a format error of `path` when it overflows.
pub(crate) fn checked_bytes(path: &Path, n: usize, bytes: usize) -> Result<usize> {
    n.checked_mul(bytes).ok_or_else(|| {
        Error::format(
            path,
            format!("{n} voxels of {bytes} bytes overflow the address space"),
        )
    })
}

/// Checks, before a reader inflates them, that the `bytes` of an image's values fit the host
/// memory budget ([`crate::limits`]). Uncompressed formats need no check: their data is
/// already in memory and is checked against the header's size first.
pub(crate) fn check_image_memory(path: &Path, bytes: usize) -> Result<()> {
    crate::limits::check_host(&format!("reading {}", path.display()), bytes as u64)
}

/// The standard message for a data section of the wrong length.
pub(crate) fn size_mismatch(path: &Path, expected: usize, found: usize) -> Error {
    Error::format(
        path,
        format!("expected {expected} bytes of voxel data, found {found}"),
    )
}

/// Decodes `n` little-endian unsigned integers of `bytes` bytes each (1, 2, 4 or 8) from
/// `data`, whose length the caller has checked to be exactly `n * bytes`.
pub(crate) fn decode_le(data: &[u8], bytes: usize) -> crate::volume::Values {
    use crate::volume::Values;
    match bytes {
        1 => Values::U8(data.to_vec()),
        2 => Values::U16(
            data.chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect(),
        ),
        4 => Values::U32(
            data.chunks_exact(4)
                .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        ),
        _ => Values::U64(
            data.chunks_exact(8)
                .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
        ),
    }
}
