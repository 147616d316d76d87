//! [`GpuBackend`]: the [`Backend`] stages as WGSL dispatches. Fields and labels stay on the
//! device between stages and levels; only ball lists, gathered labels and counts come back
//! (plus full arrays on request: [`Backend::read_dt`], [`Backend::read_labels`],
//! [`Backend::download`], [`Backend::edt`]). The stages are in [`crate::gpu::stages`], the
//! buffers, read-back and dispatch in [`crate::gpu::runtime`].
//!
//! # Large volumes
//!
//! Every per-voxel buffer is a [`DevBuf`]: one or more device buffers ("chunks") of `2^k`
//! elements, where `2^k·4` bytes is the largest power of two within the device's
//! `max_storage_buffer_binding_size` and `max_buffer_size` (128 MiB = 2²⁵ voxels on lavapipe).
//! A kernel binds every chunk of a buffer and picks the chunk of an index in the shader (see
//! [`crate::gpu::kernels`]). The largest grid is the most chunks every kernel can bind
//! ([`crate::gpu::kernels::max_chunks`]: the heaviest, power labeling, binds five per-voxel
//! buffers and one plain one) times the chunk, capped by [`crate::volume::MAX_VOXELS`]
//! ([`GpuBackend::max_voxels`]):
//!
//! - lavapipe (32 storage buffers per stage, 128 MiB bindings): 6 chunks = 201 326 592 voxels
//!   (e.g. 512³ = 4 chunks runs, bit-exact with the CPU; 585³ is the largest cube);
//! - a device created with wgpu's default limits (8 per stage, 128 MiB): 1 chunk = 2²⁵ voxels
//!   (e.g. 320³);
//! - a device with 4 GiB bindings and ≥ 6 storage buffers per stage: the crate maximum.
//!
//! A larger grid fails with [`Error::Dims`] (naming the voxels, the bindings needed and the
//! device's limit) before anything is allocated. Chunked kernels cost about 2× the one-chunk
//! ones on lavapipe (the chunk switch sits in every access).
//!
//! # Device memory
//!
//! [`GpuBackend::peak_device_bytes`] is the most bytes the backend's buffers held at once
//! (see [`crate::gpu::runtime`]); [`Backend::memory_need`] is the per-voxel figure measured
//! with it (BENCHMARKS.md).
use crate::backend::{Backend, StageTime};
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use crate::gpu::kernels::max_chunks;
pub use crate::gpu::runtime::DevBuf;
use crate::gpu::runtime::Runtime;
use crate::medial::Ball;
use crate::medial::Border;
use crate::medial::Scale;
use crate::medial::Site;
use crate::volume::Grid;
use std::sync::Arc;
use std::time::Duration;

/// An occupancy grid on the device: 1 bit per voxel, in linear order (bit `i & 31` of word
/// `i >> 5`).
pub struct GpuField {
    pub(crate) dims: Vec<usize>,
    pub(crate) buf: DevBuf,
    /// The voxels packed 32 to a word along the last axis (`object_bits.wgsl`), made by the
    /// first [`Backend::hamming`] against this field and kept for the next ones.
    pub(crate) bits: std::cell::OnceCell<DevBuf>,
}

impl GpuField {
    /// Axis extents.
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }
    /// The device buffer (`voxels().div_ceil(32)` words of bits).
    pub fn buffer(&self) -> &DevBuf {
        &self.buf
    }
    /// Number of voxels.
    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }
}

/// One analysed level on the device: DT², power values and labels.
pub struct GpuLabels {
    pub(crate) dims: Vec<usize>,
    pub(crate) dt: DevBuf,
    pub(crate) val: DevBuf,
    pub(crate) lab: DevBuf,
}

impl GpuLabels {
    /// Axis extents.
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }
}

/// A medial axis recorded into a caller's encoder ([`GpuBackend::encode_medial_axis`]),
/// waiting for its submission.
pub struct PendingMedialAxis {
    inner: crate::gpu::stages::power::Pending,
}

/// The [`Backend`] on a wgpu device (see the module docs for the size limits).
pub struct GpuBackend {
    pub(crate) rt: Runtime,
    /// The fitted levels' counts on the device ([`GpuBackend::set_device_counts`]).
    device_counts: bool,
}

impl GpuBackend {
    /// Opens the adapter chosen from the environment ([`GpuContext::new`]).
    pub fn new() -> Result<Self> {
        Self::with_context(Arc::new(GpuContext::new()?))
    }

    /// A backend on an existing context (several backends may share one).
    pub fn with_context(ctx: Arc<GpuContext>) -> Result<Self> {
        ctx.check_faults()?;
        let lim = ctx.device.limits();
        let max_bytes = lim
            .max_storage_buffer_binding_size
            .min(lim.max_buffer_size)
            .min(1 << 33);
        let max_elems = (max_bytes / 4).max(1);
        // Largest power of two not above max_elems.
        let shift = (63 - max_elems.leading_zeros()).min(31);
        let max_chunks = max_chunks(lim.max_storage_buffers_per_shader_stage) as usize;
        Ok(GpuBackend {
            rt: Runtime::new(ctx, shift, max_chunks),
            device_counts: false,
        })
    }

    /// Whether the levels' error counts and coverage checks (the union of a level's spheres
    /// against the object, `shaders/union_count.wgsl`) run on the device; the numbers are the
    /// same either way. Off by default: the host builds the kernel's row lists, which costs
    /// more than the host's own count (bunny-256: 0.9 s against 0.27 s), and on a CPU adapter
    /// (lavapipe) the kernel itself is slower still. Levels whose lists would be too large are
    /// counted on the host.
    pub fn set_device_counts(&mut self, on: bool) {
        self.device_counts = on;
    }

    /// See [`GpuBackend::set_device_counts`].
    pub fn device_counts(&self) -> bool {
        self.device_counts
    }

    /// The context (device, queue, adapter).
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.rt.ctx
    }

    /// Elements per chunk of a per-voxel buffer.
    pub fn chunk_elements(&self) -> usize {
        self.rt.chunk_elements()
    }

    #[doc(hidden)]
    /// Splits per-voxel buffers into chunks of `n` elements (a power of two, at least 64, at
    /// most the device's default), e.g. to exercise the chunked kernels on small grids.
    pub fn set_chunk_elements(&mut self, n: usize) -> Result<()> {
        if !n.is_power_of_two() || n < 64 || n > self.chunk_elements() {
            return Err(Error::Invalid(format!(
                "chunk of {n} elements: expected a power of two in 64..={}",
                self.chunk_elements()
            )));
        }
        self.rt.shift = n.trailing_zeros();
        Ok(())
    }

    /// The largest number of voxels of a grid this device supports.
    pub fn max_voxels(&self) -> usize {
        self.rt.max_voxels()
    }

    /// Limit for one wait on the device before reporting a hang (default 30 minutes; `None`
    /// waits forever).
    pub fn set_timeout(&mut self, t: Option<Duration>) {
        self.rt.timeout = t;
    }

    /// When on, every stage is submitted and waited for alone and its wall time recorded
    /// (slower: no overlap between stages). Same as [`Backend::set_profiling`].
    pub fn set_profiling(&mut self, on: bool) {
        self.rt.set_profiling(on);
    }

    /// Stage times recorded since the last call (profiling only). Same as
    /// [`Backend::take_timings`].
    pub fn take_timings(&mut self) -> Vec<StageTime> {
        self.rt.take_timings()
    }

    /// `(submissions, blocking read-backs)` of this backend so far (the read-backs are
    /// submissions too, each waiting for its own copy only).
    pub fn submissions(&self) -> (u64, u64) {
        self.rt.submissions()
    }

    /// Bytes read back from the device so far.
    pub fn read_back_bytes(&self) -> u64 {
        self.rt.read_back_bytes()
    }

    /// Bytes of device buffers the backend holds now (fields and labels the caller keeps
    /// included).
    pub fn device_bytes(&self) -> u64 {
        self.rt.device_bytes()
    }

    /// The most bytes of device buffers held at once since the backend was made or since
    /// [`GpuBackend::reset_peak`] (staging and uniform buffers aside).
    pub fn peak_device_bytes(&self) -> u64 {
        self.rt.peak_device_bytes()
    }

    /// Starts a new [`GpuBackend::peak_device_bytes`] from the bytes held now.
    pub fn reset_peak(&self) {
        self.rt.reset_peak()
    }

    /// Records the GPU part of one level's medial axis (squared EDT, power labels, RDMA marks)
    /// into the caller's `encoder`, after whatever it holds: nothing is submitted, so the work
    /// rides with the caller's own submission (a renderer's frame). Submit the encoder, then
    /// pass the submission index to [`GpuBackend::finish_medial_axis`] for the labels and
    /// balls (the same as [`Backend::medial_axis`] gives).
    ///
    /// ```
    /// # fn main() -> hdma::Result<()> {
    /// use hdma::backend::Backend;
    /// use hdma::medial::Border;
    /// let Ok(mut gpu) = hdma::gpu::GpuBackend::new() else { return Ok(()) };
    /// let grid = hdma::shapes::parse_shape("ball:16")?;
    /// let field = gpu.upload(&grid)?;
    /// let (device, queue) = (gpu.context().device().clone(), gpu.context().queue().clone());
    /// let mut encoder = device.create_command_encoder(&Default::default());
    /// // ... the caller's own passes ...
    /// let pending = gpu.encode_medial_axis(&mut encoder, &field, Border::Background)?;
    /// let submitted = queue.submit([encoder.finish()]);
    /// let (_labels, balls) = gpu.finish_medial_axis(pending, submitted)?;
    /// assert_eq!(balls, hdma::backend::CpuBackend.medial_axis(&grid, Border::Background)?.1);
    /// # Ok(()) }
    /// ```
    pub fn encode_medial_axis(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        f: &GpuField,
        border: Border,
    ) -> Result<PendingMedialAxis> {
        // Checked before anything is recorded: a bad command would only show at the caller's
        // `encoder.finish()`, outside hdma's error scopes.
        self.mine(&f.buf, "the field")?;
        let dims = f.dims.clone();
        self.rt
            .scoped(|rt| {
                rt.record_into(encoder, &dims, |rt, rec| {
                    crate::gpu::stages::power::record(rt, rec, f, border)
                })
            })
            .map(|inner| PendingMedialAxis { inner })
    }

    /// The labels and balls of a medial axis recorded by [`GpuBackend::encode_medial_axis`],
    /// once the caller submitted it (`submitted` is what its `queue.submit` returned).
    pub fn finish_medial_axis(
        &mut self,
        pending: PendingMedialAxis,
        submitted: wgpu::SubmissionIndex,
    ) -> Result<(GpuLabels, Vec<Ball>)> {
        self.rt.scoped(|rt| {
            crate::gpu::runtime::wait(&rt.ctx, Some(submitted), rt.timeout)?;
            crate::gpu::stages::power::finish(rt, pending.inner)
        })
    }

    /// Fails with [`Error::Invalid`] when `b` lives on another device than this backend's.
    fn mine(&self, b: &DevBuf, what: &str) -> Result<()> {
        if b._count.mem.device != self.rt.ctx.id {
            return Err(Error::Invalid(format!(
                "{what} was made on another device (another GpuContext) than this backend's"
            )));
        }
        Ok(())
    }

    /// Fails with [`Error::Dims`] when a grid of `n` voxels does not fit the device.
    pub(crate) fn check_voxels(&self, dims: &[usize], n: usize) -> Result<()> {
        self.rt.check_voxels(dims, n)
    }
}

impl Backend for GpuBackend {
    type Field = GpuField;
    type Labels = GpuLabels;

    fn memory_need(&self) -> crate::limits::Need {
        // BENCHMARKS.md: peak_device_bytes of a whole build, and the 4 B/voxel upload staging
        // on the host. A CPU adapter (lavapipe) or an integrated GPU keeps its buffers in
        // host memory.
        let (host, device) = if self.rt.ctx.shares_host_memory() {
            (HOST_BYTES_PER_VOXEL + DEVICE_BYTES_PER_VOXEL, 0)
        } else {
            (HOST_BYTES_PER_VOXEL, DEVICE_BYTES_PER_VOXEL)
        };
        crate::limits::Need {
            backend: "gpu",
            host,
            device,
        }
    }

    fn device_memory(&self) -> Option<u64> {
        self.rt.ctx.device_memory()
    }

    fn describe(&self) -> String {
        self.rt.ctx.describe()
    }

    fn field_dims(&self, f: &GpuField) -> Vec<usize> {
        f.dims.clone()
    }

    fn upload(&mut self, grid: &Grid) -> Result<GpuField> {
        self.check_voxels(grid.dims(), grid.len())?;
        self.rt.scoped(|rt| {
            let words = pack_bits(grid.data());
            let buf = rt.alloc(words.len(), "hdma field");
            rt.write_devbuf(&buf, &words);
            Ok(GpuField {
                dims: grid.dims().to_vec(),
                buf,
                bits: Default::default(),
            })
        })
    }

    fn download(&mut self, f: &GpuField) -> Result<Grid> {
        self.mine(&f.buf, "the field")?;
        let words = self.rt.scoped(|rt| rt.read_devbuf(&f.buf))?;
        let n = f.voxels();
        let data = (0..n).map(|i| ((words[i >> 5] >> (i & 31)) & 1) as u8);
        Grid::from_data(&f.dims, data.collect())
    }

    fn edt(&mut self, f: &GpuField, border: Border) -> Result<Vec<i32>> {
        self.mine(&f.buf, "the field")?;
        self.rt.scoped(|rt| {
            let mut rec = rt.recorder(&f.dims);
            let (dt, _) = crate::gpu::stages::edt::record(rt, &mut rec, f, border)?;
            rt.submit(rec);
            crate::gpu::stages::edt::check_background(rt, &dt, border)?;
            Ok(bytemuck::cast_vec(rt.read_devbuf(&dt)?))
        })
    }

    fn medial_axis(&mut self, f: &GpuField, border: Border) -> Result<(GpuLabels, Vec<Ball>)> {
        self.mine(&f.buf, "the field")?;
        self.rt
            .scoped(|rt| crate::gpu::stages::power::medial_axis(rt, f, border))
    }

    fn read_dt(&mut self, l: &GpuLabels) -> Result<Vec<i32>> {
        self.mine(&l.dt, "the labels")?;
        self.rt
            .scoped(|rt| Ok(bytemuck::cast_vec(rt.read_devbuf(&l.dt)?)))
    }

    fn read_labels(&mut self, l: &GpuLabels) -> Result<(Vec<i32>, Vec<u32>)> {
        self.mine(&l.dt, "the labels")?;
        self.rt.scoped(|rt| {
            let v = rt.read_devbuf(&l.val)?;
            let lab = rt.read_devbuf(&l.lab)?;
            Ok((bytemuck::cast_vec(v), lab))
        })
    }

    fn labels_at(&mut self, l: &GpuLabels, points: &[u32]) -> Result<Vec<u32>> {
        self.mine(&l.dt, "the labels")?;
        crate::gpu::stages::or_reduce::labels_at(&mut self.rt, l, points)
    }

    fn or_reduce(&mut self, f: &GpuField, factor: usize) -> Result<GpuField> {
        self.mine(&f.buf, "the field")?;
        crate::gpu::stages::or_reduce::or_reduce(&mut self.rt, f, factor)
    }

    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<GpuField> {
        let n = crate::volume::check_dims(dims)?;
        self.check_voxels(dims, n)?;
        crate::gpu::stages::reverse::union_of_balls(&mut self.rt, dims, sites)
    }

    fn union_count(&mut self, object: &GpuField, balls: &[[i64; 4]]) -> Result<Option<(u64, u64)>> {
        self.mine(&object.buf, "the object field")?;
        if !self.device_counts {
            return Ok(None);
        }
        crate::gpu::stages::union_count::union_count(&mut self.rt, object, balls)
    }

    fn hamming(
        &mut self,
        object: &GpuField,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)> {
        self.mine(&object.buf, "the object field")?;
        let ns = crate::volume::check_dims(site_dims)?;
        self.check_voxels(site_dims, ns)?;
        crate::gpu::stages::error::hamming(&mut self.rt, object, site_dims, sc, sites)
    }

    fn set_profiling(&mut self, on: bool) {
        self.rt.set_profiling(on);
    }

    fn take_timings(&mut self) -> Vec<StageTime> {
        self.rt.take_timings()
    }
}

/// Occupancy bytes (0 = outside) packed 1 bit per voxel, 32 to a word (at least one word).
fn pack_bits(data: &[u8]) -> Vec<u32> {
    let mut words = vec![0u32; data.len().div_ceil(32).max(1)];
    for (w, c) in words.iter_mut().zip(data.chunks(32)) {
        for (b, &v) in c.iter().enumerate() {
            *w |= ((v != 0) as u32) << b;
        }
    }
    words
}

/// Host bytes per finest voxel of a build on the GPU backend: the upload staging.
pub(crate) const HOST_BYTES_PER_VOXEL: u64 = 4;

/// Device bytes per finest voxel of a whole build at peak ([`GpuBackend::peak_device_bytes`]
/// on bunny-128 and Al.100, BENCHMARKS.md), rounded up.
pub const DEVICE_BYTES_PER_VOXEL: u64 = 21;
