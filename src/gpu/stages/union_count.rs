//! The fitted levels' counts: lattice points and object voxels inside a union of free-centred
//! balls (`union_count`), one thread per lattice point of the rows that some ball reaches, from
//! the host's row lists ([`crate::cpu::union_count::row_lists`]).
use crate::backend::Stage;
use crate::cpu::union_count::{row_lists, RowLists, SEG};
use crate::error::{Error, Result};
use crate::gpu::backend::GpuField;
use crate::gpu::kernels::{dims4, Params, UnionCount};
use crate::gpu::runtime::Runtime;
use crate::volume::dims3;

// One segment per workgroup: its threads add up its counts in workgroup memory.
const _: () = assert!(SEG == crate::gpu::kernels::WORKGROUP as usize);

/// `(lattice points, object voxels)` inside the union of `balls` (`[cx, cy, cz, r2]`, 1/Q
/// units); `None` when the values or the lists do not fit the kernel or the device's buffers
/// (the caller counts on the host).
pub(crate) fn union_count(
    rt: &mut Runtime,
    object: &GpuField,
    balls: &[[i64; 4]],
) -> Result<Option<(u64, u64)>> {
    let d = object.dims.len();
    let Some(lists) = row_lists(d, balls) else {
        return Ok(None);
    };
    if lists.is_empty() {
        return Ok(Some((0, 0)));
    }
    match count(rt, object, &lists) {
        Err(Error::LimitsTooLow { .. }) => Ok(None),
        r => r.map(Some),
    }
}

/// The i32 lists as the u32 words a plain buffer holds (no copy).
fn words(v: &[i32]) -> &[u32] {
    bytemuck::cast_slice(v)
}

fn count(rt: &mut Runtime, object: &GpuField, lists: &RowLists) -> Result<(u64, u64)> {
    rt.scoped(|rt| {
        let n = lists.segments();
        let mut rec = rt.recorder(&object.dims);
        let rows = rt.plain_init(words(&lists.rows), "hdma union rows")?;
        let list = rt.plain_init(words(&lists.list), "hdma union list")?;
        let segs = rt.plain_init(words(&lists.segs), "hdma union segments")?;
        let out = rt.plain(2 * n, "hdma union counts")?;
        let p = Params {
            dout: dims4(dims3(&object.dims)),
            ..Default::default()
        };
        let args = UnionCount {
            object: &object.buf,
            rows: &rows,
            list: &list,
            segs: &segs,
            out: &out,
        };
        rt.dispatch(&mut rec, &args, p, SEG * n)?;
        rt.stage(&mut rec, Stage::UnionCount)?;
        rt.submit(rec);
        let c = rt.read_words(&out, 0, 2 * n)?;
        Ok(c.chunks(2)
            .fold((0u64, 0u64), |a, r| (a.0 + r[0] as u64, a.1 + r[1] as u64)))
    })
}
