//! The lean GPU engine under [`crate::gpu::GpuBackend`] and the renderer: device buffers
//! ([`DevBuf`], [`PlainBuf`]) with a count of the device bytes they hold and its peak, the one
//! read-back (`read_words`), error scopes (`scoped`), and dispatch recording with a cache
//! of uniform buffers and bind groups.
//!
//! # Device bytes
//!
//! Every buffer allocated through a [`Runtime`] adds its size to the runtime's count while
//! its handle lives ([`Runtime::device_bytes`]); [`Runtime::peak_device_bytes`] is the
//! largest count since the last [`Runtime::reset_peak`]. Staging, uniform and dummy buffers
//! (a few bytes, or transient) are not counted. wgpu frees a dropped buffer's memory once the
//! submitted work that uses it has completed, so the count is what the backend holds, not a
//! measure of the driver's allocations.
use crate::backend::{Stage, StageTime};
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use crate::gpu::kernels::{heaviest, storage_bindings, Bind, KernelArgs, WORKGROUP};
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

mod buffers;
mod sync;
use buffers::Counted;
pub(crate) use buffers::STORAGE;
pub use buffers::{DevBuf, MemCount, PlainBuf};
pub(crate) use sync::{capture, is_lost, read_words, scoped, wait};

/// The workgroup grid of `threads` threads: `(x, y)` with `x ≤` the device's limit.
pub(crate) fn workgroups(ctx: &GpuContext, threads: usize) -> Result<(u32, u32)> {
    let groups = (threads as u64).div_ceil(WORKGROUP as u64);
    let maxd = ctx
        .device
        .limits()
        .max_compute_workgroups_per_dimension
        .max(1) as u64;
    let x = groups.min(maxd);
    let y = groups.div_ceil(x.max(1));
    if y > maxd {
        return Err(Error::internal(
            "dispatch",
            format!("{threads} threads need more workgroups than the device allows"),
        ));
    }
    Ok((x as u32, y as u32))
}

/// Chunks per per-voxel buffer of a dispatch: the most any of its buffers has.
fn chunks_of(binds: &[Bind]) -> u32 {
    binds
        .iter()
        .map(|b| match b {
            Bind::Chunked(d) => d.parts.len(),
            Bind::Plain(_) => 1,
        })
        .max()
        .unwrap_or(1)
        .max(1) as u32
}

/// The buffers bound by a dispatch, in binding order (binding 0 = `uniform`); chunks a
/// buffer lacks are filled with the dummy of its access.
fn bound<'a>(
    def: &crate::gpu::kernels::KernelDef,
    binds: &'a [Bind<'a>],
    chunks: u32,
    uniform: &'a wgpu::Buffer,
    dummy: [&'a wgpu::Buffer; 2],
) -> Result<Vec<&'a wgpu::Buffer>> {
    let mut out = vec![uniform];
    for (b, bd) in binds.iter().zip(def.bindings) {
        match (b, bd.chunked) {
            (Bind::Chunked(d), true) => {
                for c in 0..chunks as usize {
                    out.push(d.parts.get(c).unwrap_or(dummy[bd.read_write() as usize]));
                }
            }
            (Bind::Plain(buf), false) => out.push(buf),
            _ => {
                return Err(Error::internal(
                    "dispatch",
                    format!("kernel {}: chunked/plain binding mismatch", def.file),
                ))
            }
        }
    }
    Ok(out)
}

/// Records one dispatch of a kernel whose buffers are all plain, with `uniform` bytes, on a
/// fresh encoder, and submits it (the renderer's path; no caches).
pub(crate) fn dispatch_once<A: KernelArgs>(
    ctx: &GpuContext,
    args: &A,
    uniform: &[u8],
    threads: usize,
) -> Result<wgpu::SubmissionIndex> {
    let def = A::KERNEL.def();
    let dev = &ctx.device;
    let pipe = ctx.kernels.get(dev, A::KERNEL, 1, 0)?;
    let ubuf = uniform_buffer(ctx, uniform);
    let binds = args.binds();
    let bufs = bound(def, &binds, 1, &ubuf, [&ubuf, &ubuf])?;
    let bg = bind_group(ctx, def.file, &pipe.layout, &bufs);
    let (x, y) = workgroups(ctx, threads)?;
    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some(def.file),
    });
    record_pass(&mut enc, def.file, &pipe.pipeline, &bg, (x, y));
    Ok(ctx.queue.submit([enc.finish()]))
}

/// Records one compute pass dispatching `pipeline` with `bg` over `groups` workgroups.
fn record_pass(
    enc: &mut wgpu::CommandEncoder,
    label: &str,
    pipeline: &wgpu::ComputePipeline,
    bg: &wgpu::BindGroup,
    (x, y): (u32, u32),
) {
    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some(label),
        timestamp_writes: None,
    });
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, bg, &[]);
    pass.dispatch_workgroups(x, y, 1);
}

fn uniform_buffer(ctx: &GpuContext, bytes: &[u8]) -> wgpu::Buffer {
    // Not `create_buffer_init`: it panics when the device is lost.
    let b = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("hdma params"),
        size: (bytes.len() as u64).next_multiple_of(16).max(16),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    ctx.queue.write_buffer(&b, 0, bytes);
    b
}

fn bind_group(
    ctx: &GpuContext,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    bufs: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = bufs
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// Commands being recorded for one backend operation.
pub(crate) struct Recorder {
    enc: wgpu::CommandEncoder,
    started: Instant,
    dims: Vec<usize>,
}

/// Cached uniform buffers (by content) and bind groups (by kernel variant and buffers) kept
/// at most this many each.
const CACHE: usize = 256;

/// A bind group's identity: kernel, chunks, chunk shift and the buffers bound.
type GroupKey = (crate::gpu::kernels::Kernel, u32, u32, Vec<wgpu::Buffer>);

/// Buffers, read-back, scopes and dispatch of one backend.
pub struct Runtime {
    pub(crate) ctx: Arc<GpuContext>,
    /// log2 of the elements per chunk of a per-voxel buffer.
    pub(crate) shift: u32,
    max_chunks: usize,
    dummy: [wgpu::Buffer; 2],
    pub(crate) timeout: Option<Duration>,
    profiling: bool,
    timings: Vec<StageTime>,
    read_back: u64,
    /// Submissions, and the read-backs among them (each waits for the device).
    submits: std::sync::atomic::AtomicU64,
    waits: u64,
    mem: Arc<MemCount>,
    uniforms: HashMap<Vec<u8>, wgpu::Buffer>,
    groups: HashMap<GroupKey, wgpu::BindGroup>,
    groups_frees: u64,
}

impl Runtime {
    /// A runtime on `ctx` with per-voxel buffers in chunks of `2^shift` elements.
    pub(crate) fn new(ctx: Arc<GpuContext>, shift: u32, max_chunks: usize) -> Self {
        let id = ctx.id;
        let mk = |label| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 32,
                usage: STORAGE,
                mapped_at_creation: false,
            })
        };
        let dummy = [mk("hdma dummy ro"), mk("hdma dummy rw")];
        Runtime {
            ctx,
            shift,
            max_chunks,
            dummy,
            timeout: Some(Duration::from_secs(1800)),
            profiling: false,
            timings: Vec::new(),
            read_back: 0,
            submits: Default::default(),
            waits: 0,
            mem: Arc::new(MemCount {
                device: id,
                ..Default::default()
            }),
            uniforms: HashMap::new(),
            groups: HashMap::new(),
            groups_frees: 0,
        }
    }

    /// Elements per chunk of a per-voxel buffer.
    pub(crate) fn chunk_elements(&self) -> usize {
        1usize << self.shift
    }

    /// The largest number of voxels of a grid this device supports.
    pub(crate) fn max_voxels(&self) -> usize {
        self.max_chunks
            .saturating_mul(self.chunk_elements())
            .min(crate::volume::MAX_VOXELS)
    }

    /// The read-only and the read-write dummy buffer (bound where a kernel's buffer is
    /// unused).
    pub(crate) fn dummy_ro(&self) -> &wgpu::Buffer {
        &self.dummy[0]
    }
    pub(crate) fn dummy_rw(&self) -> &wgpu::Buffer {
        &self.dummy[1]
    }

    /// Fails with [`Error::Dims`] when a grid of `n` voxels does not fit the device.
    pub(crate) fn check_voxels(&self, dims: &[usize], n: usize) -> Result<()> {
        if n > self.max_voxels() {
            let chunks = n.div_ceil(self.chunk_elements());
            let (def, per_kernel) = heaviest(chunks as u32);
            return Err(Error::Dims {
                dims: dims.to_vec(),
                msg: format!(
                    "{n} voxels need {chunks} storage bindings of {} MiB per buffer ({per_kernel} \
                     in kernel {}); this device allows {} storage buffers per shader stage, i.e. \
                     at most {} voxels",
                    (self.chunk_elements() * 4) >> 20,
                    def.file,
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

    /// Device bytes held now.
    pub fn device_bytes(&self) -> u64 {
        self.mem.cur.load(Ordering::Relaxed)
    }
    /// The most device bytes held at once since the last [`Runtime::reset_peak`].
    pub fn peak_device_bytes(&self) -> u64 {
        self.mem.peak.load(Ordering::Relaxed)
    }
    /// Starts a new peak from the bytes held now.
    pub fn reset_peak(&self) {
        self.mem.peak.store(self.device_bytes(), Ordering::Relaxed);
    }
    /// Bytes read back so far.
    pub(crate) fn read_back_bytes(&self) -> u64 {
        self.read_back
    }

    /// `(submissions, blocking read-backs)` so far.
    pub(crate) fn submissions(&self) -> (u64, u64) {
        (self.submits.load(Ordering::Relaxed), self.waits)
    }

    pub(crate) fn set_profiling(&mut self, on: bool) {
        self.profiling = on;
    }
    pub(crate) fn take_timings(&mut self) -> Vec<StageTime> {
        std::mem::take(&mut self.timings)
    }

    fn counted(&self, bytes: u64) -> Counted {
        self.mem.add(bytes);
        Counted {
            bytes,
            mem: self.mem.clone(),
        }
    }

    /// A per-voxel buffer of `n` elements.
    pub(crate) fn alloc(&self, n: usize, label: &str) -> DevBuf {
        let chunk = self.chunk_elements();
        let mut bytes = 0;
        let parts = (0..n.div_ceil(chunk).max(1))
            .map(|c| {
                let elems = (n - c * chunk).min(chunk).max(1);
                bytes += (elems * 4) as u64;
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
            _count: self.counted(bytes),
        }
    }

    /// One buffer of `words` words (at least one).
    pub(crate) fn plain(&self, words: usize, label: &str) -> Result<PlainBuf> {
        let size = (words.max(1) * 4) as u64;
        let lim = self.ctx.device.limits();
        if size > lim.max_storage_buffer_binding_size.min(lim.max_buffer_size) {
            return Err(Error::LimitsTooLow {
                limit: if size > lim.max_buffer_size {
                    "max_buffer_size"
                } else {
                    "max_storage_buffer_binding_size"
                },
                needed: size,
                have: lim.max_storage_buffer_binding_size.min(lim.max_buffer_size),
            });
        }
        let buf = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: STORAGE,
            mapped_at_creation: false,
        });
        Ok(PlainBuf {
            buf,
            _count: self.counted(size),
        })
    }

    /// [`Runtime::plain`] holding `words`.
    pub(crate) fn plain_init(&self, words: &[u32], label: &str) -> Result<PlainBuf> {
        let b = self.plain(words.len(), label)?;
        if !words.is_empty() {
            self.ctx
                .queue
                .write_buffer(&b, 0, bytemuck::cast_slice(words));
        }
        Ok(b)
    }

    /// Writes `data` to the start of `b`.
    pub(crate) fn write_devbuf(&self, b: &DevBuf, data: &[u32]) {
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

    /// [`read_words`] with this runtime's timeout, counted in [`Runtime::read_back_bytes`].
    pub(crate) fn read_words(
        &mut self,
        src: &wgpu::Buffer,
        offset: usize,
        words: usize,
    ) -> Result<Vec<u32>> {
        let out = read_words(&self.ctx, src, offset, words, self.timeout)?;
        self.read_back += (words * 4) as u64;
        self.waits += 1;
        self.submits.fetch_add(1, Ordering::Relaxed);
        Ok(out)
    }

    /// Every element of `b`.
    pub(crate) fn read_devbuf(&mut self, b: &DevBuf) -> Result<Vec<u32>> {
        let mut out = Vec::with_capacity(b.len);
        for (c, part) in b.parts.iter().enumerate() {
            let n = (b.len - c * b.chunk).min(b.chunk);
            out.extend(self.read_words(part, 0, n)?);
        }
        Ok(out)
    }

    /// [`scoped`] on this runtime.
    pub(crate) fn scoped<T>(&mut self, f: impl FnOnce(&mut Self) -> Result<T>) -> Result<T> {
        let ctx = self.ctx.clone();
        scoped(&ctx, || f(self))
    }

    // ---- recording -----------------------------------------------------------------------

    pub(crate) fn recorder(&self, dims: &[usize]) -> Recorder {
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

    /// Records into the caller's `enc` for the duration of `f` (profiling off: nothing is
    /// submitted), then hands the encoder back with hdma's passes appended.
    pub(crate) fn record_into<T>(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        dims: &[usize],
        f: impl FnOnce(&mut Self, &mut Recorder) -> Result<T>,
    ) -> Result<T> {
        let placeholder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("hdma placeholder"),
            });
        let mut rec = Recorder {
            enc: std::mem::replace(enc, placeholder),
            started: Instant::now(),
            dims: dims.to_vec(),
        };
        let profiling = std::mem::replace(&mut self.profiling, false);
        let r = f(self, &mut rec);
        self.profiling = profiling;
        *enc = rec.enc;
        r
    }

    /// Submits what `rec` holds (without waiting).
    pub(crate) fn submit(&self, rec: Recorder) -> wgpu::SubmissionIndex {
        self.submits.fetch_add(1, Ordering::Relaxed);
        self.ctx.queue.submit([rec.enc.finish()])
    }

    /// End of a stage: when profiling, submit, wait and record its time.
    pub(crate) fn stage(&mut self, rec: &mut Recorder, stage: Stage) -> Result<()> {
        if !self.profiling {
            return Ok(());
        }
        let fresh = self.recorder(&rec.dims);
        let old = std::mem::replace(rec, fresh);
        let started = old.started;
        let idx = self.submit(old);
        wait(&self.ctx, Some(idx), self.timeout)?;
        self.timings.push(StageTime {
            stage,
            dims: rec.dims.clone(),
            time: started.elapsed(),
        });
        rec.started = Instant::now();
        Ok(())
    }

    /// Clears `b` to zero.
    pub(crate) fn clear(&self, rec: &mut Recorder, b: &wgpu::Buffer) {
        rec.enc.clear_buffer(b, 0, None);
    }

    /// Clears `size` bytes of `b` from byte `offset`.
    pub(crate) fn clear_range(&self, rec: &mut Recorder, b: &wgpu::Buffer, offset: u64, size: u64) {
        rec.enc.clear_buffer(b, offset, Some(size));
    }

    /// Clears `b` from byte `offset` on.
    pub(crate) fn clear_from(&self, rec: &mut Recorder, b: &wgpu::Buffer, offset: u64) {
        rec.enc.clear_buffer(b, offset, None);
    }

    /// A uniform buffer holding `bytes` (one per distinct content: never rewritten, so that
    /// every dispatch of one recording sees its own parameters).
    fn uniform(&mut self, bytes: &[u8]) -> wgpu::Buffer {
        if let Some(b) = self.uniforms.get(bytes) {
            return b.clone();
        }
        if self.uniforms.len() >= CACHE {
            self.uniforms.clear();
            self.groups.clear();
        }
        let b = uniform_buffer(&self.ctx, bytes);
        self.uniforms.insert(bytes.to_vec(), b.clone());
        b
    }

    /// Records `args` of one kernel with parameters `p` over `threads` threads (none when 0).
    pub(crate) fn dispatch<A: KernelArgs>(
        &mut self,
        rec: &mut Recorder,
        args: &A,
        mut p: crate::gpu::kernels::Params,
        threads: usize,
    ) -> Result<()> {
        if threads == 0 {
            return Ok(());
        }
        let k = A::KERNEL;
        let def = k.def();
        let binds = args.binds();
        let chunks = chunks_of(&binds);
        let ctx = self.ctx.clone();
        let lim = ctx.device.limits();
        let need = storage_bindings(def, chunks);
        if need > lim.max_storage_buffers_per_shader_stage {
            return Err(Error::internal(
                "dispatch",
                format!(
                    "kernel {} needs {need} storage bindings; the device allows {}",
                    def.file, lim.max_storage_buffers_per_shader_stage
                ),
            ));
        }
        let pipe = ctx.kernels.get(&ctx.device, k, chunks, self.shift)?;
        p.threads = u32::try_from(threads)
            .map_err(|_| Error::internal("dispatch", format!("{threads} threads")))?;
        let ubuf = self.uniform(bytemuck::bytes_of(&p));
        let [d0, d1] = &self.dummy;
        let bufs = bound(def, &binds, chunks, &ubuf, [d0, d1])?;
        // A freed buffer may be held by a cached group: drop them all then.
        let frees = self.mem.frees.load(Ordering::Relaxed);
        if frees != self.groups_frees || self.groups.len() >= CACHE {
            self.groups.clear();
            self.groups_frees = frees;
        }
        let key = (
            k,
            chunks,
            self.shift,
            bufs.iter().map(|b| (*b).clone()).collect::<Vec<_>>(),
        );
        let bg = match self.groups.get(&key) {
            Some(g) => g.clone(),
            None => {
                let g = bind_group(&ctx, def.file, &pipe.layout, &bufs);
                self.groups.insert(key, g.clone());
                g
            }
        };
        let groups = workgroups(&ctx, threads)?;
        record_pass(&mut rec.enc, def.file, &pipe.pipeline, &bg, groups);
        Ok(())
    }
}
