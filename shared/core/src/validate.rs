//! Validation of configuration values.
//!
//! Every parameter struct in the workspace implements [`Validate`]. Validation never stops at the
//! first problem: it collects all of them into [`Problems`], so `russ check` can print every
//! mistake in a config file at once, each naming the key, the value and what is allowed.

use std::fmt;

/// One invalid configuration value.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted key path, for example `robot.control.k_x`.
    pub key: String,
    /// The offending value as written (or as parsed).
    pub value: String,
    /// What would have been accepted, for example `a number in [0, 10]`.
    pub allowed: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}` = {}: allowed is {}",
            self.key, self.value, self.allowed
        )
    }
}

/// A list of problems found while validating a config.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Problems(pub Vec<Problem>);

impl Problems {
    pub fn push(
        &mut self,
        key: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) {
        self.0.push(Problem {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        });
    }

    /// Records a problem unless `lo <= value <= hi` (NaN is always a problem).
    pub fn range<T: PartialOrd + fmt::Display + Copy>(
        &mut self,
        key: impl fmt::Display,
        value: T,
        lo: T,
        hi: T,
    ) {
        if !(value >= lo && value <= hi) {
            self.push(key.to_string(), value, format!("a value in [{lo}, {hi}]"));
        }
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Implemented by every configuration struct.
pub trait Validate {
    /// Appends every problem of `self` to `problems`; `at` is the dotted path of `self` in the
    /// config file (for example `sim.renderer`), used as the prefix of each problem's key.
    fn validate(&self, at: &str, problems: &mut Problems);
}

/// Joins a parent key path and a field name: `key("sim", "depth_mm") == "sim.depth_mm"`.
pub fn key(at: &str, field: &str) -> String {
    if at.is_empty() {
        field.to_string()
    } else {
        format!("{at}.{field}")
    }
}
