//! The one config file that describes a whole gaze-russ system.
//!
//! The schema is layered like the crates: this crate owns the system-level sections (which
//! services run and how they are supervised, sizes, budgets) and embeds the parameter structs
//! of the libraries unchanged, so each parameter is defined and validated once, next to the
//! code that uses it. (DESIGN.md puts the schema in `core`; it lives here instead so that
//! `core` does not depend on every library.)
//!
//! Loading rejects unknown keys and wrong types (serde, with line and column) and then checks
//! every value's range, collecting all problems; each names the file, the key, the value and
//! what is allowed.

mod gaze;
mod grabber;
mod models;
mod robot;
mod schema;

pub use gaze::*;
pub use grabber::*;
pub use models::*;
pub use robot::*;
pub use schema::*;

use russ_core::validate::{Problems, Validate};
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

impl SystemConfig {
    /// Reads, parses and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates `text`; `path` only names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: SystemConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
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
}
