//! The object voxels of the input as a compact list, row by row (x fastest), for the passes
//! that fit spheres to voxels and count lattice points: 2 B per object voxel plus one offset
//! per grid row, instead of per-voxel arrays over the whole grid.
use crate::volume::Grid;
use rayon::prelude::*;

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
    /// Per row, the number of object voxels left of each x (X + 1 entries a row): counts in
    /// a row interval in O(1) for the excess of a sphere.
    prefix: Vec<u16>,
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
        let w = dims[0] + 1;
        let mut prefix = vec![0u16; w * rows];
        prefix.par_chunks_mut(w).enumerate().for_each(|(r, p)| {
            let line = &data[r * dims[0]..(r + 1) * dims[0]];
            let mut n = 0u16;
            for x in 0..dims[0] {
                n += (line[x] != 0) as u16;
                p[x + 1] = n;
            }
        });
        Objects {
            d: grid.d(),
            dims,
            row_start,
            xs,
            prefix,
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

    /// Object voxels of row (y, z) with `x0 ≤ x ≤ x1` (any integers; outside the grid: 0).
    pub fn count_in_row(&self, y: i64, z: i64, x0: i64, x1: i64) -> u64 {
        if y < 0 || z < 0 || y >= self.dims[1] as i64 || z >= self.dims[2] as i64 || x1 < x0 {
            return 0;
        }
        if x1 < 0 || x0 >= self.dims[0] as i64 {
            return 0;
        }
        let w = self.dims[0] + 1;
        let p = &self.prefix[(y as usize + self.dims[1] * z as usize) * w..][..w];
        let a = x0.max(0) as usize;
        let b = (x1 + 1).min(self.dims[0] as i64) as usize;
        (p[b] - p[a]) as u64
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
