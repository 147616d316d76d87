//! The crate's one error type.
use std::path::PathBuf;

/// Everything that can go wrong in the library. Messages are one line and name the file when
/// there is one. New variants may come in a minor version: match with a `_` arm.
///
/// The GPU failures a renderer tells apart are their own variants: [`Error::OutOfMemory`],
/// [`Error::DeviceLost`], [`Error::LimitsTooLow`], [`Error::Validation`]; each keeps the wgpu
/// error it comes from as its [`std::error::Error::source`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        #[source]
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A file's content is malformed.
    #[error("{}: {msg}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// Grid dimensions that cannot be represented.
    #[error("invalid dimensions {dims:?}: {msg}")]
    Dims {
        /// The dimensions.
        dims: Vec<usize>,
        /// Why they are invalid.
        msg: String,
    },
    /// No voxel is above the threshold.
    #[error("empty object: no voxel is above the threshold")]
    EmptyObject,
    /// Border mode `ignore` on a grid without any background voxel.
    #[error("the object fills the whole grid: border mode 'ignore' has no background voxel, so the distance transform is infinite (use Border::Background)")]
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
    /// A GPU operation failed without a wgpu error to carry (a timeout, an uncaptured error
    /// recorded by the handler of a device hdma opened itself).
    #[error("GPU: {0}")]
    Gpu(String),
    /// The device ran out of memory (a wgpu out-of-memory error, captured in hdma's own error
    /// scope around its own work).
    #[error("GPU out of memory: {what}: {}", one_line(source))]
    OutOfMemory {
        /// What was being done.
        what: String,
        #[source]
        /// The captured wgpu error.
        source: wgpu::Error,
    },
    /// A validation error of hdma's own GPU work, captured in its own error scope (never one
    /// of the caller's: those stay with the caller's handler).
    #[error("GPU validation error: {what}: {}", one_line(source))]
    Validation {
        /// What was being done.
        what: String,
        #[source]
        /// The captured wgpu error.
        source: wgpu::Error,
    },
    /// Any other captured wgpu error (an internal error of the driver or of wgpu, a shader
    /// that does not compile).
    #[error("GPU: {what}: {}", one_line(source))]
    Wgpu {
        /// What failed.
        what: String,
        #[source]
        /// The captured wgpu error.
        source: wgpu::Error,
    },
    /// The device was lost (destroyed, reset by the driver, removed).
    #[error("GPU device lost: {reason}")]
    DeviceLost {
        /// What the driver or wgpu said.
        reason: String,
    },
    /// The device's limits are below what the work needs: create the device with
    /// [`crate::gpu::required_limits`] (or the adapter's own limits).
    #[error("the device's limit {limit} is {have}, this needs {needed}")]
    LimitsTooLow {
        /// The field of [`wgpu::Limits`].
        limit: &'static str,
        /// The value the work needs.
        needed: u64,
        /// The device's value.
        have: u64,
    },
    /// The build was cancelled through its [`crate::tree::CancelToken`].
    #[error("cancelled")]
    Cancelled,
    /// Waiting for the device failed.
    #[error("GPU: {what}: {source}")]
    Poll {
        /// What was being waited for.
        what: String,
        #[source]
        /// The poll error.
        source: wgpu::PollError,
    },
    /// Mapping a read-back buffer failed.
    #[error("GPU: {what}: {source}")]
    Map {
        /// Which buffer was being mapped.
        what: String,
        #[source]
        /// The mapping error.
        source: wgpu::BufferAsyncError,
    },
    /// Reading a mapped buffer failed.
    #[error("GPU: {what}: {source}")]
    MapRange {
        /// Which buffer was being read.
        what: String,
        #[source]
        /// The range error.
        source: wgpu::MapRangeError,
    },
    /// Requesting a device failed.
    #[error("GPU: {what}: {source}")]
    RequestDevice {
        /// What the device was requested for.
        what: String,
        #[source]
        /// The request error.
        source: wgpu::RequestDeviceError,
    },
    /// A broken invariant of hdma itself ("cannot happen"): a bug to report.
    #[error("internal error in {stage}: {what}")]
    Internal {
        /// The stage it happened in.
        stage: &'static str,
        /// What went wrong.
        what: String,
    },
    /// A sphere-tree file is malformed.
    #[error("{}: {msg}", path.display())]
    Tree {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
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
    /// The crate's error for a wgpu error captured while doing `what`: out of memory, a lost
    /// device, a validation error or any other.
    pub fn from_wgpu(what: impl Into<String>, source: wgpu::Error) -> Self {
        let what = what.into();
        match &source {
            wgpu::Error::OutOfMemory { .. } => Error::OutOfMemory { what, source },
            wgpu::Error::Validation { description, .. } => {
                // wgpu-core's `DeviceError::Lost` reads "Parent device is lost".
                if description.to_lowercase().contains("device is lost") {
                    Error::DeviceLost {
                        reason: format!("{what}: {}", one_line(&source)),
                    }
                } else {
                    Error::Validation { what, source }
                }
            }
            _ => Error::Wgpu { what, source },
        }
    }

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
