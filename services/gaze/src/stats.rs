//! What the gaze service counts, as one line of `key=value` pairs, and warnings that cannot
//! flood the log.

use russ_gaze::{BinningCounters, GazeIngestCounters};
use std::fmt;

/// Everything the service has counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GazeStats {
    pub ingest: GazeIngestCounters,
    pub binning: BinningCounters,
    /// Heatmaps published.
    pub heatmaps: u64,
    /// Heatmaps with at least one gaze point.
    pub heatmaps_with_gaze: u64,
    /// UDP socket errors.
    pub socket_errors: u64,
    /// Datagrams the kernel dropped for a full receive buffer (`SO_RXQ_OVFL`).
    pub kernel_drops: u64,
    /// Replay lines that could not be parsed.
    pub replay_bad_lines: u64,
    /// Frames (sim) whose simulator truth had not arrived; the newest older truth was used.
    pub truth_late: u64,
    /// Samples, heatmaps or windows that could not be received or sent.
    pub channel_errors: u64,
    /// Gaze silences that began (no usable sample for `gaze.silence_ms`).
    pub silences: u64,
    /// Samples played from a recording (source `recording`).
    pub recorded_samples: u64,
    /// Frames not in the recording being played (their own capture time closed their gaze).
    pub unrecorded_frames: u64,
    /// Operator display layouts taken into the screen mapping.
    pub display_layouts: u64,
    /// Display layouts refused (unusable, or drawn for another frame size); the mapping before
    /// stays.
    pub display_layouts_refused: u64,
}

impl fmt::Display for GazeStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let i = &self.ingest;
        let b = &self.binning;
        let fields: [(&str, u64); 38] = [
            ("heatmaps", self.heatmaps),
            ("heatmaps_with_gaze", self.heatmaps_with_gaze),
            ("datagrams_accepted", i.datagrams_accepted),
            ("datagrams_bad_length", i.datagrams_bad_length),
            ("datagrams_bad_magic", i.datagrams_bad_magic),
            ("datagrams_bad_version", i.datagrams_bad_version),
            ("datagrams_bad_flags", i.datagrams_bad_flags),
            ("datagrams_lost", i.datagrams_lost),
            ("datagrams_out_of_sequence", i.datagrams_out_of_sequence),
            ("samples_accepted", i.samples_accepted),
            ("samples_undefined_flags", i.samples_undefined_flags),
            ("samples_negative_time", i.samples_negative_time),
            ("samples_non_monotonic", i.samples_non_monotonic),
            ("samples_clock_outlier", i.samples_clock_outlier),
            ("clock_realignments", i.clock_realignments),
            ("samples_tracker_invalid", i.samples_tracker_invalid),
            ("samples_nan", i.samples_nan),
            ("samples_infinite", i.samples_infinite),
            ("samples_out_of_range", i.samples_out_of_range),
            ("samples_off_image", i.samples_off_image),
            ("samples_stale", i.samples_stale),
            ("points_binned", b.binned),
            ("points_late", b.late),
            ("points_expired", b.expired),
            ("points_overflowed", b.overflowed),
            ("frames_out_of_order", b.frames_out_of_order),
            ("socket_errors", self.socket_errors),
            ("kernel_drops", self.kernel_drops),
            ("replay_bad_lines", self.replay_bad_lines),
            ("truth_late", self.truth_late),
            ("channel_errors", self.channel_errors),
            ("silences", self.silences),
            ("recorded_samples", self.recorded_samples),
            ("unrecorded_frames", self.unrecorded_frames),
            ("display_layouts", self.display_layouts),
            ("display_layouts_refused", self.display_layouts_refused),
            ("samples_seen", i.samples_seen()),
            ("datagrams_refused", datagrams_refused(i)),
        ];
        f.write_str("gaze counters:")?;
        for (name, value) in fields {
            write!(f, " {name}={value}")?;
        }
        Ok(())
    }
}

fn datagrams_refused(i: &GazeIngestCounters) -> u64 {
    i.datagrams_bad_length + i.datagrams_bad_magic + i.datagrams_bad_version + i.datagrams_bad_flags
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counters_line_names_every_counter() {
        let stats = GazeStats {
            heatmaps: 3,
            ingest: GazeIngestCounters {
                samples_nan: 2,
                datagrams_bad_magic: 1,
                ..Default::default()
            },
            ..Default::default()
        };
        let line = stats.to_string();
        assert!(line.starts_with("gaze counters: heatmaps=3 "), "{line}");
        assert!(line.contains(" samples_nan=2 "), "{line}");
        assert!(line.contains(" samples_seen=2 "), "{line}");
        assert!(line.ends_with(" datagrams_refused=1"), "{line}");
    }
}
