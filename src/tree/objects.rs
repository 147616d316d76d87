//! The object voxels of the input as a compact list, row by row (x fastest), for the passes
//! that fit spheres to voxels and count lattice points: 2 B per object voxel, one offset per
//! grid row, and the rows as bits with a running count per byte (a rank structure: 4 B per
//! 8 grid voxels, small enough to stay in cache while spheres are counted).
use crate::volume::Grid;
use rayon::prelude::*;

/// Set bits of every byte.
const BITS: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = (i as u8).count_ones() as u8;
        i += 1;
    }
    t
};

/// Object voxels, sorted by linear index (x fastest, then y, then z).
pub struct Objects {
    /// Dimension of the input (1, 2 or 3).
    pub d: usize,
    /// Extents padded to three axes.
    pub dims: [usize; 3],
    /// `row_start[y + Y·z] ..row_start[y + Y·z + 1]` are the voxels of row (y, z).
    pub row_start: Vec<u32>,
    /// x of every object voxel.
    pub xs: Vec<u16>,
    /// Rank words per row: `X / 8 + 1` (the last holds the row's end, so `rank(X)` needs no
    /// test).
    bytes: usize,
    /// Per row and 8 grid voxels: the row's object voxels before them (high 24 bits) and
    /// theirs as bits (low 8 bits, bit `x % 8` for voxel `x`). With a table of bit counts,
    /// the count of a row interval is two look-ups, each of one word (no popcount
    /// instruction needed; the excess of every candidate sphere counts hundreds of rows).
    rank: Vec<u32>,
}

impl Objects {
    /// The object voxels of `grid`.
    pub fn from_grid(grid: &Grid) -> Objects {
        let dims = grid.dims3();
        let data = grid.data();
        let rows = dims[1] * dims[2];
        let per_row: Vec<Vec<u16>> = (0..rows)
            .into_par_iter()
            .map(|r| {
                let line = &data[r * dims[0]..(r + 1) * dims[0]];
                (0..dims[0])
                    .filter(|&x| line[x] != 0)
                    .map(|x| x as u16)
                    .collect()
            })
            .collect();
        let mut row_start = Vec::with_capacity(rows + 1);
        let mut xs = Vec::with_capacity(per_row.iter().map(Vec::len).sum());
        row_start.push(0);
        for r in per_row {
            xs.extend_from_slice(&r);
            row_start.push(xs.len() as u32);
        }
        let bytes = dims[0] / 8 + 1;
        let mut rank = vec![0u32; bytes * rows];
        rank.par_chunks_mut(bytes).enumerate().for_each(|(r, c)| {
            let line = &data[r * dims[0]..(r + 1) * dims[0]];
            for (x, &v) in line.iter().enumerate() {
                c[x / 8] |= ((v != 0) as u32) << (x % 8);
            }
            let mut n = 0u32;
            for w in c.iter_mut() {
                let b = *w;
                *w |= n << 8;
                n += b.count_ones();
            }
        });
        Objects {
            d: grid.d(),
            dims,
            row_start,
            xs,
            bytes,
            rank,
        }
    }

    /// Number of object voxels.
    pub fn len(&self) -> usize {
        self.xs.len()
    }

    /// Number of grid rows.
    pub fn rows(&self) -> usize {
        self.dims[1] * self.dims[2]
    }

    /// (y, z) of row `r`.
    pub fn row_yz(&self, r: usize) -> (i64, i64) {
        ((r % self.dims[1]) as i64, (r / self.dims[1]) as i64)
    }

    /// Voxel indices (into `xs`) of row `r`.
    pub fn row(&self, r: usize) -> std::ops::Range<usize> {
        self.row_start[r] as usize..self.row_start[r + 1] as usize
    }

    /// Object voxels of row (y, z) with `x0 ≤ x ≤ x1` (any integers; outside the grid: 0): the
    /// tests' reference (the counting passes take a [`Plane`] once per plane).
    #[cfg(test)]
    pub fn count_in_row(&self, y: i64, z: i64, x0: i64, x1: i64) -> u64 {
        self.plane(z).map_or(0, |p| p.count(y, x0, x1))
    }

    /// The rank words of plane `z` (`None` outside the grid), for counting many rows of one
    /// plane with the plane's checks made once.
    #[inline]
    pub fn plane(&self, z: i64) -> Option<Plane<'_>> {
        if z < 0 || z >= self.dims[2] as i64 {
            return None;
        }
        let per = self.dims[1] * self.bytes;
        let at = z as usize * per;
        Some(Plane {
            words: &self.rank[at..at + per],
            bytes: self.bytes,
            y_len: self.dims[1] as i64,
            x_len: self.dims[0] as i64,
        })
    }

    /// Linear grid index of every object voxel, in list order.
    pub fn linear_indices(&self) -> Vec<u32> {
        let mut out = Vec::with_capacity(self.len());
        for r in 0..self.rows() {
            let base = (r * self.dims[0]) as u32;
            out.extend(self.xs[self.row(r)].iter().map(|&x| base + x as u32));
        }
        out
    }

    /// Rows split into about `4 × threads` chunks of similar voxel counts, for parallel passes.
    pub fn chunks(&self) -> Vec<std::ops::Range<usize>> {
        let n = (rayon::current_num_threads() * 4).max(1);
        let per = self.len().div_ceil(n).max(1);
        let mut out = Vec::new();
        let mut start = 0;
        for r in 0..self.rows() {
            if (self.row_start[r + 1] - self.row_start[start]) as usize >= per {
                out.push(start..r + 1);
                start = r + 1;
            }
        }
        if start < self.rows() {
            out.push(start..self.rows());
        }
        out
    }
}

/// One plane of [`Objects`]' rank words.
pub struct Plane<'a> {
    words: &'a [u32],
    bytes: usize,
    y_len: i64,
    x_len: i64,
}

impl Plane<'_> {
    /// Object voxels of row `y` with `x0 ≤ x ≤ x1` (any integers; outside the grid: 0).
    #[inline(always)]
    pub fn count(&self, y: i64, x0: i64, x1: i64) -> u64 {
        let a = x0.max(0);
        let b = (x1 + 1).min(self.x_len);
        if y < 0 || y >= self.y_len || a >= b {
            return 0;
        }
        let at = y as usize * self.bytes;
        let words = &self.words[at..at + self.bytes];
        let rank = |x: usize| {
            let (e, k) = (words[x / 8], x % 8);
            (e >> 8) as u64 + BITS[(e as u8 & ((1u8 << k) - 1)) as usize] as u64
        };
        rank(b as usize) - rank(a as usize)
    }
}
