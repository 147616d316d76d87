//! The error stage: Hamming counts of a (resampled) union of balls against the object. The
//! sites are scattered and all but the last axis reverse-passed ([`crate::gpu::stages::reverse`]);
//! `hamming_pass` fuses the last pass with the counts against the object's bits along that
//! axis (`object_bits`, made once per object).
use crate::backend::Stage;
use crate::cpu::envelope::line_count;
use crate::error::{Error, Result};
use crate::gpu::backend::GpuField;
use crate::gpu::kernels::{dims4, HammingPass, ObjectBits, Params};
use crate::gpu::runtime::{DevBuf, Recorder, Runtime};
use crate::gpu::stages::reverse::{record_reverse, record_scatter, reuse};
use crate::medial::Scale;
use crate::medial::Site;
use crate::volume::dims3;

/// The object's bits along `axis` (`object_bits.wgsl`), recorded on first use.
fn record_bits<'a>(
    rt: &mut Runtime,
    rec: &mut Recorder,
    object: &'a GpuField,
    axis: usize,
) -> Result<&'a DevBuf> {
    if let Some(b) = object.bits.get() {
        return Ok(b);
    }
    let dq = dims3(&object.dims);
    let lines = line_count(dq, axis);
    let words = dq[axis].div_ceil(32) * lines;
    let bits = rt.alloc(words, "hdma object bits");
    let p = Params {
        dout: dims4(dq),
        axis: axis as u32,
        lines: lines as u32,
        ..Default::default()
    };
    let args = ObjectBits {
        object: &object.buf,
        bits: &bits,
    };
    rt.dispatch(rec, &args, p, words)?;
    rt.stage(rec, Stage::ObjectBits)?;
    Ok(object.bits.get_or_init(|| bits))
}

/// `(extra, missed)` of the union of `sites` on the lattice `site_dims` placed by `sc`
/// against `object` (the site lattice's extents checked by the caller).
pub(crate) fn hamming(
    rt: &mut Runtime,
    object: &GpuField,
    site_dims: &[usize],
    sc: Scale,
    sites: &[Site],
) -> Result<(u64, u64)> {
    let ns: usize = site_dims.iter().product();
    crate::backend::check_scale(sc)?;
    let d = object.dims.len();
    let ds = dims3(site_dims);
    let dq = dims3(&object.dims);
    if (d..3).any(|a| ds[a] != dq[a]) {
        return Err(Error::Invalid(format!(
            "site lattice {site_dims:?} does not match the {d}-D object {:?}",
            object.dims
        )));
    }
    rt.scoped(|rt| {
        let mut rec = rt.recorder(&object.dims);
        let v = record_scatter(rt, &mut rec, ns, sites)?;
        let mut spare = Vec::new();
        let (v, dv) = record_reverse(rt, &mut rec, v, ds, dq, 0..d - 1, sc, &mut spare)?;
        let axis = d - 1;
        let bits = record_bits(rt, &mut rec, object, axis)?;
        let stack = reuse(rt, &mut spare, v.len(), "hdma stack");
        drop(spare);
        let counts = rt.plain(2, "hdma counts")?;
        rt.clear(&mut rec, &counts);
        let p = Params {
            din: dims4(dv),
            dout: dims4(dq),
            axis: axis as u32,
            qs: sc.qs,
            ps: sc.ps,
            po: sc.po,
            ..Default::default()
        };
        let args = HammingPass {
            src: &v,
            stack: &stack,
            bits,
            counts: &counts,
        };
        rt.dispatch(&mut rec, &args, p, line_count(dq, axis))?;
        rt.stage(&mut rec, Stage::HammingPass)?;
        rt.submit(rec);
        let c = rt.read_words(&counts, 0, 2)?;
        Ok((c[0] as u64, c[1] as u64))
    })
}
