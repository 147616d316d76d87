//! Counted device buffers: [`DevBuf`] (per-voxel, in chunks) and [`PlainBuf`].
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Device bytes held by the buffers of one runtime, and the peak.
#[derive(Default, Debug)]
pub struct MemCount {
    /// The [`crate::gpu::GpuContext::id`] of the device the buffers live on.
    pub(crate) device: u64,
    pub(crate) cur: AtomicU64,
    pub(crate) peak: AtomicU64,
    /// Bumped on every free (the bind-group cache drops its groups then).
    pub(crate) frees: AtomicU64,
}

impl MemCount {
    pub(crate) fn add(&self, b: u64) {
        let now = self.cur.fetch_add(b, Ordering::Relaxed) + b;
        self.peak.fetch_max(now, Ordering::Relaxed);
    }
    fn sub(&self, b: u64) {
        self.cur.fetch_sub(b, Ordering::Relaxed);
        self.frees.fetch_add(1, Ordering::Relaxed);
    }
}

/// A counted allocation: subtracts itself when dropped.
#[derive(Debug)]
pub(crate) struct Counted {
    pub(crate) bytes: u64,
    pub(crate) mem: Arc<MemCount>,
}

impl Drop for Counted {
    fn drop(&mut self) {
        self.mem.sub(self.bytes);
    }
}

/// A per-voxel device array of `u32`/`i32`, split into chunks of `chunk` elements.
#[derive(Debug)]
pub struct DevBuf {
    pub(crate) parts: Vec<wgpu::Buffer>,
    pub(crate) len: usize,
    pub(crate) chunk: usize,
    pub(crate) _count: Counted,
}

impl DevBuf {
    /// The device buffers, in order: element `i` is word `i % chunk_len()` of buffer
    /// `i / chunk_len()` (one chunk unless the grid exceeds one storage binding).
    pub fn buffers(&self) -> &[wgpu::Buffer] {
        &self.parts
    }
    /// Elements per chunk.
    pub fn chunk_len(&self) -> usize {
        self.chunk
    }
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

/// One counted device buffer (lists, counters, the RDMA marks); derefs to the wgpu buffer.
#[derive(Debug)]
pub struct PlainBuf {
    pub(crate) buf: wgpu::Buffer,
    pub(crate) _count: Counted,
}

impl std::ops::Deref for PlainBuf {
    type Target = wgpu::Buffer;
    fn deref(&self) -> &wgpu::Buffer {
        &self.buf
    }
}

/// Usage of every storage buffer.
pub(crate) const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);
