//! Power labeling (`power_pass`, one pass per axis; the first takes its sites from DT², the
//! last marks the RDMA into [`crate::gpu::stages::rdma`]'s buffer), after the EDT: the whole
//! medial axis of one level.
use crate::backend::Stage;
use crate::cpu::envelope::line_count;
use crate::error::Result;
use crate::gpu::backend::{GpuField, GpuLabels};
use crate::gpu::kernels::{dims4, Params, PowerPass};
use crate::gpu::runtime::Runtime;
use crate::gpu::stages::{edt, rdma};
use crate::medial::Ball;
use crate::medial::Border;
use crate::volume::dims3;

/// The medial axis of one level, recorded and not yet read back.
pub(crate) struct Pending {
    dims: Vec<usize>,
    border: Border,
    dt: crate::gpu::runtime::DevBuf,
    val: crate::gpu::runtime::DevBuf,
    lab: crate::gpu::runtime::DevBuf,
    marks: rdma::Marks,
}

/// DT², power labels and the RDMA of `f`.
pub(crate) fn medial_axis(
    rt: &mut Runtime,
    f: &GpuField,
    border: Border,
) -> Result<(GpuLabels, Vec<Ball>)> {
    let mut rec = rt.recorder(&f.dims);
    let p = record(rt, &mut rec, f, border)?;
    rt.submit(rec);
    finish(rt, p)
}

/// The labels and balls of a recorded medial axis, after its commands were submitted.
pub(crate) fn finish(rt: &mut Runtime, p: Pending) -> Result<(GpuLabels, Vec<Ball>)> {
    edt::check_background(rt, &p.dt, p.border)?;
    let balls = p.marks.balls(rt, &p.dims, &p.dt)?;
    Ok((
        GpuLabels {
            dims: p.dims,
            dt: p.dt,
            val: p.val,
            lab: p.lab,
        },
        balls,
    ))
}

/// Records DT², the power passes and the RDMA marks of `f` into `rec`.
pub(crate) fn record(
    rt: &mut Runtime,
    rec: &mut crate::gpu::runtime::Recorder,
    f: &GpuField,
    border: Border,
) -> Result<Pending> {
    let d = dims3(&f.dims);
    let n = f.voxels();
    let (dt, spare) = edt::record(rt, rec, f, border)?;
    let marks = rdma::Marks::new(rt, rec, n)?;
    // The EDT's spare buffer holds the first values.
    let d_axes = f.dims.len();
    let va = spare.unwrap_or_else(|| rt.alloc(n, "hdma val"));
    let (mut va, mut la) = (va, rt.alloc(n, "hdma lab"));
    let dummy = rt.dummy_rw().clone();
    let rdma_of = |axis: usize| {
        if axis + 1 == d_axes {
            &*marks.buf
        } else {
            &dummy
        }
    };
    let p = Params {
        din: dims4(d),
        dout: dims4(d),
        first: 1,
        mark: (d_axes == 1) as u32,
        ..Default::default()
    };
    let args = PowerPass {
        dt: &dt,
        val_in: &dt,
        lab_in: &dt,
        val_out: &va,
        lab_out: &la,
        rdma: rdma_of(0),
    };
    rt.dispatch(rec, &args, p, line_count(d, 0))?;
    rt.stage(rec, Stage::PowerPass)?;
    if d_axes > 1 {
        let (mut vb, mut lb) = (rt.alloc(n, "hdma val"), rt.alloc(n, "hdma lab"));
        for axis in 1..d_axes {
            let p = Params {
                axis: axis as u32,
                first: 0,
                mark: (axis + 1 == d_axes) as u32,
                ..p
            };
            let args = PowerPass {
                dt: &dt,
                val_in: &va,
                lab_in: &la,
                val_out: &vb,
                lab_out: &lb,
                rdma: rdma_of(axis),
            };
            rt.dispatch(rec, &args, p, line_count(d, axis))?;
            rt.stage(rec, Stage::PowerPass)?;
            std::mem::swap(&mut va, &mut vb);
            std::mem::swap(&mut la, &mut lb);
        }
    }
    Ok(Pending {
        dims: f.dims.clone(),
        border,
        dt,
        val: va,
        lab: la,
        marks,
    })
}
