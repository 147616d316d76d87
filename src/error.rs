//! The crate's one error type.
use std::path::PathBuf;

/// Everything that can go wrong in the library. Messages are one line and name the file when
/// there is one.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file's content is malformed.
    #[error("{}: {msg}", path.display())]
    Format { path: PathBuf, msg: String },
    /// Grid dimensions that cannot be represented.
    #[error("invalid dimensions {dims:?}: {msg}")]
    Dims { dims: Vec<usize>, msg: String },
    /// No voxel is above the threshold.
    #[error("empty object: no voxel is above the threshold")]
    EmptyObject,
    /// Border mode `ignore` on a grid without any background voxel.
    #[error("the object fills the whole grid: border mode 'ignore' has no background voxel, so the distance transform is infinite (use --border background)")]
    NoBackground,
    /// A parameter out of range.
    #[error("invalid argument: {0}")]
    Invalid(String),
    /// An intermediate would overflow the 32-bit integer arithmetic of the kernels.
    #[error("overflow: {0}")]
    Overflow(String),
    /// An input too large for the memory of the machine or of the device.
    #[error("not enough memory: {0}")]
    Memory(String),
    /// No GPU adapter could be found.
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    /// A GPU operation failed without a wgpu error to carry (device loss, a timeout, an
    /// uncaptured error recorded by the device's handler).
    #[error("GPU: {0}")]
    Gpu(String),
    /// A wgpu error captured in an error scope (validation, out of memory, compilation).
    #[error("GPU: {what}: {}", one_line(source))]
    Wgpu {
        /// What failed (`validation`, `out of memory`, `compiling kernel ...`).
        what: String,
        #[source]
        source: wgpu::Error,
    },
    /// Waiting for the device failed.
    #[error("GPU: {what}: {source}")]
    Poll {
        what: String,
        #[source]
        source: wgpu::PollError,
    },
    /// Mapping a read-back buffer failed.
    #[error("GPU: {what}: {source}")]
    Map {
        what: String,
        #[source]
        source: wgpu::BufferAsyncError,
    },
    /// Reading a mapped buffer failed.
    #[error("GPU: {what}: {source}")]
    MapRange {
        what: String,
        #[source]
        source: wgpu::MapRangeError,
    },
    /// Requesting a device failed.
    #[error("GPU: {what}: {source}")]
    RequestDevice {
        what: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// A broken invariant of hdma itself ("cannot happen"): a bug to report.
    #[error("internal error in {stage}: {what}")]
    Internal { stage: &'static str, what: String },
    /// A sphere-tree file is malformed.
    #[error("{}: {msg}", path.display())]
    Tree { path: PathBuf, msg: String },
}

/// Result with the crate's error.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A wgpu error (several indented lines) as one line.
pub(crate) fn one_line(e: &dyn std::fmt::Display) -> String {
    let s = e.to_string();
    let parts: Vec<&str> = s.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    parts.join(" ")
}

impl Error {
    /// Shorthand for an [`Error::Internal`].
    pub fn internal(stage: &'static str, what: impl Into<String>) -> Self {
        Error::Internal {
            stage,
            what: what.into(),
        }
    }
    /// Shorthand for a format error in `path`.
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
    /// Shorthand for an I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
