//! `[gaze]` and `[history]`: eye-tracker input, raw gaze heatmaps and the 64-frame history.

use russ_core::validate::{Problems, Validate, key};
use russ_gaze::{GazeIngestParams, OperatorParams};
use russ_vision::{HeatmapParams, HistoryParams};
use serde::Deserialize;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GazeSection {
    /// Checks, clock alignment and screen mapping of tracker samples.
    pub ingest: GazeIngestParams,
    /// The simulated sonographer (source `sim`).
    pub operator: OperatorParams,
    pub heatmap: HeatmapParams,
}

impl Validate for GazeSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.ingest.validate(&key(at, "ingest"), p);
        self.operator.validate(&key(at, "operator"), p);
        self.heatmap.validate(&key(at, "heatmap"), p);
    }
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistorySection {
    pub ring: HistoryParams,
}

impl Validate for HistorySection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.ring.validate(&key(at, "ring"), p);
    }
}
