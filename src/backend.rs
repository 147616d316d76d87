//! The per-voxel stages behind one interface, so the level loop in [`crate::tree`] reads the
//! same on every device. [`CpuBackend`] runs the CPU twins in [`crate::cpu`]; the GPU backend
//! (`crate::gpu`) runs the WGSL kernels and keeps its fields on the device.
use crate::cpu::edt::edt;
use crate::cpu::or_reduce::or_reduce;
use crate::cpu::power::power_labels_rdma;
use crate::cpu::reverse::{hamming_counts, inside, reverse_values};
use crate::error::{Error, Result};
use crate::medial::Ball;
use crate::medial::Border;
use crate::medial::Scale;
use crate::medial::Site;
use crate::volume::{dims3, Grid};
use std::time::{Duration, Instant};

/// A per-voxel stage of a backend, as timed when profiling is on
/// ([`Backend::set_profiling`]). The GPU records its kernels (`EdtFirst` ... `HammingPass`);
/// the CPU its twins, some of which fuse several kernels (`Edt`, `PowerRdma`,
/// `ReverseValues`, `HammingCounts`) and its host copies (`Upload`, `Download`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// A grid put on the backend (CPU: a copy).
    Upload,
    /// A field brought back (CPU: a copy).
    Download,
    /// OR reduction.
    OrReduce,
    /// The whole squared EDT (CPU).
    Edt,
    /// First EDT pass, along x (GPU).
    EdtFirst,
    /// Later EDT passes (GPU).
    EdtPass,
    /// Power labeling with the RDMA marked in its last pass (CPU).
    PowerRdma,
    /// One power-labeling pass (GPU; the last one marks the RDMA).
    PowerPass,
    /// Compaction of the RDMA marks when their list overflowed (GPU).
    RdmaCompact,
    /// Labels at given voxels.
    Gather,
    /// Initial values of the reverse transform (GPU: fill and scatter).
    BallScatter,
    /// The reverse transform's values: scatter and every pass (CPU).
    ReverseValues,
    /// One reverse-transform pass (GPU).
    ReversePass,
    /// The inside test of the union of balls.
    Inside,
    /// The object packed into bits (GPU, once per object).
    ObjectBits,
    /// The last reverse pass fused with the Hamming counts (GPU).
    HammingPass,
    /// The Hamming counts, all passes (CPU).
    HammingCounts,
    /// Lattice points and object voxels inside a fitted level's spheres (GPU).
    UnionCount,
}

impl Stage {
    /// Every stage.
    pub const ALL: [Stage; 18] = [
        Stage::Upload,
        Stage::Download,
        Stage::OrReduce,
        Stage::Edt,
        Stage::EdtFirst,
        Stage::EdtPass,
        Stage::PowerRdma,
        Stage::PowerPass,
        Stage::RdmaCompact,
        Stage::Gather,
        Stage::BallScatter,
        Stage::ReverseValues,
        Stage::ReversePass,
        Stage::Inside,
        Stage::ObjectBits,
        Stage::HammingPass,
        Stage::HammingCounts,
        Stage::UnionCount,
    ];

    /// Its name in reports (the GPU's are its kernels' file stems).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Upload => "upload",
            Stage::Download => "download",
            Stage::OrReduce => "or_reduce",
            Stage::Edt => "edt",
            Stage::EdtFirst => "edt_first",
            Stage::EdtPass => "edt_pass",
            Stage::PowerRdma => "power_rdma",
            Stage::PowerPass => "power_pass",
            Stage::RdmaCompact => "rdma_compact",
            Stage::Gather => "gather",
            Stage::BallScatter => "ball_scatter",
            Stage::ReverseValues => "reverse_values",
            Stage::ReversePass => "reverse_pass",
            Stage::Inside => "inside",
            Stage::ObjectBits => "object_bits",
            Stage::HammingPass => "hamming_pass",
            Stage::HammingCounts => "hamming",
            Stage::UnionCount => "union_count",
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// Wall time of one stage, recorded when profiling is on ([`Backend::set_profiling`]).
#[derive(Clone, Debug, PartialEq)]
pub struct StageTime {
    /// The stage.
    pub stage: Stage,
    /// Extents of the grid it ran on.
    pub dims: Vec<usize>,
    /// Start to completion, host clock (GPU: submission to completion).
    pub time: Duration,
}

/// Per-voxel stages on one device. Fields and labels stay where the backend keeps them; only
/// sphere lists, gathered labels and counts come back to the host.
pub trait Backend {
    /// An occupancy grid held by the backend.
    type Field;
    /// DT² and power labels of one level, held by the backend.
    type Labels;

    /// Human-readable device description (adapter and driver for the GPU).
    fn describe(&self) -> String;
    /// Memory a build needs per finest voxel (checked by [`crate::tree::build`] before it
    /// allocates anything).
    fn memory_need(&self) -> crate::limits::Need;
    /// Bytes of device memory, when the backend knows them (a Vulkan device-local heap).
    fn device_memory(&self) -> Option<u64> {
        None
    }
    /// Extents of a field.
    fn field_dims(&self, f: &Self::Field) -> Vec<usize>;
    /// Puts a grid on the backend.
    fn upload(&mut self, grid: &Grid) -> Result<Self::Field>;
    /// Brings a field back.
    fn download(&mut self, f: &Self::Field) -> Result<Grid>;
    /// Squared EDT alone (the `edt` command).
    fn edt(&mut self, f: &Self::Field, border: Border) -> Result<Vec<i32>>;
    /// DT², power labels and the RDMA (balls in increasing index order) of a field.
    fn medial_axis(&mut self, f: &Self::Field, border: Border)
        -> Result<(Self::Labels, Vec<Ball>)>;
    /// DT² of an analysed level.
    fn read_dt(&mut self, l: &Self::Labels) -> Result<Vec<i32>>;
    /// Final power values and labels of every voxel.
    fn read_labels(&mut self, l: &Self::Labels) -> Result<(Vec<i32>, Vec<u32>)>;
    /// Labels at the given linear indices.
    fn labels_at(&mut self, l: &Self::Labels, points: &[u32]) -> Result<Vec<u32>>;
    /// OR reduction by `factor`.
    fn or_reduce(&mut self, f: &Self::Field, factor: usize) -> Result<Self::Field>;
    /// Union of open balls `|q − c|² < weight` with centres on a grid of extents `dims`.
    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<Self::Field>;
    /// Hamming counts `(extra, missed)` of the union `min (X_q − P_c)² − W_c < 0` against
    /// `object` on the object's grid; sites on a lattice of extents `site_dims`, placed by `sc`.
    fn hamming(
        &mut self,
        object: &Self::Field,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)>;

    /// `(lattice points, object voxels)` inside the union of the closed balls
    /// `|Q·q − c|² ≤ r2` (`[cx, cy, cz, r2]`, centre in 1/8 voxel, squared radius in 1/64,
    /// over the whole lattice, `object`'s grid or not), counted on the backend; `None` when
    /// this backend leaves the count to the host (the default, and the CPU backend's: the
    /// host's row-interval count is faster there).
    fn union_count(
        &mut self,
        _object: &Self::Field,
        _balls: &[[i64; 4]],
    ) -> Result<Option<(u64, u64)>> {
        Ok(None)
    }

    /// When on, every stage is timed alone ([`Backend::take_timings`]); on the GPU each is
    /// then submitted and waited for alone (slower: no overlap between stages). Off by
    /// default; the default does nothing.
    fn set_profiling(&mut self, _on: bool) {}
    /// Stage times recorded since the last call (profiling only).
    fn take_timings(&mut self) -> Vec<StageTime> {
        Vec::new()
    }
}

/// Checks that every site lies in a grid of `n` voxels (both backends call this).
pub fn check_sites(n: usize, sites: &[Site]) -> Result<()> {
    match sites.iter().find(|s| s.index as usize >= n) {
        Some(s) => Err(Error::Invalid(format!(
            "ball centre {} outside a grid of {n} voxels",
            s.index
        ))),
        None => Ok(()),
    }
}

/// Checks a resampling scale (both backends call this).
pub fn check_scale(sc: Scale) -> Result<()> {
    if sc.qs < 1 || sc.ps < 1 {
        return Err(Error::Invalid(format!(
            "scale {sc:?}: qs and ps must be positive"
        )));
    }
    Ok(())
}

/// Checks a reduction factor (both backends call this).
pub fn check_factor(factor: usize) -> Result<()> {
    if factor == 0 || factor > crate::volume::MAX_AXIS {
        return Err(Error::Invalid(format!(
            "reduction factor {factor}: expected 1..={}",
            crate::volume::MAX_AXIS
        )));
    }
    Ok(())
}

/// The CPU twins, multi-threaded with rayon.
///
/// Profiling ([`Backend::set_profiling`]) is per thread: the backend is a unit value (callers
/// write `CpuBackend`), so its switch and its recorded [`StageTime`]s live in a thread-local,
/// shared by the `CpuBackend`s of one thread.
#[derive(Default)]
pub struct CpuBackend;

thread_local! {
    /// Stage times of the CPU backend on this thread; `None` when profiling is off.
    static CPU_TIMINGS: std::cell::RefCell<Option<Vec<StageTime>>> =
        const { std::cell::RefCell::new(None) };
}

impl CpuBackend {
    /// Runs `f` as `stage` on a grid of `dims`, timed when profiling.
    fn timed<T>(&mut self, stage: Stage, dims: &[usize], f: impl FnOnce() -> T) -> T {
        if CPU_TIMINGS.with(|t| t.borrow().is_none()) {
            return f();
        }
        let t = Instant::now();
        let r = f();
        let time = t.elapsed();
        CPU_TIMINGS.with(|t| {
            if let Some(v) = t.borrow_mut().as_mut() {
                v.push(StageTime {
                    stage,
                    dims: dims.to_vec(),
                    time,
                });
            }
        });
        r
    }
}

/// One analysed level on the CPU.
pub struct CpuLabels {
    /// Extents of the grid (x fastest).
    pub dims: Vec<usize>,
    /// Squared Euclidean distance transform (DT²) of every voxel.
    pub dt: Vec<i32>,
    /// Final power value of every voxel.
    pub val: Vec<i32>,
    /// Power label of every voxel (index of its RDMA ball).
    pub lab: Vec<u32>,
}

impl Backend for CpuBackend {
    type Field = Grid;
    type Labels = CpuLabels;

    fn memory_need(&self) -> crate::limits::Need {
        crate::limits::Need {
            backend: "cpu",
            host: CPU_BYTES_PER_VOXEL,
            device: 0,
        }
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
    fn field_dims(&self, f: &Grid) -> Vec<usize> {
        f.dims().to_vec()
    }
    fn upload(&mut self, grid: &Grid) -> Result<Grid> {
        Ok(self.timed(Stage::Upload, grid.dims(), || grid.clone()))
    }
    fn download(&mut self, f: &Grid) -> Result<Grid> {
        Ok(self.timed(Stage::Download, f.dims(), || f.clone()))
    }
    fn edt(&mut self, f: &Grid, border: Border) -> Result<Vec<i32>> {
        self.timed(Stage::Edt, f.dims(), || edt(f, border))
    }
    fn medial_axis(&mut self, f: &Grid, border: Border) -> Result<(CpuLabels, Vec<Ball>)> {
        let dt = self.timed(Stage::Edt, f.dims(), || edt(f, border))?;
        let (val, lab, balls) = self.timed(Stage::PowerRdma, f.dims(), || {
            power_labels_rdma(f.dims3(), f.d(), &dt)
        });
        Ok((
            CpuLabels {
                dims: f.dims().to_vec(),
                dt,
                val,
                lab,
            },
            balls,
        ))
    }
    fn read_dt(&mut self, l: &CpuLabels) -> Result<Vec<i32>> {
        Ok(l.dt.clone())
    }
    fn read_labels(&mut self, l: &CpuLabels) -> Result<(Vec<i32>, Vec<u32>)> {
        Ok((l.val.clone(), l.lab.clone()))
    }
    fn labels_at(&mut self, l: &CpuLabels, points: &[u32]) -> Result<Vec<u32>> {
        self.timed(Stage::Gather, &l.dims, || {
            points
                .iter()
                .map(|&p| {
                    l.lab.get(p as usize).copied().ok_or_else(|| {
                        Error::Invalid(format!(
                            "label query {p} outside a grid of {} voxels",
                            l.lab.len()
                        ))
                    })
                })
                .collect()
        })
    }
    fn or_reduce(&mut self, f: &Grid, factor: usize) -> Result<Grid> {
        check_factor(factor)?;
        self.timed(Stage::OrReduce, f.dims(), || or_reduce(f, factor))
    }
    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<Grid> {
        let mut g = Grid::new(dims)?;
        check_sites(g.len(), sites)?;
        let d3 = g.dims3();
        let val = self.timed(Stage::ReverseValues, dims, || {
            reverse_values(d3, d3, dims.len(), Scale::UNIT, sites)
        });
        self.timed(Stage::Inside, dims, || inside(&val, g.data_mut()));
        Ok(g)
    }
    fn hamming(
        &mut self,
        object: &Grid,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)> {
        check_scale(sc)?;
        let n = crate::volume::check_dims(site_dims)?;
        check_sites(n, sites)?;
        let (ds, dq, d) = (dims3(site_dims), object.dims3(), object.d());
        if site_dims.len() != d {
            return Err(Error::Invalid(format!(
                "site lattice {site_dims:?} does not match the {d}-D object {:?}",
                object.dims()
            )));
        }
        Ok(self.timed(Stage::HammingCounts, object.dims(), || {
            hamming_counts(ds, dq, d, sc, sites, object.data())
        }))
    }

    fn set_profiling(&mut self, on: bool) {
        CPU_TIMINGS.with(|t| {
            let mut t = t.borrow_mut();
            match (on, t.is_some()) {
                (true, false) => *t = Some(Vec::new()),
                (false, _) => *t = None,
                _ => {}
            }
        });
    }
    fn take_timings(&mut self) -> Vec<StageTime> {
        CPU_TIMINGS.with(|t| {
            t.borrow_mut()
                .as_mut()
                .map(std::mem::take)
                .unwrap_or_default()
        })
    }
}

/// Host bytes per finest voxel of a whole build on the CPU backend (BENCHMARKS.md: a CPU build
/// adds 20–21 B/voxel at 256³–512³), rounded up.
pub const CPU_BYTES_PER_VOXEL: u64 = 22;
