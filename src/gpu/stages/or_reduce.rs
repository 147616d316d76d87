//! The OR pyramid (`or_reduce`) and the label gather of the linking step (`gather`).
use crate::backend::Stage;
use crate::error::{Error, Result};
use crate::gpu::backend::{GpuField, GpuLabels};
use crate::gpu::kernels::{dims4, Gather, OrReduce, Params};
use crate::gpu::runtime::Runtime;
use crate::volume::{check_dims, dims3};

/// The field reduced by `factor`.
pub(crate) fn or_reduce(rt: &mut Runtime, f: &GpuField, factor: usize) -> Result<GpuField> {
    crate::backend::check_factor(factor)?;
    let cd = crate::cpu::or_reduce::reduced_dims(&f.dims, factor);
    let n = check_dims(&cd)?;
    rt.scoped(|rt| {
        let mut rec = rt.recorder(&f.dims);
        let words = n.div_ceil(32);
        let out = rt.alloc(words, "hdma field");
        let p = Params {
            din: dims4(dims3(&f.dims)),
            dout: dims4(dims3(&cd)),
            factor: factor as u32,
            ..Default::default()
        };
        let args = OrReduce {
            fine: &f.buf,
            coarse: &out,
        };
        rt.dispatch(&mut rec, &args, p, words)?;
        rt.stage(&mut rec, Stage::OrReduce)?;
        rt.submit(rec);
        Ok(GpuField {
            dims: cd,
            buf: out,
            bits: Default::default(),
        })
    })
}

/// Labels of `l` at `points`.
pub(crate) fn labels_at(rt: &mut Runtime, l: &GpuLabels, points: &[u32]) -> Result<Vec<u32>> {
    let n = l.lab.len();
    if let Some(&p) = points.iter().find(|&&p| p as usize >= n) {
        return Err(Error::Invalid(format!(
            "label query {p} outside a grid of {n} voxels"
        )));
    }
    if points.is_empty() {
        return Ok(Vec::new());
    }
    rt.scoped(|rt| {
        let mut rec = rt.recorder(&l.dims);
        let pb = rt.plain_init(points, "hdma points")?;
        let out = rt.plain(points.len(), "hdma gathered")?;
        let args = Gather {
            lab: &l.lab,
            points: &pb,
            out: &out,
        };
        rt.dispatch(&mut rec, &args, Params::default(), points.len())?;
        rt.stage(&mut rec, Stage::Gather)?;
        rt.submit(rec);
        rt.read_words(&out, 0, points.len())
    })
}
