//! Eye-tracker side of gaze-russ.
//!
//! - [`datagram`]: gaze datagram format v1 (UDP from a tracker bridge), encoder and decoder.
//! - [`checks`]: per-sample checks (flags, time, NaN, range), each rejection counted.
//! - [`mapping`]: where the image sits on the operator's screen; screen <-> pixel coordinates.
//! - [`clock`]: tracker clock -> host `CLOCK_MONOTONIC`, by a sliding-window minimum with drift.
//! - [`ingest`]: the whole input path with its [`GazeIngestCounters`].
//! - [`binning`]: gaze points grouped into each ultrasound frame's interval.
//! - [`presence`]: gaze silence, the operator's gaze not reaching the system.
//! - [`operator`]: a simulated sonographer's gaze (fixations, glances, blinks, intention switches).
//! - [`population`]: operators with habits drawn per recording, for training datasets.
//! - [`profiles`]: named simulated operators for evaluating estimators on unseen habits.
//! - [`replay`]: recorded gaze as a CSV file.
//! - [`recording`]: gaze recordings of the simulated dataset's sweeps (`shared/sim/DATASET.md`).
//! - [`plot`]: a PNG of one recording's gaze against its intended vessel.
//!
//! Times are i64 ns. Screen coordinates are normalised (0..1, origin top-left, y down). Pixel
//! coordinates are continuous `[x, y]` = `[column, row]` with pixel centres at `+0.5`, as in
//! `russ-vision`.

pub mod binning;
pub mod checks;
pub mod clock;
pub mod config;
pub mod datagram;
pub mod ingest;
pub mod mapping;
pub mod operator;
pub mod plot;
pub mod population;
pub mod presence;
pub mod profiles;
pub mod recording;
pub mod replay;
pub mod sample;

pub use binning::{BinningCounters, FrameBinner};
pub use checks::{Rejection, SampleChecker};
pub use clock::{ClockAligner, ClockParams};
pub use config::{GazeSection, GazeSource};
pub use datagram::{DatagramError, DatagramHeader, EncodeError, decode, encode};
pub use ingest::{
    CheckParams, GazeIngest, GazeIngestCounters, GazeIngestParams, GazeParamsError, GazePoint,
};
pub use mapping::{LayoutError, ScreenMapping, ScreenMappingParams, TrackerScreenParams};
pub use operator::{
    FrameGeometry, IntentionSwitch, OperatorModel, OperatorParams, OperatorTruth, SimulatedGaze,
    VisibleVessel,
};
pub use replay::{ReplayError, ReplayReader, ReplayWriter};
pub use sample::{EyeSample, TrackerSample, Validity};
