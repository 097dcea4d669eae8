//! The gaze service's logic: tracker samples from the simulated operator, a UDP tracker bridge
//! or a replay file, through the one ingest path, into one raw gaze heatmap per ultrasound
//! frame. The binary (`russ-gaze`, `src/main.rs`) wires these to the channels; how to feed it
//! from a real tracker is in `services/gaze/README.md`.
//!
//! - [`heatmap`]: the frame-interval binning and the heatmap at the estimator's resolution.
//! - [`input`]: the three sources.
//! - [`stats`]: the counters line and rate-limited warnings.

pub mod heatmap;
pub mod input;
pub mod service;
pub mod stats;

pub use heatmap::{FrameHeatmap, HeatmapBuilder};
pub use input::{InputError, RecordingInput, ReplayInput, SimInput, UdpInput, UdpProblem};
pub use stats::GazeStats;
