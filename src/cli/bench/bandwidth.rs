//! The memory-bandwidth test and the EDT floor it gives.
use hdma::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Bytes the separable EDT moves per voxel at best: three passes, each reading and writing
/// one 4-byte word per voxel.
pub const EDT_BYTES_PER_VOXEL: f64 = 24.0;

/// Default buffer of the bandwidth test, in MiB.
pub const DEFAULT_BANDWIDTH_MIB: usize = 256;

/// Result of the memory-bandwidth test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bandwidth {
    /// Size of each of the source and destination buffers.
    pub buffer_mib: usize,
    pub threads: usize,
    /// Best of the repetitions, bytes read + bytes written per second (the STREAM count).
    pub copy_1t_gbs: f64,
    pub copy_all_gbs: f64,
    /// `dst[i] = src[i] + 1` over u32.
    pub stream_1t_gbs: f64,
    pub stream_all_gbs: f64,
    /// The best of the four: the floor below uses it.
    pub best_gbs: f64,
    /// The best single-thread figure (for single-thread peers).
    pub best_1t_gbs: f64,
    pub edt_bytes_per_voxel: f64,
}

impl Bandwidth {
    /// Time to move [`EDT_BYTES_PER_VOXEL`] per voxel at the best bandwidth.
    pub fn edt_floor_s(&self, voxels: u64) -> f64 {
        EDT_BYTES_PER_VOXEL * voxels as f64 / (self.best_gbs * 1e9)
    }
}

/// Measures copy and stream bandwidth over two buffers of `mib` MiB, single-threaded and on
/// every rayon thread; best of `reps` repetitions each.
pub fn bandwidth(mib: usize, reps: usize) -> Result<Bandwidth> {
    if mib == 0 || mib > 16384 {
        return Err(Error::Invalid(format!(
            "bandwidth buffer of {mib} MiB: expected 1..=16384"
        )));
    }
    let reps = reps.max(1);
    let n = mib * (1 << 20) / 4;
    let src: Vec<u32> = (0..n as u32).collect();
    let mut dst = vec![1u32; n];
    let bytes = 2.0 * (n * 4) as f64;
    const CHUNK: usize = 1 << 18;
    let mut best = |f: &mut dyn FnMut(&[u32], &mut [u32])| {
        let mut b = 0.0f64;
        for _ in 0..reps {
            let t = Instant::now();
            f(&src, &mut dst);
            let s = t.elapsed().as_secs_f64().max(1e-9);
            b = b.max(bytes / s / 1e9);
        }
        b
    };
    let copy_1t = best(&mut |s, d| d.copy_from_slice(s));
    let copy_all = best(&mut |s, d| {
        d.par_chunks_mut(CHUNK)
            .zip(s.par_chunks(CHUNK))
            .for_each(|(d, s)| d.copy_from_slice(s))
    });
    let stream_1t = best(&mut |s, d| {
        for (d, s) in d.iter_mut().zip(s) {
            *d = s.wrapping_add(1);
        }
    });
    let stream_all = best(&mut |s, d| {
        d.par_chunks_mut(CHUNK)
            .zip(s.par_chunks(CHUNK))
            .for_each(|(d, s)| {
                for (d, s) in d.iter_mut().zip(s) {
                    *d = s.wrapping_add(1);
                }
            })
    });
    std::hint::black_box(&dst);
    let best_1t = copy_1t.max(stream_1t);
    Ok(Bandwidth {
        buffer_mib: mib,
        threads: rayon::current_num_threads(),
        copy_1t_gbs: copy_1t,
        copy_all_gbs: copy_all,
        stream_1t_gbs: stream_1t,
        stream_all_gbs: stream_all,
        best_gbs: best_1t.max(copy_all).max(stream_all),
        best_1t_gbs: best_1t,
        edt_bytes_per_voxel: EDT_BYTES_PER_VOXEL,
    })
}
