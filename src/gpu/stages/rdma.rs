//! The RDMA marks filled by the last power pass ([`RdmaHeader`], then the bits, then a list of
//! `(index, dt)` pairs) and the ball list read from them: the list itself, or, when it
//! overflowed, the bits compacted by `rdma_compact`.
use crate::backend::Stage;
use crate::error::{Error, Result};
use crate::gpu::kernels::{dims4, Params, RdmaCompact, RdmaHeader, RDMA_HEADER_WORDS};
use crate::gpu::runtime::{DevBuf, PlainBuf, Recorder, Runtime};
use crate::medial::Ball;
use crate::volume::dims3;

/// The header's `pad` before the recorded commands clear it.
const SENTINEL: u32 = 0x5EED_0001;

/// The marks buffer of one medial axis.
pub(crate) struct Marks {
    pub buf: PlainBuf,
    header: RdmaHeader,
}

impl Marks {
    /// A cleared marks buffer for `n` voxels, its header written.
    pub fn new(rt: &mut Runtime, rec: &mut Recorder, n: usize) -> Result<Self> {
        let lim = rt.ctx.device.limits();
        let max_words = (lim.max_storage_buffer_binding_size.min(lim.max_buffer_size) / 4) as usize;
        let nw = (n >> 5) + 1;
        if RDMA_HEADER_WORDS + nw > max_words {
            return Err(Error::LimitsTooLow {
                limit: "max_storage_buffer_binding_size",
                needed: 4 * (RDMA_HEADER_WORDS + nw) as u64,
                have: 4 * max_words as u64,
            });
        }
        let cap = (n / 32)
            .max(1024)
            .min((max_words - RDMA_HEADER_WORDS - nw) / 2);
        let buf = rt.plain(RDMA_HEADER_WORDS + nw + 2 * cap, "hdma rdma marks")?;
        // `pad` is a sentinel: written non-zero with the header (the queue's next
        // submission), cleared by a recorded command. Still set at read time, it says the
        // recorded commands never ran (a caller's encoder dropped or submitted too late).
        let header = RdmaHeader {
            marked: 0,
            bit_words: nw as u32,
            list_cap: cap as u32,
            pad: SENTINEL,
        };
        // The header goes with the next submission, before the recorded clears.
        rt.ctx
            .queue
            .write_buffer(&buf, 0, bytemuck::bytes_of(&header));
        rt.clear_range(rec, &buf, 12, 4);
        rt.clear_from(rec, &buf, std::mem::size_of::<RdmaHeader>() as u64);
        Ok(Marks { buf, header })
    }

    /// The marked balls in increasing index order (after the marking pass was submitted).
    pub fn balls(&self, rt: &mut Runtime, dims: &[usize], dt: &DevBuf) -> Result<Vec<Ball>> {
        let head = rt.read_words(&self.buf, 0, 4)?;
        if head.get(3) != Some(&0) {
            return Err(Error::Invalid(
                "the medial axis was read before its commands ran: submit the encoder given to \
                 encode_medial_axis, then call finish_medial_axis with that submission's index"
                    .into(),
            ));
        }
        let marked = head[0] as usize;
        let mut balls = Vec::with_capacity(marked);
        if marked == 0 {
            return Ok(balls);
        }
        let (nw, cap) = (
            self.header.bit_words as usize,
            self.header.list_cap as usize,
        );
        let words = if marked <= cap {
            rt.read_words(&self.buf, RDMA_HEADER_WORDS + nw, 2 * marked)?
        } else {
            // The list overflowed: compact the marked bits.
            let d = dims3(dims);
            let mut rec = rt.recorder(dims);
            let list = rt.plain(2 * marked, "hdma rdma list")?;
            let cursor = rt.plain(1, "hdma cursor")?;
            rt.clear(&mut rec, &cursor);
            let p = Params {
                din: dims4(d),
                dout: dims4(d),
                list_cap: marked as u32,
                ..Default::default()
            };
            let args = RdmaCompact {
                rdma: &self.buf,
                dt,
                list: &list,
                cursor: &cursor,
            };
            rt.dispatch(&mut rec, &args, p, dt.len())?;
            rt.stage(&mut rec, Stage::RdmaCompact)?;
            rt.submit(rec);
            rt.read_words(&list, 0, 2 * marked)?
        };
        balls.extend(words.chunks_exact(2).map(|w| Ball {
            index: w[0],
            r2: w[1] as i32,
        }));
        balls.sort_unstable();
        Ok(balls)
    }
}
