//! [`GpuBackend`]: the [`Backend`] stages as WGSL dispatches. Fields and labels stay on the
//! device between stages and levels; only ball lists, gathered labels and counts come back
//! (plus full arrays on request: [`Backend::read_dt`], [`Backend::read_labels`],
//! [`Backend::download`], [`Backend::edt`]).
//!
//! # Large volumes
//!
//! Every per-voxel buffer is a [`DevBuf`]: one or more device buffers ("chunks") of `2^k`
//! elements, where `2^k·4` bytes is the largest power of two within the device's
//! `max_storage_buffer_binding_size` and `max_buffer_size` (128 MiB = 2²⁵ voxels on lavapipe).
//! A kernel binds every chunk of a buffer and picks the chunk of an index in the shader (see
//! [`crate::gpu::kernels`]). The heaviest kernel (power labeling) binds five per-voxel
//! buffers, so the largest grid is `floor(max_storage_buffers_per_shader_stage / 5)` chunks
//! ([`GpuBackend::max_voxels`]), capped by [`crate::volume::MAX_VOXELS`]:
//!
//! - lavapipe (32 storage buffers per stage, 128 MiB bindings): 6 chunks = 201 326 592 voxels
//!   (e.g. 512³ = 4 chunks runs, bit-exact with the CPU; 585³ is the largest cube);
//! - a device created with wgpu's default limits (8 per stage, 128 MiB): 1 chunk = 2²⁵ voxels
//!   (e.g. 320³);
//! - a device with 4 GiB bindings and ≥ 5 storage buffers per stage: the crate maximum.
//!
//! A larger grid fails with [`Error::Dims`] (naming the voxels, the bindings needed and the
//! device's limit) before anything is allocated. Chunked kernels cost about 2× the one-chunk
//! ones on lavapipe (the chunk switch sits in every access).
use crate::backend::Backend;
use crate::cpu::edt::Border;
use crate::cpu::envelope::{line_count, Scale};
use crate::cpu::or_reduce::reduced_dims;
use crate::cpu::rdma::Ball;
use crate::cpu::reverse::Site;
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use crate::gpu::kernels::{dims4, storage_bindings, Kernel, Params, WORKGROUP};
use crate::volume::{check_dims, dims3, Grid, MAX_VOXELS};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A wgpu error (several indented lines) as one line.
pub(crate) fn one_line(e: &dyn std::fmt::Display) -> String {
    let s = e.to_string();
    let parts: Vec<&str> = s.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    parts.join(" ")
}

/// A per-voxel device array of `u32`/`i32`, split into chunks of `chunk` elements.
pub struct DevBuf {
    parts: Vec<wgpu::Buffer>,
    len: usize,
    chunk: usize,
}

impl DevBuf {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when the buffer has no element (never for grids).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Number of device buffers it is split into.
    pub fn chunks(&self) -> usize {
        self.parts.len()
    }
}

/// An occupancy grid on the device: one `u32` (0 or 1) per voxel.
pub struct GpuField {
    dims: Vec<usize>,
    buf: DevBuf,
    /// The voxels packed 32 to a word along the last axis (`object_bits.wgsl`), made by the
    /// first [`Backend::hamming`] against this field and kept for the next ones.
    bits: std::cell::OnceCell<DevBuf>,
}

impl GpuField {
    /// Axis extents.
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }
    /// The device buffer.
    pub fn buffer(&self) -> &DevBuf {
        &self.buf
    }
}

/// One analysed level on the device: DT², power values and labels.
pub struct GpuLabels {
    dims: Vec<usize>,
    dt: DevBuf,
    val: DevBuf,
    lab: DevBuf,
}

impl GpuLabels {
    /// Axis extents.
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }
}

/// Wall time of one stage, recorded when profiling is on ([`GpuBackend::set_profiling`]).
#[derive(Clone, Debug, PartialEq)]
pub struct StageTime {
    /// Stage name (`edt_first`, `edt_pass`, `power_pass`, `rdma`, ...).
    pub stage: &'static str,
    /// Extents of the grid it ran on.
    pub dims: Vec<usize>,
    /// Submission to completion, host clock.
    pub time: Duration,
}

/// A binding argument of a dispatch.
enum Bind<'a> {
    Chunked(&'a DevBuf),
    Plain(&'a wgpu::Buffer),
}

/// Commands being recorded for one backend operation.
struct Recorder {
    enc: wgpu::CommandEncoder,
    started: Instant,
    dims: Vec<usize>,
}

/// The [`Backend`] on a wgpu device (see the module docs for the size limits).
pub struct GpuBackend {
    ctx: Arc<GpuContext>,
    shift: u32,
    max_chunks: usize,
    dummy_ro: wgpu::Buffer,
    dummy_rw: wgpu::Buffer,
    timeout: Option<Duration>,
    profiling: bool,
    timings: Vec<StageTime>,
    read_back: u64,
}

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

/// Per-voxel bindings of the heaviest kernel (power labeling).
const MAX_CHUNKED_BINDINGS: usize = 5;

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
        let shift = 63 - max_elems.leading_zeros();
        let shift = shift.min(31);
        let per_stage = lim.max_storage_buffers_per_shader_stage as usize;
        // The power pass also binds one plain buffer (the RDMA marks).
        let max_chunks = (per_stage.saturating_sub(1) / MAX_CHUNKED_BINDINGS).max(1);
        let mk = |label, usage| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage,
                mapped_at_creation: false,
            })
        };
        let dummy_ro = mk("hdma dummy ro", STORAGE);
        let dummy_rw = mk("hdma dummy rw", STORAGE);
        Ok(GpuBackend {
            ctx,
            shift,
            max_chunks,
            dummy_ro,
            dummy_rw,
            timeout: Some(Duration::from_secs(1800)),
            profiling: false,
            timings: Vec::new(),
            read_back: 0,
        })
    }

    /// The context (device, queue, adapter).
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Elements per chunk of a per-voxel buffer.
    pub fn chunk_elements(&self) -> usize {
        1usize << self.shift
    }

    /// Splits per-voxel buffers into chunks of `n` elements (a power of two, at least 64, at
    /// most the device's default), e.g. to exercise the chunked kernels on small grids.
    pub fn set_chunk_elements(&mut self, n: usize) -> Result<()> {
        if !n.is_power_of_two() || n < 64 || n > self.chunk_elements() {
            return Err(Error::Invalid(format!(
                "chunk of {n} elements: expected a power of two in 64..={}",
                self.chunk_elements()
            )));
        }
        self.shift = n.trailing_zeros();
        Ok(())
    }

    /// The largest number of voxels of a grid this device supports.
    pub fn max_voxels(&self) -> usize {
        self.max_chunks
            .saturating_mul(self.chunk_elements())
            .min(MAX_VOXELS)
    }

    /// Limit for one wait on the device before reporting a hang (default 30 minutes; `None`
    /// waits forever).
    pub fn set_timeout(&mut self, t: Option<Duration>) {
        self.timeout = t;
    }

    /// When on, every stage is submitted and waited for alone and its wall time recorded
    /// (slower: no overlap between stages).
    pub fn set_profiling(&mut self, on: bool) {
        self.profiling = on;
    }

    /// Stage times recorded since the last call (profiling only).
    pub fn take_timings(&mut self) -> Vec<StageTime> {
        std::mem::take(&mut self.timings)
    }

    /// Bytes read back from the device so far.
    pub fn read_back_bytes(&self) -> u64 {
        self.read_back
    }

    // ---- buffers -------------------------------------------------------------------------

    fn check_voxels(&self, dims: &[usize], n: usize) -> Result<()> {
        if n > self.max_voxels() {
            let chunks = n.div_ceil(self.chunk_elements());
            return Err(Error::Dims {
                dims: dims.to_vec(),
                msg: format!(
                    "{n} voxels need {chunks} storage bindings of {} MiB per buffer ({} per \
                     kernel); this device allows {} storage buffers per shader stage, i.e. at \
                     most {} voxels",
                    (self.chunk_elements() * 4) >> 20,
                    chunks * MAX_CHUNKED_BINDINGS,
                    self.ctx
                        .device
                        .limits()
                        .max_storage_buffers_per_shader_stage,
                    self.max_voxels()
                ),
            });
        }
        Ok(())
    }

    fn alloc(&self, n: usize, label: &str) -> DevBuf {
        let chunk = self.chunk_elements();
        let parts = (0..n.div_ceil(chunk).max(1))
            .map(|c| {
                let elems = (n - c * chunk).min(chunk).max(1);
                self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: (elems * 4) as u64,
                    usage: STORAGE,
                    mapped_at_creation: false,
                })
            })
            .collect();
        DevBuf {
            parts,
            len: n,
            chunk,
        }
    }

    fn plain(&self, words: usize, label: &str) -> Result<wgpu::Buffer> {
        let size = (words.max(1) * 4) as u64;
        let lim = self.ctx.device.limits();
        if size > lim.max_storage_buffer_binding_size.min(lim.max_buffer_size) {
            return Err(Error::Gpu(format!(
                "{label}: a list of {size} bytes exceeds the device's largest storage binding \
                 ({} bytes)",
                lim.max_storage_buffer_binding_size
            )));
        }
        Ok(self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: STORAGE,
            mapped_at_creation: false,
        }))
    }

    fn plain_init(&self, words: &[u32], label: &str) -> Result<wgpu::Buffer> {
        let b = self.plain(words.len(), label)?;
        if !words.is_empty() {
            self.ctx
                .queue
                .write_buffer(&b, 0, bytemuck::cast_slice(words));
        }
        Ok(b)
    }

    fn write_devbuf(&self, b: &DevBuf, data: &[u32]) {
        for (c, part) in b.parts.iter().enumerate() {
            let lo = c * b.chunk;
            let hi = (lo + b.chunk).min(data.len());
            if lo < hi {
                self.ctx
                    .queue
                    .write_buffer(part, 0, bytemuck::cast_slice(&data[lo..hi]));
            }
        }
    }

    /// Waits for `idx`, reporting a timeout or device loss.
    fn wait(&self, idx: wgpu::SubmissionIndex) -> Result<()> {
        self.ctx
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(idx),
                timeout: self.timeout,
            })
            .map_err(|e| Error::Gpu(format!("waiting for the device: {e}")))?;
        self.ctx.check_faults()
    }

    /// Copies `words` u32 from `src` at word `offset` back to the host.
    fn read_words(&mut self, src: &wgpu::Buffer, offset: usize, words: usize) -> Result<Vec<u32>> {
        if words == 0 {
            return Ok(Vec::new());
        }
        let size = (words * 4) as u64;
        let dev = &self.ctx.device;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("hdma staging"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("hdma read"),
        });
        enc.copy_buffer_to_buffer(src, (offset * 4) as u64, &staging, 0, size);
        let idx = self.ctx.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait(idx)?;
        // The map callback runs inside whichever thread polls the device next: when another
        // thread shares the context, it may be that thread, a little later. So poll and wait
        // on the channel until the callback arrives, a fault shows, or the timeout passes.
        let deadline = self.timeout.and_then(|t| Instant::now().checked_add(t));
        let r = loop {
            match rx.try_recv() {
                Ok(r) => break r,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    return Err(Error::Gpu("a buffer map was dropped".into()))
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => {}
            }
            dev.poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: self.timeout,
            })
            .map_err(|e| Error::Gpu(format!("waiting for a buffer map: {e}")))?;
            self.ctx.check_faults()?;
            if let Ok(r) = rx.recv_timeout(Duration::from_millis(2)) {
                break r;
            }
            if deadline.is_some_and(|d| Instant::now() > d) {
                return Err(Error::Gpu("buffer map never completed".into()));
            }
        };
        r.map_err(|e| Error::Gpu(format!("mapping a read-back buffer: {e}")))?;
        let out = {
            let view = staging
                .get_mapped_range(..)
                .map_err(|e| Error::Gpu(format!("reading a mapped buffer: {e}")))?;
            bytemuck::cast_slice::<u8, u32>(&view).to_vec()
        };
        staging.unmap();
        self.read_back += size;
        Ok(out)
    }

    fn read_devbuf(&mut self, b: &DevBuf) -> Result<Vec<u32>> {
        let mut out = Vec::with_capacity(b.len);
        for (c, part) in b.parts.iter().enumerate() {
            let n = (b.len - c * b.chunk).min(b.chunk);
            out.extend(self.read_words(part, 0, n)?);
        }
        Ok(out)
    }

    /// Runs `f` inside validation and out-of-memory error scopes; a captured error or a
    /// device fault wins over `f`'s result.
    fn scoped<T>(&mut self, f: impl FnOnce(&mut Self) -> Result<T>) -> Result<T> {
        let ctx = self.ctx.clone();
        ctx.check_faults()?;
        let oom = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let r = f(self);
        let ve = pollster::block_on(val.pop());
        let oe = pollster::block_on(oom.pop());
        // A lost device explains any validation error that follows it; its callback only
        // runs when the device is polled.
        if ve.is_some() || oe.is_some() || r.is_err() {
            let _ = ctx.device.poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: Some(Duration::from_secs(5)),
            });
        }
        ctx.check_faults()?;
        if let Some(e) = ve {
            return Err(Error::Gpu(format!("validation: {}", one_line(&e))));
        }
        if let Some(e) = oe {
            return Err(Error::Gpu(format!("out of memory: {}", one_line(&e))));
        }
        r
    }

    // ---- recording -----------------------------------------------------------------------

    fn recorder(&self, dims: &[usize]) -> Recorder {
        Recorder {
            enc: self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("hdma"),
                }),
            started: Instant::now(),
            dims: dims.to_vec(),
        }
    }

    /// Submits what `rec` holds (without waiting).
    fn submit(&self, rec: Recorder) -> wgpu::SubmissionIndex {
        self.ctx.queue.submit([rec.enc.finish()])
    }

    /// End of a stage: when profiling, submit, wait and record its time.
    fn stage(&mut self, rec: &mut Recorder, stage: &'static str) -> Result<()> {
        if !self.profiling {
            return Ok(());
        }
        let fresh = self.recorder(&rec.dims);
        let old = std::mem::replace(rec, fresh);
        let started = old.started;
        let idx = self.submit(old);
        self.wait(idx)?;
        self.timings.push(StageTime {
            stage,
            dims: rec.dims.clone(),
            time: started.elapsed(),
        });
        rec.started = Instant::now();
        Ok(())
    }

    fn dispatch(
        &self,
        rec: &mut Recorder,
        k: Kernel,
        mut p: Params,
        threads: usize,
        binds: &[Bind],
    ) -> Result<()> {
        if threads == 0 {
            return Ok(());
        }
        let def = k.def();
        let internal = |m: &str| Error::Gpu(format!("internal: kernel {}: {m}", def.file));
        if binds.len() != def.bindings.len() {
            return Err(internal("wrong number of bindings"));
        }
        let chunks = binds
            .iter()
            .map(|b| match b {
                Bind::Chunked(d) => d.parts.len(),
                Bind::Plain(_) => 1,
            })
            .max()
            .unwrap_or(1)
            .max(1) as u32;
        let dev = &self.ctx.device;
        let lim = dev.limits();
        if storage_bindings(def, chunks) > lim.max_storage_buffers_per_shader_stage {
            return Err(Error::Gpu(format!(
                "kernel {} needs {} storage bindings; the device allows {}",
                def.file,
                storage_bindings(def, chunks),
                lim.max_storage_buffers_per_shader_stage
            )));
        }
        let pipe = self.ctx.kernels.get(dev, k, chunks, self.shift)?;
        p.threads = u32::try_from(threads).map_err(|_| internal("too many threads"))?;
        // Not `create_buffer_init`: it panics when the device is lost.
        let ubuf = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("hdma params"),
            size: std::mem::size_of::<Params>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.ctx
            .queue
            .write_buffer(&ubuf, 0, bytemuck::bytes_of(&p));
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: ubuf.as_entire_binding(),
        }];
        let mut n = 1;
        for (b, bd) in binds.iter().zip(def.bindings) {
            match (b, bd.chunked) {
                (Bind::Chunked(d), true) => {
                    for c in 0..chunks as usize {
                        let buf = d.parts.get(c).unwrap_or(if bd.read_write() {
                            &self.dummy_rw
                        } else {
                            &self.dummy_ro
                        });
                        entries.push(wgpu::BindGroupEntry {
                            binding: n,
                            resource: buf.as_entire_binding(),
                        });
                        n += 1;
                    }
                }
                (Bind::Plain(buf), false) => {
                    entries.push(wgpu::BindGroupEntry {
                        binding: n,
                        resource: buf.as_entire_binding(),
                    });
                    n += 1;
                }
                _ => return Err(internal("chunked/plain binding mismatch")),
            }
        }
        let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(def.file),
            layout: &pipe.layout,
            entries: &entries,
        });
        let groups = (threads as u64).div_ceil(WORKGROUP as u64);
        let maxd = lim.max_compute_workgroups_per_dimension.max(1) as u64;
        let x = groups.min(maxd);
        let y = groups.div_ceil(x);
        if y > maxd {
            return Err(internal("too many workgroups"));
        }
        let mut pass = rec.enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(def.file),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipe.pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(x as u32, y as u32, 1);
        Ok(())
    }

    fn clear(&self, rec: &mut Recorder, b: &wgpu::Buffer) {
        rec.enc.clear_buffer(b, 0, None);
    }

    // ---- stages --------------------------------------------------------------------------

    /// Records the EDT passes; returns DT² and the spare ping-pong buffer (when there is one).
    fn record_edt(
        &mut self,
        rec: &mut Recorder,
        f: &GpuField,
        border: Border,
    ) -> Result<(DevBuf, Option<DevBuf>)> {
        let d = dims3(&f.dims);
        let n = f.buf.len;
        let bp = match border {
            Border::Background => 0,
            Border::Ignore => 1,
        };
        let mut a = self.alloc(n, "hdma dt");
        let p = Params {
            din: dims4(d),
            dout: dims4(d),
            border: bp,
            ..Default::default()
        };
        self.dispatch(
            rec,
            Kernel::EdtFirst,
            p,
            line_count(d, 0),
            &[Bind::Chunked(&f.buf), Bind::Chunked(&a)],
        )?;
        self.stage(rec, "edt_first")?;
        let mut spare = None;
        if f.dims.len() > 1 {
            let mut b = self.alloc(n, "hdma dt");
            for axis in 1..f.dims.len() {
                let p = Params {
                    axis: axis as u32,
                    ..p
                };
                self.dispatch(
                    rec,
                    Kernel::EdtPass,
                    p,
                    line_count(d, axis),
                    &[Bind::Chunked(&a), Bind::Chunked(&b)],
                )?;
                self.stage(rec, "edt_pass")?;
                std::mem::swap(&mut a, &mut b);
            }
            spare = Some(b);
        }
        Ok((a, spare))
    }

    /// Fails with [`Error::NoBackground`] when an ignore-mode DT² is infinite (then it is
    /// infinite everywhere: the grid has no background voxel).
    fn check_background(&mut self, dt: &DevBuf, border: Border) -> Result<()> {
        if border == Border::Ignore {
            let v = self.read_words(&dt.parts[0], 0, 1)?;
            if v.first().copied() == Some(i32::MAX as u32) {
                return Err(Error::NoBackground);
            }
        }
        Ok(())
    }

    fn medial_axis_inner(
        &mut self,
        f: &GpuField,
        border: Border,
    ) -> Result<(GpuLabels, Vec<Ball>)> {
        let d = dims3(&f.dims);
        let n = f.buf.len;
        let mut rec = self.recorder(&f.dims);
        let (dt, spare) = self.record_edt(&mut rec, f, border)?;
        // RDMA marks (filled by the last power pass): count, bits, then a list of `cap` pairs.
        let lim = self.ctx.device.limits();
        let max_words = (lim.max_storage_buffer_binding_size.min(lim.max_buffer_size) / 4) as usize;
        let nw = (n >> 5) + 1;
        if 1 + nw > max_words {
            return Err(Error::Gpu(format!(
                "RDMA marks of {n} voxels exceed the device's largest storage binding"
            )));
        }
        let cap = (n / 32).max(1024).min((max_words - 1 - nw) / 2);
        let marks = self.plain(1 + nw + 2 * cap, "hdma rdma marks")?;
        self.clear(&mut rec, &marks);
        // Power labeling; the EDT's spare buffer holds the first values.
        let d_axes = f.dims.len();
        let va = spare.unwrap_or_else(|| self.alloc(n, "hdma val"));
        let (mut va, mut la) = (va, self.alloc(n, "hdma lab"));
        let p = Params {
            din: dims4(d),
            dout: dims4(d),
            first: 1,
            mark: (d_axes == 1) as u32,
            count: cap as u32,
            ..Default::default()
        };
        let dummy = self.dummy_rw.clone();
        let rdma_bind = |axis: usize| if axis + 1 == d_axes { &marks } else { &dummy };
        self.dispatch(
            &mut rec,
            Kernel::PowerPass,
            p,
            line_count(d, 0),
            &[
                Bind::Chunked(&dt),
                Bind::Chunked(&dt),
                Bind::Chunked(&dt),
                Bind::Chunked(&va),
                Bind::Chunked(&la),
                Bind::Plain(rdma_bind(0)),
            ],
        )?;
        self.stage(&mut rec, "power_pass")?;
        if d_axes > 1 {
            let (mut vb, mut lb) = (self.alloc(n, "hdma val"), self.alloc(n, "hdma lab"));
            for axis in 1..d_axes {
                let p = Params {
                    axis: axis as u32,
                    first: 0,
                    mark: (axis + 1 == d_axes) as u32,
                    ..p
                };
                self.dispatch(
                    &mut rec,
                    Kernel::PowerPass,
                    p,
                    line_count(d, axis),
                    &[
                        Bind::Chunked(&dt),
                        Bind::Chunked(&va),
                        Bind::Chunked(&la),
                        Bind::Chunked(&vb),
                        Bind::Chunked(&lb),
                        Bind::Plain(rdma_bind(axis)),
                    ],
                )?;
                self.stage(&mut rec, "power_pass")?;
                std::mem::swap(&mut va, &mut vb);
                std::mem::swap(&mut la, &mut lb);
            }
        }
        self.submit(rec);
        self.check_background(&dt, border)?;
        let m = self.read_words(&marks, 0, 1)?.first().copied().unwrap_or(0) as usize;
        let mut balls = Vec::with_capacity(m);
        if m > 0 {
            let words = if m <= cap {
                self.read_words(&marks, 1 + nw, 2 * m)?
            } else {
                // The list overflowed: compact the marked bits.
                let mut rec = self.recorder(&f.dims);
                let list = self.plain(2 * m, "hdma rdma list")?;
                let cursor = self.plain(1, "hdma cursor")?;
                self.clear(&mut rec, &cursor);
                let p = Params {
                    din: dims4(d),
                    dout: dims4(d),
                    count: m as u32,
                    ..Default::default()
                };
                self.dispatch(
                    &mut rec,
                    Kernel::RdmaCompact,
                    p,
                    n,
                    &[
                        Bind::Plain(&marks),
                        Bind::Chunked(&dt),
                        Bind::Plain(&list),
                        Bind::Plain(&cursor),
                    ],
                )?;
                self.stage(&mut rec, "rdma_compact")?;
                self.submit(rec);
                self.read_words(&list, 0, 2 * m)?
            };
            balls.extend(words.chunks_exact(2).map(|w| Ball {
                index: w[0],
                r2: w[1] as i32,
            }));
            balls.sort_unstable();
        }
        Ok((
            GpuLabels {
                dims: f.dims.clone(),
                dt,
                val: va,
                lab: la,
            },
            balls,
        ))
    }

    /// Scatters `sites` (validated) onto a fresh INF grid of `n` voxels.
    fn record_scatter(&mut self, rec: &mut Recorder, n: usize, sites: &[Site]) -> Result<DevBuf> {
        crate::backend::check_sites(n, sites)?;
        let dst = self.alloc(n, "hdma reverse");
        let fill = Params {
            count: i32::MAX as u32,
            ..Default::default()
        };
        self.dispatch(
            rec,
            Kernel::Fill,
            fill,
            n,
            &[Bind::Plain(&self.dummy_ro), Bind::Chunked(&dst)],
        )?;
        if !sites.is_empty() {
            let words: Vec<u32> = sites
                .iter()
                .flat_map(|s| [s.index, s.weight as u32])
                .collect();
            let sb = self.plain_init(&words, "hdma sites")?;
            let p = Params {
                count: sites.len() as u32,
                ..Default::default()
            };
            self.dispatch(
                rec,
                Kernel::BallScatter,
                p,
                sites.len(),
                &[Bind::Plain(&sb), Bind::Chunked(&dst)],
            )?;
        }
        self.stage(rec, "ball_scatter")?;
        Ok(dst)
    }

    /// A buffer of at least `n` elements: a spare one (taken out of `spare`) or a new one.
    fn reuse(&self, spare: &mut Vec<DevBuf>, n: usize, label: &str) -> DevBuf {
        match spare
            .iter()
            .position(|b| b.len >= n && b.chunk == self.chunk_elements())
        {
            Some(i) => {
                let mut b = spare.swap_remove(i);
                b.len = n;
                b
            }
            None => self.alloc(n, label),
        }
    }

    /// Reverse passes over `axes` from the lattice `ds` (extents of `cur`) towards the query
    /// lattice `dq`; returns the values and their extents. Buffers no longer needed go to
    /// `spare` (they stay alive until the recording is submitted anyway).
    #[allow(clippy::too_many_arguments)]
    fn record_reverse(
        &mut self,
        rec: &mut Recorder,
        mut cur: DevBuf,
        ds: [usize; 3],
        dq: [usize; 3],
        axes: std::ops::Range<usize>,
        sc: Scale,
        spare: &mut Vec<DevBuf>,
    ) -> Result<(DevBuf, [usize; 3])> {
        let mut cd = ds;
        for axis in axes {
            let mut nd = cd;
            nd[axis] = dq[axis];
            let n: usize = nd.iter().product();
            self.check_voxels(&nd, n)?;
            let next = self.reuse(spare, n, "hdma reverse");
            let p = Params {
                din: dims4(cd),
                dout: dims4(nd),
                axis: axis as u32,
                qs: sc.qs,
                ps: sc.ps,
                po: sc.po,
                ..Default::default()
            };
            self.dispatch(
                rec,
                Kernel::ReversePass,
                p,
                line_count(nd, axis),
                &[Bind::Chunked(&cur), Bind::Chunked(&next)],
            )?;
            self.stage(rec, "reverse_pass")?;
            spare.push(std::mem::replace(&mut cur, next));
            cd = nd;
        }
        Ok((cur, cd))
    }

    /// The object's bits along `axis` (`object_bits.wgsl`), recorded on first use.
    fn record_bits<'a>(
        &mut self,
        rec: &mut Recorder,
        object: &'a GpuField,
        axis: usize,
    ) -> Result<&'a DevBuf> {
        if let Some(b) = object.bits.get() {
            return Ok(b);
        }
        let dq = dims3(&object.dims);
        let lines = line_count(dq, axis);
        let words = dq[axis].div_ceil(32) * lines;
        let bits = self.alloc(words, "hdma object bits");
        let p = Params {
            dout: dims4(dq),
            axis: axis as u32,
            count: lines as u32,
            ..Default::default()
        };
        self.dispatch(
            rec,
            Kernel::ObjectBits,
            p,
            words,
            &[Bind::Chunked(&object.buf), Bind::Chunked(&bits)],
        )?;
        self.stage(rec, "object_bits")?;
        Ok(object.bits.get_or_init(|| bits))
    }
}

impl Backend for GpuBackend {
    type Field = GpuField;
    type Labels = GpuLabels;

    fn memory_need(&self) -> crate::limits::Need {
        // BENCHMARKS.md: 28–32 B/voxel of device buffers at peak (dt, values and labels
        // ping-pong, field, reverse) and the 4 B/voxel upload staging on the host. A CPU
        // adapter (lavapipe) or an integrated GPU keeps its buffers in host memory.
        let (host, device) = if self.ctx.shares_host_memory() {
            (4 + 32, 0)
        } else {
            (4, 32)
        };
        crate::limits::Need {
            backend: "gpu",
            host,
            device,
        }
    }

    fn device_memory(&self) -> Option<u64> {
        self.ctx.device_memory()
    }

    fn describe(&self) -> String {
        self.ctx.describe()
    }

    fn field_dims(&self, f: &GpuField) -> Vec<usize> {
        f.dims.clone()
    }

    fn upload(&mut self, grid: &Grid) -> Result<GpuField> {
        self.check_voxels(grid.dims(), grid.len())?;
        self.scoped(|s| {
            let buf = s.alloc(grid.len(), "hdma field");
            let words: Vec<u32> = grid.data().iter().map(|&v| (v != 0) as u32).collect();
            s.write_devbuf(&buf, &words);
            Ok(GpuField {
                dims: grid.dims().to_vec(),
                buf,
                bits: Default::default(),
            })
        })
    }

    fn download(&mut self, f: &GpuField) -> Result<Grid> {
        let words = self.scoped(|s| s.read_devbuf(&f.buf))?;
        Grid::from_data(&f.dims, words.into_iter().map(|w| (w != 0) as u8).collect())
    }

    fn edt(&mut self, f: &GpuField, border: Border) -> Result<Vec<i32>> {
        self.scoped(|s| {
            let mut rec = s.recorder(&f.dims);
            let (dt, _) = s.record_edt(&mut rec, f, border)?;
            s.submit(rec);
            s.check_background(&dt, border)?;
            let w = s.read_devbuf(&dt)?;
            Ok(bytemuck::cast_vec(w))
        })
    }

    fn medial_axis(&mut self, f: &GpuField, border: Border) -> Result<(GpuLabels, Vec<Ball>)> {
        self.scoped(|s| s.medial_axis_inner(f, border))
    }

    fn read_dt(&mut self, l: &GpuLabels) -> Result<Vec<i32>> {
        self.scoped(|s| Ok(bytemuck::cast_vec(s.read_devbuf(&l.dt)?)))
    }

    fn read_labels(&mut self, l: &GpuLabels) -> Result<(Vec<i32>, Vec<u32>)> {
        self.scoped(|s| {
            let v = s.read_devbuf(&l.val)?;
            let lab = s.read_devbuf(&l.lab)?;
            Ok((bytemuck::cast_vec(v), lab))
        })
    }

    fn labels_at(&mut self, l: &GpuLabels, points: &[u32]) -> Result<Vec<u32>> {
        let n = l.lab.len;
        if let Some(&p) = points.iter().find(|&&p| p as usize >= n) {
            return Err(Error::Invalid(format!(
                "label query {p} outside a grid of {n} voxels"
            )));
        }
        if points.is_empty() {
            return Ok(Vec::new());
        }
        self.scoped(|s| {
            let mut rec = s.recorder(&l.dims);
            let pb = s.plain_init(points, "hdma points")?;
            let out = s.plain(points.len(), "hdma gathered")?;
            let p = Params {
                count: points.len() as u32,
                ..Default::default()
            };
            s.dispatch(
                &mut rec,
                Kernel::Gather,
                p,
                points.len(),
                &[Bind::Chunked(&l.lab), Bind::Plain(&pb), Bind::Plain(&out)],
            )?;
            s.stage(&mut rec, "gather")?;
            s.submit(rec);
            s.read_words(&out, 0, points.len())
        })
    }

    fn or_reduce(&mut self, f: &GpuField, factor: usize) -> Result<GpuField> {
        crate::backend::check_factor(factor)?;
        let cd = reduced_dims(&f.dims, factor);
        let n = check_dims(&cd)?;
        self.scoped(|s| {
            let mut rec = s.recorder(&f.dims);
            let out = s.alloc(n, "hdma field");
            let p = Params {
                din: dims4(dims3(&f.dims)),
                dout: dims4(dims3(&cd)),
                factor: factor as u32,
                ..Default::default()
            };
            s.dispatch(
                &mut rec,
                Kernel::OrReduce,
                p,
                n,
                &[Bind::Chunked(&f.buf), Bind::Chunked(&out)],
            )?;
            s.stage(&mut rec, "or_reduce")?;
            s.submit(rec);
            Ok(GpuField {
                dims: cd,
                buf: out,
                bits: Default::default(),
            })
        })
    }

    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<GpuField> {
        let n = check_dims(dims)?;
        self.check_voxels(dims, n)?;
        let d3 = dims3(dims);
        self.scoped(|s| {
            let mut rec = s.recorder(dims);
            let v = s.record_scatter(&mut rec, n, sites)?;
            let mut spare = Vec::new();
            let (v, _) =
                s.record_reverse(&mut rec, v, d3, d3, 0..dims.len(), Scale::UNIT, &mut spare)?;
            let out = s.alloc(n, "hdma field");
            s.dispatch(
                &mut rec,
                Kernel::Inside,
                Params::default(),
                n,
                &[Bind::Chunked(&v), Bind::Chunked(&out)],
            )?;
            s.stage(&mut rec, "inside")?;
            s.submit(rec);
            Ok(GpuField {
                dims: dims.to_vec(),
                buf: out,
                bits: Default::default(),
            })
        })
    }

    fn hamming(
        &mut self,
        object: &GpuField,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)> {
        let ns = check_dims(site_dims)?;
        self.check_voxels(site_dims, ns)?;
        crate::backend::check_scale(sc)?;
        let d = object.dims.len();
        let ds = dims3(site_dims);
        let dq = dims3(&object.dims);
        if (d..3).any(|a| ds[a] != dq[a]) {
            return Err(Error::Invalid(format!(
                "site lattice {site_dims:?} does not match the {d}-D object {:?}",
                object.dims
            )));
        }
        self.scoped(|s| {
            let mut rec = s.recorder(&object.dims);
            let v = s.record_scatter(&mut rec, ns, sites)?;
            let mut spare = Vec::new();
            let (v, dv) = s.record_reverse(&mut rec, v, ds, dq, 0..d - 1, sc, &mut spare)?;
            let axis = d - 1;
            let bits = s.record_bits(&mut rec, object, axis)?;
            let stack = s.reuse(&mut spare, v.len, "hdma stack");
            let counts = s.plain(2, "hdma counts")?;
            s.clear(&mut rec, &counts);
            let p = Params {
                din: dims4(dv),
                dout: dims4(dq),
                axis: axis as u32,
                qs: sc.qs,
                ps: sc.ps,
                po: sc.po,
                ..Default::default()
            };
            s.dispatch(
                &mut rec,
                Kernel::HammingPass,
                p,
                line_count(dq, axis),
                &[
                    Bind::Chunked(&v),
                    Bind::Chunked(&stack),
                    Bind::Chunked(bits),
                    Bind::Plain(&counts),
                ],
            )?;
            s.stage(&mut rec, "hamming_pass")?;
            s.submit(rec);
            let c = s.read_words(&counts, 0, 2)?;
            Ok((c[0] as u64, c[1] as u64))
        })
    }
}
