//! The union of balls: `ball_scatter` (fill, then one thread per site), `reverse_pass` per
//! axis (also resampling, for the error stage), and `inside`.
use crate::backend::Stage;
use crate::cpu::envelope::line_count;
use crate::error::Result;
use crate::gpu::backend::GpuField;
use crate::gpu::kernels::{dims4, BallScatter, Fill, Inside, Params, ReversePass};
use crate::gpu::runtime::{DevBuf, Recorder, Runtime};
use crate::medial::Scale;
use crate::medial::Site;
use crate::volume::dims3;

/// Scatters `sites` (validated) onto a fresh INF grid of `n` voxels.
pub(crate) fn record_scatter(
    rt: &mut Runtime,
    rec: &mut Recorder,
    n: usize,
    sites: &[Site],
) -> Result<DevBuf> {
    crate::backend::check_sites(n, sites)?;
    let dst = rt.alloc(n, "hdma reverse");
    let fill = Params {
        fill: i32::MAX,
        ..Default::default()
    };
    let unused = rt.dummy_ro().clone();
    let args = Fill {
        sites: &unused,
        dst: &dst,
    };
    rt.dispatch(rec, &args, fill, n)?;
    if !sites.is_empty() {
        let words: Vec<u32> = sites
            .iter()
            .flat_map(|s| [s.index, s.weight as u32])
            .collect();
        let sb = rt.plain_init(&words, "hdma sites")?;
        let args = BallScatter {
            sites: &sb,
            dst: &dst,
        };
        rt.dispatch(rec, &args, Params::default(), sites.len())?;
    }
    rt.stage(rec, Stage::BallScatter)?;
    Ok(dst)
}

/// A buffer of at least `n` elements: a spare one (taken out of `spare`) or a new one.
pub(crate) fn reuse(rt: &Runtime, spare: &mut Vec<DevBuf>, n: usize, label: &str) -> DevBuf {
    match spare
        .iter()
        .position(|b| b.len >= n && b.chunk == rt.chunk_elements())
    {
        Some(i) => {
            let mut b = spare.swap_remove(i);
            b.len = n;
            b
        }
        None => rt.alloc(n, label),
    }
}

/// Reverse passes over `axes` from the lattice `ds` (extents of `cur`) towards the query
/// lattice `dq`; returns the values and their extents. Buffers no longer needed go to
/// `spare` (they stay alive until the recording is submitted anyway).
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_reverse(
    rt: &mut Runtime,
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
        rt.check_voxels(&nd, n)?;
        let next = reuse(rt, spare, n, "hdma reverse");
        let p = Params {
            din: dims4(cd),
            dout: dims4(nd),
            axis: axis as u32,
            qs: sc.qs,
            ps: sc.ps,
            po: sc.po,
            ..Default::default()
        };
        let args = ReversePass {
            src: &cur,
            dst: &next,
        };
        rt.dispatch(rec, &args, p, line_count(nd, axis))?;
        rt.stage(rec, Stage::ReversePass)?;
        spare.push(std::mem::replace(&mut cur, next));
        cd = nd;
    }
    Ok((cur, cd))
}

/// The union of open balls `sites` on a grid of `dims` (checked by the caller).
pub(crate) fn union_of_balls(rt: &mut Runtime, dims: &[usize], sites: &[Site]) -> Result<GpuField> {
    let n: usize = dims.iter().product();
    let d3 = dims3(dims);
    rt.scoped(|rt| {
        let mut rec = rt.recorder(dims);
        let v = record_scatter(rt, &mut rec, n, sites)?;
        let mut spare = Vec::new();
        let (v, _) = record_reverse(
            rt,
            &mut rec,
            v,
            d3,
            d3,
            0..dims.len(),
            Scale::UNIT,
            &mut spare,
        )?;
        drop(spare);
        let words = n.div_ceil(32);
        let out = rt.alloc(words, "hdma field");
        let args = Inside { val: &v, dst: &out };
        let p = Params {
            dout: dims4(d3),
            ..Default::default()
        };
        rt.dispatch(&mut rec, &args, p, words)?;
        rt.stage(&mut rec, Stage::Inside)?;
        rt.submit(rec);
        Ok(GpuField {
            dims: dims.to_vec(),
            buf: out,
            bits: Default::default(),
        })
    })
}
