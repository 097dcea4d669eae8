//! Per-stage and end-to-end latency histograms built from [`Trace`] stamps.
//!
//! A stage records its own figures from the stamps it wrote ([`LatencyRecorder::record_stage`]);
//! the last consumer of a frame (the controller) records the whole trace at once
//! ([`LatencyRecorder::record_trace`]), which combines stamps written by every process the frame
//! passed through. Recording never allocates: all histograms are sized at creation.
//!
//! The recorder is read from outside its process through [`LatencySnapshot`], a fixed-size
//! message each service publishes about once a second (`russ latency` prints them).
//!
//! Frame accounting (`docs/ARCHITECTURE.md`, Timing): every captured frame ends in exactly one
//! of three ways, each counted once by the stage where it happens. *Commanded* and *late* are
//! the controller's end-to-end row (its count less its misses, and its misses: a frame whose
//! mask came after the budget still produces a first command, which holds). *Dropped* is
//! counted by the stage that dropped the frame, under a [`DropReason`]. The grabber counts
//! every frame it *captured*; [`FrameAccount`] adds them up across the processes' snapshots,
//! and what is left over is in flight.

use crate::clock::{Stage, Trace};
use hdrhistogram::Histogram;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Default frame-to-command budget (`docs/ARCHITECTURE.md`, timing: the paper's 36.1 ms).
pub const DEFAULT_BUDGET_NS: u64 = 36_000_000;
/// Longest latency a histogram can hold; larger values are clamped (and still counted as misses).
const MAX_TRACKABLE_NS: u64 = 60_000_000_000;

/// Rows a snapshot can carry: two per stage and the end-to-end row.
pub const MAX_LATENCY_ROWS: usize = 2 * Stage::COUNT + 1;

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3).expect("constant histogram bounds are valid")
}

/// One histogram with its count of values over the budget.
struct Series {
    histogram: Histogram<u64>,
    misses: u64,
}

impl Series {
    fn new() -> Self {
        Series {
            histogram: new_histogram(),
            misses: 0,
        }
    }

    fn record(&mut self, value_ns: u64, budget_ns: Option<u64>) {
        self.histogram.saturating_record(value_ns.max(1));
        if budget_ns.is_some_and(|b| value_ns > b) {
            self.misses += 1;
        }
    }

    fn row(&self, name: &str) -> LatencyRow {
        LatencyRow::from_histogram(name, &self.histogram, self.misses)
    }
}

/// Why a stage dropped a frame (the frame, or the mask made from it, reached no command).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// A newer frame or mask came before this one was used: the stage keeps latency low by
    /// taking the newest.
    Superseded,
    /// Sequence numbers the stage never received (a full queue replaced them, or they were
    /// captured before the stage started).
    Unseen,
    /// The frame's header did not match the configured shape.
    Invalid,
    /// The stage's own work or its publish failed.
    Failed,
    /// The mask has no target vessel (or non-finite figures): the controller holds.
    NoTarget,
    /// The mask arrived while the robot's session was not commanding.
    NotCommanding,
}

impl DropReason {
    pub const COUNT: usize = 6;
    pub const ALL: [DropReason; DropReason::COUNT] = [
        DropReason::Superseded,
        DropReason::Unseen,
        DropReason::Invalid,
        DropReason::Failed,
        DropReason::NoTarget,
        DropReason::NotCommanding,
    ];

    pub fn name(self) -> &'static str {
        match self {
            DropReason::Superseded => "superseded",
            DropReason::Unseen => "unseen",
            DropReason::Invalid => "invalid",
            DropReason::Failed => "failed",
            DropReason::NoTarget => "no target",
            DropReason::NotCommanding => "not commanding",
        }
    }
}

/// Counts gaps in the sequence numbers a stage receives: the frames it never saw.
#[derive(Debug, Default, Clone, Copy)]
pub struct SequenceGaps {
    last: Option<u64>,
}

impl SequenceGaps {
    /// The frames missing before `seq`. A sequence number that does not grow is a restarted
    /// source (its counter begins again) and starts a new run, missing nothing.
    pub fn missing_before(&mut self, seq: u64) -> u64 {
        let missing = match self.last {
            None => seq,
            Some(last) if seq > last => seq - last - 1,
            Some(_) => 0,
        };
        self.last = Some(seq);
        missing
    }
}

/// Latency histograms of one process.
pub struct LatencyRecorder {
    budget_ns: u64,
    /// `done - received` of each stage: the stage's own work.
    processing: Vec<Series>,
    /// `done - capture` of each stage: how old the frame is when the stage is done with it.
    since_capture: Vec<Series>,
    /// Capture to the first robot command computed from the frame.
    end_to_end: Series,
    /// Frames this process captured (the grabber).
    captured: u64,
    /// Frames this process dropped, by [`DropReason`].
    dropped: [u64; DropReason::COUNT],
}

impl LatencyRecorder {
    /// `budget_ns` is the frame-to-command budget; values above it count as misses in the
    /// since-capture and end-to-end rows.
    pub fn new(budget_ns: u64) -> Self {
        LatencyRecorder {
            budget_ns,
            processing: (0..Stage::COUNT).map(|_| Series::new()).collect(),
            since_capture: (0..Stage::COUNT).map(|_| Series::new()).collect(),
            end_to_end: Series::new(),
            captured: 0,
            dropped: [0; DropReason::COUNT],
        }
    }

    /// Counts a frame this process captured.
    pub fn count_captured(&mut self) {
        self.captured += 1;
    }

    /// Counts `frames` this process dropped for `reason`.
    pub fn count_dropped(&mut self, reason: DropReason, frames: u64) {
        self.dropped[reason as usize] += frames;
    }

    pub fn budget_ns(&self) -> u64 {
        self.budget_ns
    }

    /// Records what `stage` stamped into `trace`. Stamps that are unset or run backwards (a
    /// corrupt or foreign trace) are ignored rather than recorded as huge values.
    pub fn record_stage(&mut self, stage: Stage, trace: &Trace) {
        let s = trace.stamp(stage);
        if !s.is_set() {
            return;
        }
        let i = stage as usize;
        if s.received_ns != 0 && s.done_ns >= s.received_ns {
            self.processing[i].record(s.done_ns - s.received_ns, None);
        }
        if trace.capture_ns != 0 && s.done_ns >= trace.capture_ns {
            self.since_capture[i].record(s.done_ns - trace.capture_ns, Some(self.budget_ns));
        }
    }

    /// Records every stage stamped in `trace` and the end-to-end latency up to `end_ns` (the
    /// time the first command from this frame was computed). Returns the end-to-end latency,
    /// or `None` if `end_ns` is before the capture.
    pub fn record_trace(&mut self, trace: &Trace, end_ns: u64) -> Option<u64> {
        for stage in Stage::ALL {
            self.record_stage(stage, trace);
        }
        let e2e = end_ns.checked_sub(trace.capture_ns)?;
        self.end_to_end.record(e2e, Some(self.budget_ns));
        Some(e2e)
    }

    /// A fixed-size copy of the current figures, for publishing to other processes.
    pub fn snapshot(&self, process: &str, pid: u32, t_ns: u64) -> LatencySnapshot {
        let mut snap = LatencySnapshot {
            process: fixed_name(process),
            pid,
            t_ns,
            budget_ns: self.budget_ns,
            captured: self.captured,
            dropped: self.dropped,
            ..LatencySnapshot::default()
        };
        let mut rows = Vec::with_capacity(MAX_LATENCY_ROWS);
        for stage in Stage::ALL {
            let i = stage as usize;
            if !self.processing[i].histogram.is_empty() {
                rows.push(self.processing[i].row(stage.name()));
            }
            if !self.since_capture[i].histogram.is_empty() {
                rows.push(self.since_capture[i].row(&format!("capture->{}", stage.name())));
            }
        }
        if !self.end_to_end.histogram.is_empty() {
            rows.push(self.end_to_end.row("end-to-end"));
        }
        snap.n_rows = rows.len() as u32;
        for (slot, row) in snap.rows.iter_mut().zip(rows) {
            *slot = row;
        }
        snap
    }
}

/// Length of the fixed name fields in messages.
pub const NAME_LEN: usize = 32;

/// Writes `name` into a fixed, zero-padded byte array (truncated at a char boundary).
pub fn fixed_name(name: &str) -> [u8; NAME_LEN] {
    crate::messages::fixed_text(name).0
}

/// Reads back a name written by [`fixed_name`]; invalid UTF-8 reads as `"?"`.
pub fn name_str(bytes: &[u8; NAME_LEN]) -> &str {
    crate::messages::text_of(bytes).unwrap_or("?")
}

/// One row of a latency table, all times in ns.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::LatencyRow")]
pub struct LatencyRow {
    pub name: [u8; NAME_LEN],
    pub count: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    /// Values over the budget (only counted for since-capture and end-to-end rows).
    pub misses: u64,
}

impl LatencyRow {
    /// The row for a histogram of nanoseconds.
    pub fn from_histogram(name: &str, h: &Histogram<u64>, misses: u64) -> Self {
        LatencyRow {
            name: fixed_name(name),
            count: h.len(),
            p50_ns: h.value_at_quantile(0.50),
            p90_ns: h.value_at_quantile(0.90),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
            misses,
        }
    }
}

/// The latency table of one process, as published on the latency channel.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::LatencySnapshot")]
pub struct LatencySnapshot {
    pub process: [u8; NAME_LEN],
    pub pid: u32,
    pub n_rows: u32,
    pub t_ns: u64,
    pub budget_ns: u64,
    /// Frames this process captured.
    pub captured: u64,
    /// Frames this process dropped, indexed by [`DropReason`].
    pub dropped: [u64; DropReason::COUNT],
    pub rows: [LatencyRow; MAX_LATENCY_ROWS],
}

impl LatencySnapshot {
    pub fn rows(&self) -> &[LatencyRow] {
        &self.rows[..(self.n_rows as usize).min(MAX_LATENCY_ROWS)]
    }

    /// The row named `name`, if the snapshot has it.
    pub fn row(&self, name: &str) -> Option<&LatencyRow> {
        self.rows().iter().find(|r| name_str(&r.name) == name)
    }
}

/// Where the captured frames ended, summed over the newest snapshot of each process.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct FrameAccount {
    pub captured: u64,
    /// First command within the budget (the controller's end-to-end row less its misses).
    pub commanded: u64,
    /// First command after the budget (the end-to-end row's misses).
    pub late: u64,
    /// `(process, reason, frames)` for every non-zero drop count.
    pub dropped: Vec<(String, DropReason, u64)>,
}

impl FrameAccount {
    /// Adds up `snapshots` (one per process; the end-to-end row is the controller's).
    pub fn of(snapshots: &[LatencySnapshot]) -> FrameAccount {
        let mut account = FrameAccount::default();
        for snap in snapshots {
            account.captured += snap.captured;
            if let Some(e2e) = snap.row("end-to-end") {
                account.commanded += e2e.count - e2e.misses.min(e2e.count);
                account.late += e2e.misses.min(e2e.count);
            }
            for reason in DropReason::ALL {
                let frames = snap.dropped[reason as usize];
                if frames > 0 {
                    account
                        .dropped
                        .push((name_str(&snap.process).to_string(), reason, frames));
                }
            }
        }
        account
    }

    pub fn dropped_total(&self) -> u64 {
        self.dropped.iter().map(|d| d.2).sum()
    }

    /// Captured frames not (yet) in any of the three counts: in flight between stages, or
    /// counted by a process whose snapshot is not among those added up.
    pub fn in_flight(&self) -> i64 {
        self.captured as i64 - (self.commanded + self.late + self.dropped_total()) as i64
    }

    /// One line: `captured N = commanded A + late B + dropped C (stage reason n, ...) + in
    /// flight D`.
    pub fn line(&self) -> String {
        let reasons: Vec<String> = self
            .dropped
            .iter()
            .map(|(process, reason, n)| format!("{process} {} {n}", reason.name()))
            .collect();
        format!(
            "frames: captured {} = commanded {} + late {} + dropped {}{} + in flight {}",
            self.captured,
            self.commanded,
            self.late,
            self.dropped_total(),
            if reasons.is_empty() {
                String::new()
            } else {
                format!(" ({})", reasons.join(", "))
            },
            self.in_flight()
        )
    }
}

/// Formats snapshots as the table `russ latency` prints (milliseconds), with the frame account
/// when the grabber's snapshot is among them.
pub fn format_table(snapshots: &[LatencySnapshot]) -> String {
    use std::fmt::Write;
    let ms = |ns: u64| ns as f64 / 1e6;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<12} {:<22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}",
        "process", "series", "count", "p50 ms", "p90 ms", "p99 ms", "p99.9 ms", "max ms", "misses"
    );
    for snap in snapshots {
        for row in snap.rows() {
            let _ = writeln!(
                out,
                "{:<12} {:<22} {:>8} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>7}",
                name_str(&snap.process),
                name_str(&row.name),
                row.count,
                ms(row.p50_ns),
                ms(row.p90_ns),
                ms(row.p99_ns),
                ms(row.p999_ns),
                ms(row.max_ns),
                row.misses
            );
        }
    }
    // The account needs the grabber's count; one process's own table has no such line.
    if snapshots.iter().any(|s| s.captured > 0) {
        let _ = writeln!(out, "{}", FrameAccount::of(snapshots).line());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace_with(delays_ms: &[(Stage, u64, u64)]) -> Trace {
        let mut t = Trace::new(1, 1_000_000_000);
        for &(stage, recv_ms, done_ms) in delays_ms {
            t.set_received(stage, t.capture_ns + recv_ms * 1_000_000);
            t.set_done(stage, t.capture_ns + done_ms * 1_000_000);
        }
        t
    }

    fn row<'a>(snap: &'a LatencySnapshot, name: &str) -> &'a LatencyRow {
        snap.rows()
            .iter()
            .find(|r| name_str(&r.name) == name)
            .unwrap_or_else(|| panic!("no row {name}"))
    }

    #[test]
    fn stage_and_end_to_end_figures_follow_the_stamps() {
        let mut rec = LatencyRecorder::new(DEFAULT_BUDGET_NS);
        let t = trace_with(&[
            (Stage::Grabber, 0, 2),
            (Stage::Segmenter, 5, 15),
            (Stage::Controller, 16, 17),
        ]);
        assert_eq!(
            rec.record_trace(&t, t.capture_ns + 40_000_000),
            Some(40_000_000)
        );
        let snap = rec.snapshot("test", 1, 0);
        let within =
            |v: u64, ms: u64| (v as f64 - ms as f64 * 1e6).abs() < ms as f64 * 1e6 * 1e-3 + 1.0;
        assert!(within(row(&snap, "segmenter").p50_ns, 10));
        assert!(within(row(&snap, "capture->segmenter").max_ns, 15));
        assert!(within(row(&snap, "end-to-end").p50_ns, 40));
        assert_eq!(
            row(&snap, "end-to-end").misses,
            1,
            "40 ms is over the 36 ms budget"
        );
        assert_eq!(row(&snap, "capture->segmenter").misses, 0);
        assert!(
            snap.rows()
                .iter()
                .all(|r| !name_str(&r.name).contains("estimator"))
        );
    }

    #[test]
    fn backwards_stamps_are_ignored() {
        let mut rec = LatencyRecorder::new(DEFAULT_BUDGET_NS);
        let mut t = Trace::new(1, 1000);
        t.set_received(Stage::Estimator, 500);
        t.set_done(Stage::Estimator, 400);
        rec.record_stage(Stage::Estimator, &t);
        assert_eq!(rec.snapshot("x", 0, 0).n_rows, 0);
        assert_eq!(rec.record_trace(&t, 10), None);
    }

    #[test]
    fn every_frame_is_commanded_late_or_dropped_in_the_account() {
        let mut grabber = LatencyRecorder::new(DEFAULT_BUDGET_NS);
        for _ in 0..10 {
            grabber.count_captured();
        }
        let mut segmenter = LatencyRecorder::new(DEFAULT_BUDGET_NS);
        segmenter.count_dropped(DropReason::Superseded, 2);
        let mut controller = LatencyRecorder::new(DEFAULT_BUDGET_NS);
        controller.count_dropped(DropReason::NoTarget, 1);
        for e2e_ms in [10, 20, 30, 40, 50, 12] {
            let t = trace_with(&[(Stage::Segmenter, 1, 5)]);
            controller.record_trace(&t, t.capture_ns + e2e_ms * 1_000_000);
        }
        let account = FrameAccount::of(&[
            grabber.snapshot("grabber", 1, 0),
            segmenter.snapshot("segmenter", 2, 0),
            controller.snapshot("controller", 3, 0),
        ]);
        assert_eq!(
            (account.captured, account.commanded, account.late),
            (10, 4, 2)
        );
        assert_eq!(account.dropped_total(), 3);
        assert_eq!(account.in_flight(), 1);
        assert_eq!(
            account.line(),
            "frames: captured 10 = commanded 4 + late 2 + dropped 3 (segmenter superseded 2, \
             controller no target 1) + in flight 1"
        );
    }

    #[test]
    fn sequence_gaps_count_missing_frames_and_restart_with_the_source() {
        let mut gaps = SequenceGaps::default();
        assert_eq!(
            gaps.missing_before(3),
            3,
            "0, 1 and 2 came before this stage"
        );
        assert_eq!(gaps.missing_before(4), 0);
        assert_eq!(gaps.missing_before(7), 2);
        assert_eq!(gaps.missing_before(7), 0, "a repeat misses nothing");
        assert_eq!(gaps.missing_before(0), 0, "a restarted source begins again");
        assert_eq!(gaps.missing_before(2), 1);
    }

    #[test]
    fn names_round_trip_and_truncate() {
        assert_eq!(name_str(&fixed_name("segmenter")), "segmenter");
        let long = "x".repeat(40);
        assert_eq!(name_str(&fixed_name(&long)).len(), NAME_LEN);
    }
}
