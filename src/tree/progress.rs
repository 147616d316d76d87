//! Structured progress, cancellation and builds on a thread of their own.
use super::{build_with, BuildOptions, BuildStats, SphereTree};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::volume::Grid;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// What a build is doing when it reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Phase {
    /// The finest level, the exact medial axis (RDMA) of the input, is done.
    Leaves,
    /// A coarser level of the paper's pyramid (`reversible`, `extended`) is done.
    Pyramid,
    /// A fitted level of the tight tree is done.
    Fitting,
    /// The budget cut (`max_spheres`) is done.
    Budget,
    /// A note (why the pyramid stopped early, ...).
    Note,
    /// The tree is complete (errors counted, coverage checked).
    Done,
}

/// One report of a build's progress.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Progress {
    /// What was just done.
    pub phase: Phase,
    /// The level just done, counted from the finest level (0 = the leaves). In the finished
    /// tree, where `levels[0]` is the root, it is `levels[levels.len() - 1 - level]`.
    pub level: usize,
    /// Spheres of that level.
    pub spheres: usize,
    /// An estimate of the fraction of the build done, in `0.0 ..= 1.0`, never decreasing.
    pub fraction: f64,
    /// The same report as one line of text (what `hdma build -v` prints).
    pub message: String,
}

impl std::fmt::Display for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// Stops a build: [`CancelToken::cancel`] from any thread makes the build return
/// [`Error::Cancelled`] at its next check (between levels, and between the steps of a
/// level), releasing what it holds on the device.
#[derive(Clone, Debug, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    /// A token not cancelled yet.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks the builds holding this token to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
    /// Whether [`CancelToken::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// The build's side of progress and cancellation.
pub(crate) struct Reporter<'a> {
    sink: &'a mut dyn FnMut(&Progress),
    cancel: Option<&'a CancelToken>,
    fraction: f64,
}

impl<'a> Reporter<'a> {
    pub fn new(sink: &'a mut dyn FnMut(&Progress), cancel: Option<&'a CancelToken>) -> Self {
        Reporter {
            sink,
            cancel,
            fraction: 0.0,
        }
    }

    /// The build's cancel token, if any.
    pub fn token(&self) -> Option<CancelToken> {
        self.cancel.cloned()
    }

    /// Fails with [`Error::Cancelled`] once the token is cancelled.
    pub fn check(&self) -> Result<()> {
        match self.cancel {
            Some(c) if c.is_cancelled() => Err(Error::Cancelled),
            _ => Ok(()),
        }
    }

    /// Reports, then checks for cancellation.
    pub fn say(
        &mut self,
        phase: Phase,
        level: usize,
        spheres: usize,
        fraction: f64,
        message: String,
    ) -> Result<()> {
        self.fraction = self.fraction.max(fraction.clamp(0.0, 1.0));
        (self.sink)(&Progress {
            phase,
            level,
            spheres,
            fraction: self.fraction,
            message,
        });
        self.check()
    }

    /// A note that changes nothing but the text.
    pub fn note(&mut self, message: String) -> Result<()> {
        let f = self.fraction;
        self.say(Phase::Note, 0, 0, f, message)
    }
}

/// What a build thread gives back: the backend and the build's result.
type Outcome<B> = (B, Result<(SphereTree, BuildStats)>);

/// A build running on a thread of its own ([`spawn_build`]).
///
/// Dropping the handle without [`BuildHandle::join`] cancels the build (its thread ends at
/// the next check and releases the backend).
pub struct BuildHandle<B> {
    thread: Option<std::thread::JoinHandle<Outcome<B>>>,
    cancel: CancelToken,
    latest: Arc<Mutex<Option<Progress>>>,
}

impl<B> BuildHandle<B> {
    /// Asks the build to stop; [`BuildHandle::join`] then gives [`Error::Cancelled`] (or the
    /// tree, when it finished first).
    pub fn cancel(&self) {
        self.cancel.cancel();
    }
    /// The latest progress report, if any.
    pub fn progress(&self) -> Option<Progress> {
        self.latest.lock().ok().and_then(|g| g.clone())
    }
    /// Whether the build has ended (then [`BuildHandle::join`] does not block).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }
    /// Waits for the end of the build; gives the backend back with the result.
    pub fn join(mut self) -> (B, Result<(SphereTree, BuildStats)>) {
        let t = self.thread.take().expect("joined once");
        match t.join() {
            Ok(r) => r,
            Err(p) => std::panic::resume_unwind(p),
        }
    }
}

impl<B> Drop for BuildHandle<B> {
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.cancel.cancel();
        }
    }
}

/// Starts [`build_with`] on a new thread, so the caller's thread (a renderer's frame loop)
/// never blocks on it: poll [`BuildHandle::progress`] and [`BuildHandle::is_finished`] each
/// frame, [`BuildHandle::cancel`] to stop it.
///
/// ```
/// # fn main() -> hdma::Result<()> {
/// use hdma::backend::CpuBackend;
/// let grid = hdma::shapes::parse_shape("torus:32")?;
/// let job = hdma::tree::spawn_build(CpuBackend, grid, Default::default());
/// while !job.is_finished() {
///     if let Some(p) = job.progress() {
///         assert!((0.0..=1.0).contains(&p.fraction));
///     }
///     std::thread::sleep(std::time::Duration::from_millis(5));
/// }
/// let (_backend, result) = job.join();
/// let (tree, _stats) = result?;
/// assert!(tree.levels.len() > 1);
/// # Ok(()) }
/// ```
pub fn spawn_build<B: Backend + Send + 'static>(
    mut backend: B,
    grid: Grid,
    opts: BuildOptions,
) -> BuildHandle<B> {
    let cancel = CancelToken::new();
    let latest = Arc::new(Mutex::new(None));
    let (c, l) = (cancel.clone(), latest.clone());
    let thread = std::thread::spawn(move || {
        let mut sink = |p: &Progress| {
            if let Ok(mut g) = l.lock() {
                *g = Some(p.clone());
            }
        };
        let r = build_with(&mut backend, &grid, &opts, &mut sink, Some(&c));
        (backend, r)
    });
    BuildHandle {
        thread: Some(thread),
        cancel,
        latest,
    }
}
