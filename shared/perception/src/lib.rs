//! What happens to a frame between capture and the controller, as libraries: the services
//! `russ-history`, `russ-estimator` and `russ-segmenter` run these, and so does `russ eval`, so
//! the evaluation measures exactly what the live system runs.
//!
//! - [`drift`]: the online correction of the tracker's calibration error;
//! - [`history`]: the estimator's `[2, T, h, w]` window from gaze heatmaps and fed-back masks;
//! - [`estimator`]: the learned intention estimator and the dwell-time heuristic;
//! - [`segmenter`]: the gaze-guided segmenter, target choice and the confidence map;
//! - [`config`]: the `[models]` and `[history]` sections they read.

pub mod config;
pub mod drift;
pub mod estimator;
pub mod history;
pub mod segmenter;

pub use config::{
    DriftCorrectionParams, EstimatorMode, HeuristicParams, HistorySection, ModelsConfig,
    ModelsSection, SegmenterMode, TargetRule,
};
