//! Squared EDT: `edt_first` along x, then `edt_pass` along y and z (ping-pong).
use crate::backend::Stage;
use crate::cpu::envelope::line_count;
use crate::error::Result;
use crate::gpu::backend::GpuField;
use crate::gpu::kernels::{dims4, EdtFirst, EdtPass, Params};
use crate::gpu::runtime::{DevBuf, Recorder, Runtime};
use crate::medial::Border;
use crate::volume::dims3;

/// Records the EDT passes; returns DT² and the spare ping-pong buffer (when there is one).
pub(crate) fn record(
    rt: &mut Runtime,
    rec: &mut Recorder,
    f: &GpuField,
    border: Border,
) -> Result<(DevBuf, Option<DevBuf>)> {
    let d = dims3(&f.dims);
    let n = f.voxels();
    let border = match border {
        Border::Background => 0,
        Border::Ignore => 1,
    };
    let mut a = rt.alloc(n, "hdma dt");
    let p = Params {
        din: dims4(d),
        dout: dims4(d),
        border,
        ..Default::default()
    };
    let args = EdtFirst {
        field: &f.buf,
        dst: &a,
    };
    rt.dispatch(rec, &args, p, line_count(d, 0))?;
    rt.stage(rec, Stage::EdtFirst)?;
    let mut spare = None;
    if f.dims.len() > 1 {
        let mut b = rt.alloc(n, "hdma dt");
        for axis in 1..f.dims.len() {
            let p = Params {
                axis: axis as u32,
                ..p
            };
            let args = EdtPass { src: &a, dst: &b };
            rt.dispatch(rec, &args, p, line_count(d, axis))?;
            rt.stage(rec, Stage::EdtPass)?;
            std::mem::swap(&mut a, &mut b);
        }
        spare = Some(b);
    }
    Ok((a, spare))
}

/// Fails with [`crate::Error::NoBackground`] when an ignore-mode DT² is infinite (then it is
/// infinite everywhere: the grid has no background voxel).
pub(crate) fn check_background(rt: &mut Runtime, dt: &DevBuf, border: Border) -> Result<()> {
    if border == Border::Ignore {
        let v = rt.read_words(&dt.parts[0], 0, 1)?;
        if v.first().copied() == Some(i32::MAX as u32) {
            return Err(crate::Error::NoBackground);
        }
    }
    Ok(())
}
