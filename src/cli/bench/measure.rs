//! The timing mechanism of `hdma bench`: wrappers that time every backend call and the
//! phases inside it (each backend's own [`Stage`] timings: GPU kernels through profiling, CPU
//! twins one by one), grouped into the report's stages by [`Stage`]. Everything that depends on how stage times are reported lives here.
use super::report::Samples;
use hdma::backend::{Backend, CpuBackend, Stage, StageTime};
use hdma::gpu::GpuBackend;
use hdma::medial::Ball;
use hdma::medial::Border;
use hdma::medial::Scale;
use hdma::medial::Site;
use hdma::tree::{build, BuildOptions, BuildStats, SphereTree};
use hdma::volume::Grid;
use hdma::Result;
use std::time::{Duration, Instant};

/// A phase inside one backend call: a GPU kernel (profiled) or a CPU twin.
pub struct Phase {
    stage: Stage,
    time: Duration,
}

/// A backend that can say where the time of its last calls went.
pub trait Clocked: Backend {
    /// Phases recorded since the last call.
    fn take_phases(&mut self) -> Vec<Phase>;
}

/// The phases of a backend's stage timings (both backends report [`StageTime`]s).
fn phases(timings: Vec<StageTime>) -> Vec<Phase> {
    timings
        .into_iter()
        .map(|t| Phase {
            stage: t.stage,
            time: t.time,
        })
        .collect()
}

impl Clocked for GpuBackend {
    fn take_phases(&mut self) -> Vec<Phase> {
        phases(Backend::take_timings(self))
    }
}

/// The CPU backend times its own twins (the EDT; power labeling with the RDMA marked in its
/// last pass; …) when profiling is on.
impl Clocked for CpuBackend {
    fn take_phases(&mut self) -> Vec<Phase> {
        phases(Backend::take_timings(self))
    }
}

/// One backend call of an instrumented build.
struct Event {
    method: &'static str,
    host: Duration,
    phases: Vec<Phase>,
}

/// Times every call of the wrapped backend.
struct Instrumented<'a, B: Clocked> {
    inner: &'a mut B,
    events: Vec<Event>,
}

impl<'a, B: Clocked> Instrumented<'a, B> {
    fn new(inner: &'a mut B) -> Self {
        let _ = inner.take_phases();
        Instrumented {
            inner,
            events: Vec::new(),
        }
    }
    fn call<T>(&mut self, method: &'static str, f: impl FnOnce(&mut B) -> T) -> T {
        let t = Instant::now();
        let r = f(self.inner);
        let host = t.elapsed();
        let phases = self.inner.take_phases();
        self.events.push(Event {
            method,
            host,
            phases,
        });
        r
    }
    fn host(&self, method: &str) -> Duration {
        self.events
            .iter()
            .filter(|e| e.method == method)
            .map(|e| e.host)
            .sum()
    }
    /// Total of the phases of `method` calls that are one of `of` (every level, or the first
    /// call only: the finest level). `None` when no such phase ran.
    fn phases(&self, method: &str, of: &[Stage], first_only: bool) -> Option<Duration> {
        let mut it: Box<dyn Iterator<Item = &Event>> =
            Box::new(self.events.iter().filter(|e| e.method == method));
        if first_only {
            it = Box::new(it.take(1));
        }
        let times: Vec<Duration> = it
            .flat_map(|e| e.phases.iter())
            .filter(|p| of.contains(&p.stage))
            .map(|p| p.time)
            .collect();
        (!times.is_empty()).then(|| times.into_iter().sum())
    }
    /// Every stage with its total, in order of first appearance.
    fn phase_totals(&self) -> Vec<(Stage, Duration)> {
        let mut out: Vec<(Stage, Duration)> = Vec::new();
        for p in self.events.iter().flat_map(|e| e.phases.iter()) {
            match out.iter_mut().find(|(n, _)| *n == p.stage) {
                Some((_, d)) => *d += p.time,
                None => out.push((p.stage, p.time)),
            }
        }
        out
    }
}

impl<'a, B: Clocked> Backend for Instrumented<'a, B> {
    type Field = B::Field;
    type Labels = B::Labels;
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn memory_need(&self) -> hdma::limits::Need {
        self.inner.memory_need()
    }
    fn device_memory(&self) -> Option<u64> {
        self.inner.device_memory()
    }
    fn field_dims(&self, f: &Self::Field) -> Vec<usize> {
        self.inner.field_dims(f)
    }
    fn upload(&mut self, grid: &Grid) -> Result<Self::Field> {
        self.call("upload", |b| b.upload(grid))
    }
    fn download(&mut self, f: &Self::Field) -> Result<Grid> {
        self.call("download", |b| b.download(f))
    }
    fn edt(&mut self, f: &Self::Field, border: Border) -> Result<Vec<i32>> {
        self.call("edt", |b| b.edt(f, border))
    }
    fn medial_axis(
        &mut self,
        f: &Self::Field,
        border: Border,
    ) -> Result<(Self::Labels, Vec<Ball>)> {
        self.call("medial_axis", |b| b.medial_axis(f, border))
    }
    fn read_dt(&mut self, l: &Self::Labels) -> Result<Vec<i32>> {
        self.call("read_dt", |b| b.read_dt(l))
    }
    fn read_labels(&mut self, l: &Self::Labels) -> Result<(Vec<i32>, Vec<u32>)> {
        self.call("read_labels", |b| b.read_labels(l))
    }
    fn labels_at(&mut self, l: &Self::Labels, points: &[u32]) -> Result<Vec<u32>> {
        self.call("labels_at", |b| b.labels_at(l, points))
    }
    fn or_reduce(&mut self, f: &Self::Field, factor: usize) -> Result<Self::Field> {
        self.call("or_reduce", |b| b.or_reduce(f, factor))
    }
    fn union_of_balls(&mut self, dims: &[usize], sites: &[Site]) -> Result<Self::Field> {
        self.call("union_of_balls", |b| b.union_of_balls(dims, sites))
    }
    fn hamming(
        &mut self,
        object: &Self::Field,
        site_dims: &[usize],
        sc: Scale,
        sites: &[Site],
    ) -> Result<(u64, u64)> {
        self.call("hamming", |b| b.hamming(object, site_dims, sc, sites))
    }
}

/// Hooks of a backend the generic measuring loop needs.
pub trait Bench: Clocked {
    /// Bytes read back from the device so far (GPU).
    fn read_back(&self) -> Option<u64>;
    /// Starts a new device-memory peak (GPU).
    fn reset_device_peak(&self) {}
    /// The most device bytes held at once since [`Bench::reset_device_peak`] (GPU).
    fn device_peak(&self) -> Option<u64> {
        None
    }
}

impl Bench for GpuBackend {
    fn read_back(&self) -> Option<u64> {
        Some(self.read_back_bytes())
    }
    fn reset_device_peak(&self) {
        self.reset_peak();
    }
    fn device_peak(&self) -> Option<u64> {
        Some(self.peak_device_bytes())
    }
}

impl Bench for CpuBackend {
    fn read_back(&self) -> Option<u64> {
        None
    }
}

/// The plain build of the CPU must be the real [`CpuBackend`]; the GPU's is the backend itself.
pub fn plain_build<B: Bench>(
    b: &mut B,
    plain_cpu: bool,
    grid: &Grid,
    opts: &BuildOptions,
) -> Result<(SphereTree, BuildStats)> {
    b.set_profiling(false);
    if plain_cpu {
        build(&mut CpuBackend, grid, opts, &mut |_| {})
    } else {
        build(b, grid, opts, &mut |_| {})
    }
}

/// One instrumented build (GPU: profiled): its tree and total; the stage times go to
/// `stages`, each phase's total (GPU kernels, CPU twins) to `kernels`.
pub fn instrumented_build<B: Bench>(
    b: &mut B,
    grid: &Grid,
    opts: &BuildOptions,
    stages: &mut Samples,
    kernels: &mut Samples,
) -> Result<(SphereTree, Duration)> {
    b.set_profiling(true);
    let mut ib = Instrumented::new(&mut *b);
    let t = Instant::now();
    let r = build(&mut ib, grid, opts, &mut |_| {});
    let itotal = t.elapsed();
    let (itree, ist) = r?;
    // Kernels (GPU) and twins (CPU) grouped into the report's stages.
    const EDT: &[Stage] = &[Stage::Edt, Stage::EdtFirst, Stage::EdtPass];
    const POWER: &[Stage] = &[Stage::PowerRdma, Stage::PowerPass];
    const RDMA: &[Stage] = &[Stage::RdmaCompact];
    for (key, of, first) in [
        ("edt", EDT, false),
        ("edt_finest", EDT, true),
        ("power", POWER, false),
        ("rdma", RDMA, false),
    ] {
        if let Some(d) = ib.phases("medial_axis", of, first) {
            stages.push(key, d);
        }
    }
    stages.push("medial_axis", ib.host("medial_axis"));
    stages.push("or_reduce", ib.host("or_reduce"));
    stages.push("linking", ist.linking);
    stages.push("reconstruction", ib.host("union_of_balls"));
    stages.push("extension", ist.extension);
    stages.push("error", ist.error);
    for (stage, d) in ib.phase_totals() {
        kernels.push(stage.name(), d);
    }
    b.set_profiling(false);
    let _ = b.take_phases();
    Ok((itree, itotal))
}

/// Direct calls on the finest level: upload, the EDT (with the DT² read-back) and the
/// per-voxel read-back, timed into `stages`.
pub fn direct_calls<B: Bench>(
    b: &mut B,
    grid: &Grid,
    border: Border,
    stages: &mut Samples,
) -> Result<()> {
    let t = Instant::now();
    let field = b.upload(grid)?;
    stages.push("upload", t.elapsed());
    let t = Instant::now();
    let dt = b.edt(&field, border)?;
    stages.push("edt_call", t.elapsed());
    drop(dt);
    let t = Instant::now();
    let back = b.download(&field)?;
    stages.push("read_back", t.elapsed());
    drop((back, field));
    let _ = b.take_phases();
    Ok(())
}
