//! The gaze service's input path: datagram or sample -> checks -> clock alignment -> stale check
//! -> screen-to-pixel mapping -> [`GazePoint`]s, with every drop counted.

use crate::checks::{Rejection, SampleChecker};
use crate::clock::{ClockAligner, ClockParams};
use crate::datagram::{self, DatagramError, MAX_SAMPLES};
use crate::mapping::{ScreenMapping, ScreenMappingParams, TrackerScreenParams};
use crate::sample::TrackerSample;
use russ_core::validate::{Problems, Validate, key};

/// Everything the input path refused or lost, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GazeIngestCounters {
    /// Datagrams decoded.
    pub datagrams_accepted: u64,
    /// Datagrams refused for their size, sample count or trailing bytes.
    pub datagrams_bad_length: u64,
    /// Datagrams refused for their magic.
    pub datagrams_bad_magic: u64,
    /// Datagrams refused for their version.
    pub datagrams_bad_version: u64,
    /// Datagrams refused for header flags.
    pub datagrams_bad_flags: u64,
    /// Datagrams never received, from gaps in the sender's sequence counter.
    pub datagrams_lost: u64,
    /// Datagrams whose sequence counter was not after the previous one (duplicated, reordered,
    /// or the bridge restarted).
    pub datagrams_out_of_sequence: u64,
    /// Samples that became [`GazePoint`]s.
    pub samples_accepted: u64,
    /// Samples with validity bits that v1 does not define.
    pub samples_undefined_flags: u64,
    /// Samples with a negative timestamp.
    pub samples_negative_time: u64,
    /// Samples whose timestamp was not after the previous one.
    pub samples_non_monotonic: u64,
    /// Samples the tracker marked invalid (blinks, lost eyes).
    pub samples_tracker_invalid: u64,
    /// Samples with a NaN coordinate.
    pub samples_nan: u64,
    /// Samples with an infinite coordinate.
    pub samples_infinite: u64,
    /// Samples further off the screen than the margin.
    pub samples_out_of_range: u64,
    /// Samples on the screen but off the image, further than its margin
    /// ([`GazeIngest::with_image_margin_px`]).
    pub samples_off_image: u64,
    /// Samples older than the age limit after alignment.
    pub samples_stale: u64,
    /// Samples whose timestamp was far from what the clock offset predicts (glitches, and
    /// the first samples after a clock jump): rejected without touching the clock estimate.
    pub samples_clock_outlier: u64,
    /// Persistent tracker clock jumps the path re-aligned to.
    pub clock_realignments: u64,
}

impl GazeIngestCounters {
    /// Samples that entered the path, whatever became of them.
    pub fn samples_seen(&self) -> u64 {
        self.samples_accepted
            + self.samples_undefined_flags
            + self.samples_negative_time
            + self.samples_non_monotonic
            + self.samples_tracker_invalid
            + self.samples_nan
            + self.samples_infinite
            + self.samples_out_of_range
            + self.samples_off_image
            + self.samples_stale
            + self.samples_clock_outlier
    }

    /// Counts one sample check outcome (acceptance is counted later, when a point comes out).
    pub(crate) fn count(&mut self, result: Result<(), Rejection>) {
        let Err(rejection) = result else { return };
        let counter = match rejection {
            Rejection::UndefinedFlags => &mut self.samples_undefined_flags,
            Rejection::NegativeTime => &mut self.samples_negative_time,
            Rejection::NonMonotonicTime => &mut self.samples_non_monotonic,
            Rejection::TrackerInvalid => &mut self.samples_tracker_invalid,
            Rejection::NotANumber => &mut self.samples_nan,
            Rejection::Infinite => &mut self.samples_infinite,
            Rejection::OutOfRange => &mut self.samples_out_of_range,
        };
        *counter += 1;
    }

    fn count_datagram_error(&mut self, error: &DatagramError) {
        let counter = match error {
            DatagramError::BadMagic { .. } => &mut self.datagrams_bad_magic,
            DatagramError::UnsupportedVersion { .. } => &mut self.datagrams_bad_version,
            DatagramError::UnknownHeaderFlags { .. } => &mut self.datagrams_bad_flags,
            DatagramError::TooShort { .. }
            | DatagramError::BadSampleCount { .. }
            | DatagramError::Truncated { .. }
            | DatagramError::TrailingBytes { .. } => &mut self.datagrams_bad_length,
        };
        *counter += 1;
    }
}

/// Parameters of the input path (config section `gaze`).
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GazeIngestParams {
    /// Sample checks.
    pub checks: CheckParams,
    /// Where the image is on the screen while no operator display publishes its layout.
    pub screen: ScreenMappingParams,
    /// The tracker's screen calibration, for the display's layout.
    pub tracker: TrackerScreenParams,
    /// Tracker clock alignment.
    pub clock: ClockParams,
}

/// Parameters of the sample checks (config section `gaze.checks`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckParams {
    /// How far outside `[0, 1]` a normalised screen coordinate may lie, fraction of the screen.
    /// Default 0.05.
    pub screen_margin: f32,
}

impl Default for CheckParams {
    fn default() -> Self {
        Self {
            screen_margin: 0.05,
        }
    }
}

impl Validate for CheckParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(key(at, "screen_margin"), self.screen_margin, 0.0, 1.0);
    }
}

impl Validate for GazeIngestParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        self.checks.validate(&key(at, "checks"), problems);
        self.screen.validate(&key(at, "screen"), problems);
        self.tracker.validate(&key(at, "tracker"), problems);
        self.clock.validate(&key(at, "clock"), problems);
    }
}

/// Invalid configuration of the input path; the text lists every problem with its key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid gaze parameters: {0}")]
pub struct GazeParamsError(pub String);

/// Checks `params` at `at`, turning problems into one error.
pub(crate) fn check_params(params: &impl Validate, at: &str) -> Result<(), GazeParamsError> {
    let mut problems = Problems::default();
    params.validate(at, &mut problems);
    if problems.is_empty() {
        Ok(())
    } else {
        let text: Vec<String> = problems.0.iter().map(ToString::to_string).collect();
        Err(GazeParamsError(text.join("; ")))
    }
}

/// A gaze point ready for the heatmap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GazePoint {
    /// When the eye was there, host `CLOCK_MONOTONIC`, ns.
    pub host_ns: i64,
    /// Where, continuous pixel coordinates `[x, y]` of the configured image grid.
    pub pixel_xy: [f32; 2],
}

/// The input path; holds the checker, clock aligner, mapping and counters.
#[derive(Debug, Clone)]
pub struct GazeIngest {
    checker: SampleChecker,
    aligner: ClockAligner,
    mapping: ScreenMapping,
    /// How far off the image a point is still kept, px `[x, y]` of the grid.
    image_margin_px: [f32; 2],
    counters: GazeIngestCounters,
    last_sequence: Option<u32>,
    decoded: Vec<TrackerSample>,
    max_jump_ns: i64,
    jump_confirm_samples: u32,
    /// Outliers in a row that agree: (their `arrival - tracker`, how many).
    jump: Option<(i64, u32)>,
}

impl GazeIngest {
    /// An input path mapping onto a `width_px x height_px` grid.
    pub fn new(
        params: &GazeIngestParams,
        width_px: usize,
        height_px: usize,
    ) -> Result<Self, GazeParamsError> {
        check_params(params, "gaze")?;
        if width_px == 0 || height_px == 0 {
            return Err(GazeParamsError(format!(
                "gaze image grid must be at least 1x1 px, got {width_px}x{height_px}"
            )));
        }
        Ok(Self {
            checker: SampleChecker::new(params.checks.screen_margin),
            aligner: ClockAligner::new(&params.clock),
            mapping: ScreenMapping::new(&params.screen, width_px, height_px),
            image_margin_px: [0.0, 0.0],
            counters: GazeIngestCounters::default(),
            last_sequence: None,
            decoded: Vec::with_capacity(MAX_SAMPLES),
            max_jump_ns: (params.clock.max_jump_ms * 1e6) as i64,
            jump_confirm_samples: params.clock.jump_confirm_samples,
            jump: None,
        })
    }

    /// Keeps the points up to `margin_px` (`[x, y]`, px of the grid) off the image, with their
    /// coordinates off it, instead of counting them off the image: the heatmap's kernel
    /// reaches into the image from that far ([`russ_vision::GazeHeatmapper::reach_px`]), and
    /// the gaze on a vessel at the image's edge lands there as often as inside.
    pub fn with_image_margin_px(mut self, margin_px: [f32; 2]) -> Self {
        self.image_margin_px = margin_px;
        self
    }

    /// Decodes one datagram that arrived at host `arrival_ns` and appends its usable points to
    /// `out`. A refused datagram is counted and returned as the error; its samples are dropped.
    pub fn ingest_datagram(
        &mut self,
        bytes: &[u8],
        arrival_ns: i64,
        out: &mut Vec<GazePoint>,
    ) -> Result<(), DatagramError> {
        self.decoded.clear();
        let header = match datagram::decode(bytes, &mut self.decoded) {
            Ok(header) => header,
            Err(error) => {
                self.counters.count_datagram_error(&error);
                return Err(error);
            }
        };
        self.counters.datagrams_accepted += 1;
        if let Some(last) = self.last_sequence {
            // Wrapping difference read as signed: small negative values are reordering.
            let step = header.sequence.wrapping_sub(last) as i32;
            if step > 1 {
                self.counters.datagrams_lost += (step - 1) as u64;
            } else if step <= 0 {
                self.counters.datagrams_out_of_sequence += 1;
            }
        }
        self.last_sequence = Some(header.sequence);
        for i in 0..self.decoded.len() {
            let sample = self.decoded[i];
            self.ingest_sample(sample, arrival_ns, out);
        }
        Ok(())
    }

    /// Runs one sample (from a datagram, a replay file or the simulator) that arrived at host
    /// `arrival_ns` through the path; appends its point to `out` if it survives.
    pub fn ingest_sample(
        &mut self,
        mut sample: TrackerSample,
        arrival_ns: i64,
        out: &mut Vec<GazePoint>,
    ) {
        if self.is_clock_outlier(&sample, arrival_ns) {
            self.counters.samples_clock_outlier += 1;
            return;
        }
        if self.checker.check(&mut sample, &mut self.counters).is_err() {
            return;
        }
        self.aligner.observe(sample.timestamp_ns, arrival_ns);
        let Some(host_ns) = self.aligner.to_host_ns(sample.timestamp_ns, arrival_ns) else {
            return;
        };
        if self.aligner.is_stale(host_ns, arrival_ns) {
            self.counters.samples_stale += 1;
            return;
        }
        match self
            .mapping
            .to_pixel_within(sample.screen_xy, self.image_margin_px)
        {
            Some(pixel_xy) => {
                self.counters.samples_accepted += 1;
                out.push(GazePoint { host_ns, pixel_xy });
            }
            None => self.counters.samples_off_image += 1,
        }
    }

    /// Whether `sample`'s timestamp is far from what the clock offset predicts. Such a sample
    /// is kept away from the aligner and the monotonic check; once `jump_confirm_samples` of
    /// them in a row agree, the clock jumped for good and both start again from it.
    fn is_clock_outlier(&mut self, sample: &TrackerSample, arrival_ns: i64) -> bool {
        let Some(expected) = self.aligner.offset_ns(arrival_ns) else {
            return false;
        };
        if sample.timestamp_ns < 0 {
            return false;
        }
        let observed = arrival_ns.saturating_sub(sample.timestamp_ns);
        if observed.abs_diff(expected) <= self.max_jump_ns as u64 {
            self.jump = None;
            return false;
        }
        let tolerance = (self.max_jump_ns / 10) as u64;
        let run = match self.jump {
            Some((offset, run)) if observed.abs_diff(offset) <= tolerance => run + 1,
            _ => 1,
        };
        if run < self.jump_confirm_samples {
            self.jump = Some((observed, run));
            return true;
        }
        self.jump = None;
        self.aligner.reset();
        self.checker.reset();
        self.counters.clock_realignments += 1;
        false
    }

    /// What has been refused or lost so far.
    pub fn counters(&self) -> GazeIngestCounters {
        self.counters
    }

    /// The clock aligner (offset and drift estimates).
    pub fn aligner(&self) -> &ClockAligner {
        &self.aligner
    }

    /// The screen-to-pixel mapping in use.
    pub fn mapping(&self) -> &ScreenMapping {
        &self.mapping
    }

    /// Maps from now on with `mapping` (the operator display's new layout).
    pub fn set_mapping(&mut self, mapping: ScreenMapping) {
        self.mapping = mapping;
    }
}
