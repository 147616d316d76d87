//! Headerless `.raw` volumes: extents and bytes per voxel come from [`ReadOptions`];
//! values are little-endian unsigned integers, x fastest.
use std::path::Path;

use super::{checked_bytes, checked_voxels, decode_le, read_file, size_mismatch, ReadOptions};
use crate::error::{Error, Result};
use crate::volume::Image;

/// Reads a `.raw` file with `opts.raw_dims` (2 or 3 axes) and `opts.raw_bytes` (1, 2, 4, 8).
pub fn read_raw(path: &Path, opts: &ReadOptions) -> Result<Image> {
    let (dims, bytes) = raw_layout(path, opts)?;
    let n = checked_voxels(path, &dims)?;
    let expected = checked_bytes(path, n, bytes)?;
    // Compare with the file length before reading anything.
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if u64::try_from(expected) != Ok(len) {
        return Err(size_mismatch(
            path,
            expected,
            usize::try_from(len).unwrap_or(usize::MAX),
        ));
    }
    let data = read_file(path)?;
    parse_raw(path, &data, &dims, bytes)
}

/// Decodes raw bytes with the given extents and bytes per voxel.
pub fn parse_raw(path: &Path, data: &[u8], dims: &[usize], bytes: usize) -> Result<Image> {
    if ![1, 2, 4, 8].contains(&bytes) {
        return Err(Error::Invalid(format!(
            "{}: raw voxels of {bytes} bytes are not supported (1, 2, 4 or 8)",
            path.display()
        )));
    }
    let n = checked_voxels(path, dims)?;
    let expected = checked_bytes(path, n, bytes)?;
    if data.len() != expected {
        return Err(size_mismatch(path, expected, data.len()));
    }
    Ok(Image {
        dims: dims.to_vec(),
        values: decode_le(data, bytes),
        voxel_size: [1.0; 3],
    })
}

/// The extents and voxel size a `.raw` read needs, or an error saying which is missing.
fn raw_layout(path: &Path, opts: &ReadOptions) -> Result<(Vec<usize>, usize)> {
    let need = |what: &str| {
        Error::Invalid(format!(
            "{}: a .raw file has no header; give {what} (e.g. --raw-dims 64,64,64 --raw-bytes 1)",
            path.display()
        ))
    };
    let dims = opts
        .raw_dims
        .clone()
        .ok_or_else(|| need("its dimensions"))?;
    let bytes = opts.raw_bytes.ok_or_else(|| need("its bytes per voxel"))?;
    if dims.len() != 2 && dims.len() != 3 {
        return Err(Error::Invalid(format!(
            "{}: raw dimensions need 2 or 3 axes, got {}",
            path.display(),
            dims.len()
        )));
    }
    if ![1, 2, 4, 8].contains(&bytes) {
        return Err(Error::Invalid(format!(
            "{}: raw voxels of {bytes} bytes are not supported (1, 2, 4 or 8)",
            path.display()
        )));
    }
    Ok((dims, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Values;

    #[test]
    fn decodes_little_endian() {
        let img = parse_raw(Path::new("a.raw"), &[1, 0, 0, 1], &[2, 1], 2).unwrap();
        assert_eq!(img.values, Values::U16(vec![1, 256]));
        let e = parse_raw(Path::new("a.raw"), &[1, 0, 0], &[2, 1], 2).unwrap_err();
        assert!(e
            .to_string()
            .contains("expected 4 bytes of voxel data, found 3"));
        assert!(parse_raw(Path::new("a.raw"), &[1, 0, 0], &[3, 1], 3).is_err());
    }
}
