//! What a benchmark measures: its inputs, the build options, and the configuration a child
//! process is given (as JSON).
use crate::cli::backend::BackendKind;
use hdma::medial::Border;
use hdma::tree::{Algorithm, BuildOptions};
use hdma::volume::Grid;
use hdma::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One input of a benchmark.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InputSpec {
    /// A volume file (any format [`hdma::io::read_image`] reads).
    File(PathBuf),
    /// A built-in shape ([`hdma::shapes::parse_shape`]).
    Shape(String),
}

impl InputSpec {
    /// A short name: the file name, or `shape SPEC`.
    pub fn name(&self) -> String {
        match self {
            InputSpec::File(p) => p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.display().to_string()),
            InputSpec::Shape(s) => format!("shape {s}"),
        }
    }

    /// Reads the object (`value > threshold` for files).
    pub fn load(&self, threshold: u64) -> Result<Grid> {
        match self {
            InputSpec::File(p) => {
                hdma::io::read_grid(p, &hdma::io::ReadOptions::default(), threshold)
            }
            InputSpec::Shape(s) => hdma::shapes::parse_shape(s),
        }
    }
}

/// What every measured build does.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Config {
    /// Measured rounds per input and backend (≥ 1).
    pub runs: usize,
    /// Unmeasured builds before them.
    pub warmup: usize,
    /// Rounds (of the first `runs`) that also do the instrumented build and the direct stage
    /// calls; `None` = every round, 0 = whole builds only (for very large inputs).
    #[serde(default)]
    pub stage_runs: Option<usize>,
    /// Pyramid factor.
    pub factor: usize,
    /// Border mode.
    pub border: Border,
    /// Foreground threshold of file inputs.
    pub threshold: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            runs: 5,
            warmup: 1,
            stage_runs: None,
            factor: 2,
            border: Border::Background,
            threshold: 0,
        }
    }
}

impl Config {
    pub fn check(&self) -> Result<()> {
        if self.runs == 0 {
            return Err(Error::Invalid("--runs must be at least 1".into()));
        }
        if self.factor < 2 {
            return Err(Error::Invalid(format!(
                "factor {}: the pyramid needs a factor of at least 2",
                self.factor
            )));
        }
        Ok(())
    }

    pub fn options(&self) -> BuildOptions {
        BuildOptions {
            algorithm: Algorithm::Extended,
            factor: self.factor,
            border: self.border,
            dag: false,
            check_leaves: false,
            ..Default::default()
        }
    }
}

/// What a child process (`hdma bench --child JSON`) measures: one input on one backend.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChildConfig {
    pub input: InputSpec,
    pub backend: BackendKind,
    pub config: Config,
}
