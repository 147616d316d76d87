//! Grids: raw images as read from files, and binary objects (d = 1, 2 or 3, x fastest).
use crate::error::{Error, Result};

/// The largest supported extent of one axis. Every kernel intermediate is an `i32`; the largest
/// one is the Meijster separator numerator, bounded by `28 n²` in the doubled coordinates of
/// the error pass, which stays below 2³¹ for n ≤ 8760. 4096 leaves room for grown radii.
pub const MAX_AXIS: usize = 4096;
/// The largest supported number of voxels: labels are `u32` linear indices, `u32::MAX` = none.
pub const MAX_VOXELS: usize = (u32::MAX - 1) as usize;

/// Validates dimensions; returns the number of voxels.
pub fn check_dims(dims: &[usize]) -> Result<usize> {
    let bad = |msg: &str| Error::Dims {
        dims: dims.to_vec(),
        msg: msg.to_string(),
    };
    if dims.is_empty() || dims.len() > 3 {
        return Err(bad("between 1 and 3 axes are supported"));
    }
    if dims.iter().any(|&n| n == 0) {
        return Err(bad("every axis needs at least one voxel"));
    }
    if let Some(&n) = dims.iter().find(|&&n| n > MAX_AXIS) {
        return Err(bad(&format!(
            "axis of {n} voxels exceeds the supported maximum {MAX_AXIS}"
        )));
    }
    let mut total: usize = 1;
    for &n in dims {
        total = total
            .checked_mul(n)
            .ok_or_else(|| bad("voxel count overflows"))?;
    }
    if total > MAX_VOXELS {
        return Err(bad(&format!(
            "{total} voxels exceed the supported maximum {MAX_VOXELS}"
        )));
    }
    Ok(total)
}

/// A binary object on a regular grid of dimension `d = dims.len()`; voxel order x fastest.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Grid {
    dims: Vec<usize>,
    data: Vec<u8>,
}

impl Grid {
    /// An all-background grid.
    pub fn new(dims: &[usize]) -> Result<Self> {
        let n = check_dims(dims)?;
        Ok(Grid {
            dims: dims.to_vec(),
            data: vec![0; n],
        })
    }

    /// A grid from 0/1 (or any nonzero = inside) bytes.
    pub fn from_data(dims: &[usize], data: Vec<u8>) -> Result<Self> {
        let n = check_dims(dims)?;
        if data.len() != n {
            return Err(Error::Dims {
                dims: dims.to_vec(),
                msg: format!("{} values given for {n} voxels", data.len()),
            });
        }
        let data = data.into_iter().map(|v| (v != 0) as u8).collect();
        Ok(Grid {
            dims: dims.to_vec(),
            data,
        })
    }

    /// A grid whose voxel `p` is inside iff `f(p)` (coordinates padded to 3 with zeros).
    pub fn from_fn(dims: &[usize], f: impl Fn([usize; 3]) -> bool) -> Result<Self> {
        let mut g = Grid::new(dims)?;
        for i in 0..g.len() {
            let c = g.coords(i);
            g.data[i] = f(c) as u8;
        }
        Ok(g)
    }

    /// Axis extents (length d).
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }
    /// Dimension d.
    pub fn d(&self) -> usize {
        self.dims.len()
    }
    /// Extents padded to 3 axes with 1.
    pub fn dims3(&self) -> [usize; 3] {
        dims3(&self.dims)
    }
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.data.len()
    }
    /// True when the grid has no voxel (never: dims are nonzero).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// One byte per voxel, 1 = inside.
    pub fn data(&self) -> &[u8] {
        &self.data
    }
    /// Mutable voxel bytes; callers keep them 0/1.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }
    /// Whether voxel `i` (linear index) is inside.
    pub fn get(&self, i: usize) -> bool {
        self.data[i] != 0
    }
    /// Sets voxel `i`.
    pub fn set(&mut self, i: usize, v: bool) {
        self.data[i] = v as u8;
    }
    /// Number of inside voxels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&v| v != 0).count()
    }
    /// Coordinates of linear index `i`, padded to 3.
    pub fn coords(&self, i: usize) -> [usize; 3] {
        coords(self.dims3(), i)
    }
    /// Linear index of coordinates (padded to 3).
    pub fn index(&self, c: [usize; 3]) -> usize {
        index(self.dims3(), c)
    }
}

/// Pads extents to 3 axes with 1.
pub fn dims3(dims: &[usize]) -> [usize; 3] {
    let mut d = [1; 3];
    d[..dims.len()].copy_from_slice(dims);
    d
}

/// Coordinates of linear index `i` in a grid of extents `d` (x fastest).
pub fn coords(d: [usize; 3], i: usize) -> [usize; 3] {
    [i % d[0], (i / d[0]) % d[1], i / (d[0] * d[1])]
}

/// Linear index of `c` in a grid of extents `d` (x fastest).
pub fn index(d: [usize; 3], c: [usize; 3]) -> usize {
    c[0] + d[0] * (c[1] + d[1] * c[2])
}

/// Voxel values as stored in a file.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// 8-bit values.
    U8(Vec<u8>),
    /// 16-bit values.
    U16(Vec<u16>),
    /// 32-bit values.
    U32(Vec<u32>),
    /// 64-bit values.
    U64(Vec<u64>),
}

impl Values {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Values::U8(v) => v.len(),
            Values::U16(v) => v.len(),
            Values::U32(v) => v.len(),
            Values::U64(v) => v.len(),
        }
    }
    /// True when there is no value.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Value `i` widened to u64.
    pub fn get(&self, i: usize) -> u64 {
        match self {
            Values::U8(v) => v[i] as u64,
            Values::U16(v) => v[i] as u64,
            Values::U32(v) => v[i] as u64,
            Values::U64(v) => v[i],
        }
    }
    /// The largest value (0 when empty).
    pub fn max(&self) -> u64 {
        (0..self.len()).map(|i| self.get(i)).max().unwrap_or(0)
    }
}

/// A grey-level image as read from a file, before thresholding.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Axis extents (length d).
    pub dims: Vec<usize>,
    /// Values, x fastest.
    pub values: Values,
    /// Voxel size along each axis (world units per voxel), 1 when the file says nothing.
    pub voxel_size: [f64; 3],
}

impl Image {
    /// The object `value > threshold`.
    pub fn threshold(&self, threshold: u64) -> Result<Grid> {
        let n = check_dims(&self.dims)?;
        if self.values.len() != n {
            return Err(Error::Dims {
                dims: self.dims.clone(),
                msg: format!("{} values for {n} voxels", self.values.len()),
            });
        }
        let data = match &self.values {
            Values::U8(v) => v.iter().map(|&x| (x as u64 > threshold) as u8).collect(),
            Values::U16(v) => v.iter().map(|&x| (x as u64 > threshold) as u8).collect(),
            Values::U32(v) => v.iter().map(|&x| (x as u64 > threshold) as u8).collect(),
            Values::U64(v) => v.iter().map(|&x| (x > threshold) as u8).collect(),
        };
        Ok(Grid {
            dims: self.dims.clone(),
            data,
        })
    }
}
