//! Loading and validating gaze-russ's TOML config, and the sections every process shares.
//!
//! One file describes a whole system (`config/sim.toml` is the simulated default), but no
//! process reads all of it: each service deserialises [`Common`] (the system, sizes and its
//! own supervision entry) and its own sections, whose types live in the library that uses them
//! (`russ_robot::config`, `russ_perception::config`, ...). `russ-system` composes them into the
//! whole schema that `russ check` and `russ up` validate, unknown keys included. So the 1 kHz
//! controller links no renderer, dataset or ONNX Runtime code just to parse its config.
//!
//! Loading rejects unknown keys and wrong types inside a section (serde, with line and column)
//! and then checks every value's range, collecting all problems; each names the file, the key,
//! the value and what is allowed.

mod display;
mod grabber;
mod recorder;
mod schema;

pub use display::*;
pub use grabber::*;
pub use recorder::*;
pub use schema::*;

use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a config file was refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{}", InvalidDisplay(path, problems))]
    Invalid { path: PathBuf, problems: Problems },
}

struct InvalidDisplay<'a>(&'a PathBuf, &'a Problems);

impl fmt::Display for InvalidDisplay<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.1.0.len();
        write!(
            f,
            "{}: {n} invalid value{}",
            self.0.display(),
            if n == 1 { "" } else { "s" }
        )?;
        for p in &self.1.0 {
            write!(f, "\n  {}: {p}", self.0.display())?;
        }
        Ok(())
    }
}

/// Reads, parses and validates the config file `path` as `T` (the whole system, or one
/// process's view of it).
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

/// Parses and validates `text` as `T`; `path` only names the source in errors.
pub fn parse<T: DeserializeOwned + Validate>(text: &str, path: &Path) -> Result<T, ConfigError> {
    let config: T = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })?;
    let mut problems = Problems::default();
    config.validate("", &mut problems);
    if problems.is_empty() {
        Ok(config)
    } else {
        Err(ConfigError::Invalid {
            path: path.to_path_buf(),
            problems,
        })
    }
}

/// The sections every service process reads besides its own. Unknown top-level keys are
/// other processes' sections and are left to them (the whole schema rejects real strays).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub struct Common {
    pub system: SystemSection,
    pub sizes: Sizes,
    /// The supervised services, by name (a service reads its own entry: its CPU).
    pub services: BTreeMap<String, ServiceSpec>,
}

impl Validate for Common {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.system.validate(&key(at, "system"), p);
        self.sizes.validate(&key(at, "sizes"), p);
        for (name, spec) in &self.services {
            spec.validate(&key(&key(at, "services"), name), p);
        }
    }
}
