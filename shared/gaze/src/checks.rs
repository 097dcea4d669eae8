//! Per-sample checks applied to every tracker sample, whatever its source (UDP, replay,
//! simulation), with a counter per rejection reason.

use crate::ingest::GazeIngestCounters;
use crate::sample::{TrackerSample, Validity};

/// Why a sample was not used. Each reason has its own counter in [`GazeIngestCounters`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Validity bits outside [`Validity::DEFINED`] are set.
    UndefinedFlags,
    /// The tracker timestamp is negative.
    NegativeTime,
    /// The timestamp is not after the previous sample's (duplicate, reordered, clock reset).
    NonMonotonicTime,
    /// The tracker says the gaze point is not valid (blink, eyes not found). Not an error: these
    /// are the missing samples of blinks.
    TrackerInvalid,
    /// A coordinate is NaN.
    NotANumber,
    /// A coordinate is infinite.
    Infinite,
    /// A coordinate lies further off the screen than the margin allows.
    OutOfRange,
}

/// Checks samples in arrival order; remembers the last timestamp to refuse non-monotonic time.
#[derive(Debug, Clone)]
pub struct SampleChecker {
    screen_margin: f32,
    last_timestamp_ns: Option<i64>,
}

impl SampleChecker {
    /// `screen_margin`: how far outside `[0, 1]` a normalised coordinate may lie and still be
    /// accepted (trackers report slightly off-screen points near the edges).
    pub fn new(screen_margin: f32) -> Self {
        Self {
            screen_margin,
            last_timestamp_ns: None,
        }
    }

    /// Forgets the last timestamp, after the tracker restarted its clock on purpose.
    pub fn reset(&mut self) {
        self.last_timestamp_ns = None;
    }

    /// Checks `sample`, counts the outcome in `counters` and says why it is rejected, if it is.
    /// Per-eye fields whose values are not finite lose their validity bit instead of rejecting
    /// the sample, since only the combined point drives the heatmap.
    pub fn check(
        &mut self,
        sample: &mut TrackerSample,
        counters: &mut GazeIngestCounters,
    ) -> Result<(), Rejection> {
        let result = self.judge(sample);
        counters.count(result);
        result
    }

    fn judge(&mut self, sample: &mut TrackerSample) -> Result<(), Rejection> {
        if sample.validity.0 & !Validity::DEFINED != 0 {
            return Err(Rejection::UndefinedFlags);
        }
        if sample.timestamp_ns < 0 {
            return Err(Rejection::NegativeTime);
        }
        if self
            .last_timestamp_ns
            .is_some_and(|last| sample.timestamp_ns <= last)
        {
            return Err(Rejection::NonMonotonicTime);
        }
        // A blink sample still carries a valid time: later samples must come after it.
        self.last_timestamp_ns = Some(sample.timestamp_ns);
        for (bit, eye) in [
            (Validity::LEFT_EYE, &sample.left),
            (Validity::RIGHT_EYE, &sample.right),
        ] {
            let finite = eye.screen_xy.iter().all(|v| v.is_finite()) && eye.pupil_mm.is_finite();
            if !finite {
                sample.validity.0 &= !bit;
            }
        }
        if !sample.validity.has(Validity::GAZE) {
            return Err(Rejection::TrackerInvalid);
        }
        let [x, y] = sample.screen_xy;
        if x.is_nan() || y.is_nan() {
            return Err(Rejection::NotANumber);
        }
        if x.is_infinite() || y.is_infinite() {
            return Err(Rejection::Infinite);
        }
        let (lo, hi) = (-self.screen_margin, 1.0 + self.screen_margin);
        if !(lo..=hi).contains(&x) || !(lo..=hi).contains(&y) {
            return Err(Rejection::OutOfRange);
        }
        Ok(())
    }
}
