//! Waiting on the device, the one read-back of the crate, and error scopes.
use crate::error::{Error, Result};
use crate::gpu::device::GpuContext;
use std::time::{Duration, Instant};

/// Waits for `idx` (or everything submitted), reporting a timeout or device loss.
pub(crate) fn wait(
    ctx: &GpuContext,
    idx: Option<wgpu::SubmissionIndex>,
    timeout: Option<Duration>,
) -> Result<()> {
    ctx.device
        .poll(wgpu::PollType::Wait {
            submission_index: idx,
            timeout,
        })
        .map_err(|source| {
            // A lost device explains a failed wait.
            ctx.check_faults().err().unwrap_or(Error::Poll {
                what: "waiting for the device".into(),
                source,
            })
        })?;
    ctx.check_faults()
}

/// Copies `words` u32 from `src` at word `offset` back to the host: the one read-back of the
/// crate (backend and renderer), safe when several threads share the context.
pub(crate) fn read_words(
    ctx: &GpuContext,
    src: &wgpu::Buffer,
    offset: usize,
    words: usize,
    timeout: Option<Duration>,
) -> Result<Vec<u32>> {
    if words == 0 {
        return Ok(Vec::new());
    }
    let size = (words * 4) as u64;
    let dev = &ctx.device;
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
    let idx = ctx.queue.submit([enc.finish()]);
    let mine = idx.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        let _ = tx.send(r);
    });
    wait(ctx, Some(idx), timeout)?;
    // The map callback runs inside whichever thread polls the device next: when another
    // thread shares the context, it may be that thread, a little later. So poll and wait
    // on the channel until the callback arrives, a fault shows, or the timeout passes.
    let deadline = timeout.and_then(|t| Instant::now().checked_add(t));
    let r = loop {
        match rx.try_recv() {
            Ok(r) => break r,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                return Err(Error::internal("read-back", "a buffer map was dropped"))
            }
            Err(std::sync::mpsc::TryRecvError::Empty) => {}
        }
        // Only this read-back's submission: never wait for the caller's own work.
        dev.poll(wgpu::PollType::Wait {
            submission_index: Some(mine.clone()),
            timeout,
        })
        .map_err(|source| Error::Poll {
            what: "waiting for a buffer map".into(),
            source,
        })?;
        ctx.check_faults()?;
        if let Ok(r) = rx.recv_timeout(Duration::from_millis(2)) {
            break r;
        }
        if deadline.is_some_and(|d| Instant::now() > d) {
            return Err(Error::Gpu(
                "a read-back never completed (device hung or lost)".into(),
            ));
        }
    };
    r.map_err(|source| Error::Map {
        what: "mapping a read-back buffer".into(),
        source,
    })?;
    let out = {
        let view = staging
            .get_mapped_range(..)
            .map_err(|source| Error::MapRange {
                what: "reading a mapped buffer".into(),
                source,
            })?;
        bytemuck::cast_slice::<u8, u32>(&view).to_vec()
    };
    staging.unmap();
    Ok(out)
}

/// Runs `f` inside validation and out-of-memory error scopes; a device fault, then a captured
/// error, wins over `f`'s result.
pub(crate) fn scoped<T>(ctx: &GpuContext, f: impl FnOnce() -> Result<T>) -> Result<T> {
    ctx.check_faults()?;
    let (r, err) = capture(&ctx.device, f);
    let failed = err.is_some() || r.is_err();
    // A lost device explains any validation error that follows it; its callback only runs
    // when the device is polled.
    if failed {
        let _ = ctx.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(Duration::from_secs(5)),
        });
    }
    ctx.check_faults()?;
    // On a borrowed device the loss callback is the caller's, and wgpu drops the "device
    // lost" errors themselves: ask the device.
    if failed && is_lost(&ctx.device) {
        let what = match (&err, &r) {
            (Some(e), _) => crate::error::one_line(e),
            (None, Err(e)) => e.to_string(),
            (None, Ok(_)) => String::new(),
        };
        return Err(Error::DeviceLost {
            reason: format!(
                "the device is lost (destroyed, reset or removed); hdma's work failed with: {what}"
            ),
        });
    }
    if let Some(source) = err {
        return Err(Error::from_wgpu("hdma's GPU work", source));
    }
    r
}

/// Runs `f` inside internal, out-of-memory and validation error scopes of this thread (wgpu's
/// scopes are per thread) and returns its value with the error they caught, if any: out of
/// memory first, then validation, then internal. Every hdma device call goes through it,
/// so nothing of hdma's reaches a device's uncaptured-error handler.
pub(crate) fn capture<T>(device: &wgpu::Device, f: impl FnOnce() -> T) -> (T, Option<wgpu::Error>) {
    let int = device.push_error_scope(wgpu::ErrorFilter::Internal);
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let val = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let r = f();
    let ve = pollster::block_on(val.pop());
    let oe = pollster::block_on(oom.pop());
    let ie = pollster::block_on(int.pop());
    (r, oe.or(ve).or(ie))
}

/// Whether `device` is lost: an invalid request (a buffer both MAP_READ and MAP_WRITE) gives a
/// validation error on a live device, and nothing on a lost one (wgpu checks the device first
/// and leaves the loss to the device-lost callback, which may be the caller's).
pub(crate) fn is_lost(device: &wgpu::Device) -> bool {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let probe = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("hdma device-loss probe"),
        size: 4,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::MAP_WRITE,
        mapped_at_creation: false,
    });
    drop(probe);
    pollster::block_on(scope.pop()).is_none()
}
