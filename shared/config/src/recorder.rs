//! `[recorder]`: where the recordings go.

use russ_core::validate::{Problems, Validate};
use serde::Deserialize;

/// `[recorder]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderSection {
    /// Folder of the recordings; empty: `<system.run_dir>/<domain>`. Each start writes
    /// `recording-<unix seconds>.mcap` there.
    pub dir: String,
}

impl Validate for RecorderSection {
    /// Any folder will do; whether it can be created is known when the recorder starts.
    fn validate(&self, _at: &str, _p: &mut Problems) {}
}
