//! Groups gaze points into ultrasound frame intervals.
//!
//! Frame `t` owns the points whose host time lies in `(capture(t-1), capture(t)]`: what the
//! operator looked at while that frame was the newest one on the screen is the gaze of the
//! previous frame's interval, so the window is closed at this frame's capture. Two bounds keep
//! an interval meaningful after a pause (the grabber restarted, frames were lost, this is the
//! first frame): it never reaches further back than `max_interval_ns` before the capture.
//!
//! Points arrive in tracker order, which after clock alignment is host order up to small
//! corrections of the offset estimate, and a point may arrive after the frame it belongs to was
//! closed (tracker and network delay): such a late point is counted and dropped, because the
//! heatmap of its frame has already been published. The pending store has a fixed capacity
//! (no allocation after [`FrameBinner::new`]); when frames stop coming the oldest points are
//! dropped and counted.

use crate::ingest::GazePoint;
use std::collections::VecDeque;

/// What the binner dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BinningCounters {
    /// Points handed out with a frame.
    pub binned: u64,
    /// Points that arrived after the frame whose interval they fall in was closed.
    pub late: u64,
    /// Points older than the start of the interval of the frame that closed them (a pause
    /// between frames longer than `max_interval_ns`).
    pub expired: u64,
    /// Points dropped because the pending store was full (no frames for a long time).
    pub overflowed: u64,
    /// Frames whose capture time was not after the previous frame's (nothing handed out).
    pub frames_out_of_order: u64,
}

/// The pending points and the end of the last closed interval; see the module doc.
#[derive(Debug, Clone)]
pub struct FrameBinner {
    pending: VecDeque<GazePoint>,
    capacity: usize,
    max_interval_ns: i64,
    last_capture_ns: Option<i64>,
    counters: BinningCounters,
}

impl FrameBinner {
    /// A binner holding at most `capacity` (at least 1) pending points, whose intervals span at
    /// most `max_interval_ns` (at least 1).
    pub fn new(capacity: usize, max_interval_ns: i64) -> Self {
        let capacity = capacity.max(1);
        Self {
            pending: VecDeque::with_capacity(capacity),
            capacity,
            max_interval_ns: max_interval_ns.max(1),
            last_capture_ns: None,
            counters: BinningCounters::default(),
        }
    }

    /// Adds one point (in arrival order).
    pub fn push(&mut self, point: GazePoint) {
        if self.last_capture_ns.is_some_and(|end| point.host_ns <= end) {
            self.counters.late += 1;
            return;
        }
        if self.pending.len() == self.capacity {
            self.pending.pop_front();
            self.counters.overflowed += 1;
        }
        self.pending.push_back(point);
    }

    /// Closes the interval of the frame captured at `capture_ns`: appends its points to `out`
    /// (in arrival order) and returns how many. Points after `capture_ns` stay pending for the
    /// next frame. A capture time not after the previous one hands out nothing.
    pub fn close_frame(&mut self, capture_ns: i64, out: &mut Vec<GazePoint>) -> usize {
        if self.last_capture_ns.is_some_and(|end| capture_ns <= end) {
            self.counters.frames_out_of_order += 1;
            return 0;
        }
        let earliest = capture_ns.saturating_sub(self.max_interval_ns);
        let start_ns = self
            .last_capture_ns
            .map_or(earliest, |end| end.max(earliest));
        self.last_capture_ns = Some(capture_ns);
        let before = out.len();
        let mut expired = 0;
        self.pending.retain(|p| {
            if p.host_ns > capture_ns {
                return true;
            }
            if p.host_ns > start_ns {
                out.push(*p);
            } else {
                expired += 1;
            }
            false
        });
        let binned = out.len() - before;
        self.counters.binned += binned as u64;
        self.counters.expired += expired;
        binned
    }

    /// Points waiting for a frame.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// What has been handed out and dropped so far.
    pub fn counters(&self) -> BinningCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(host_ns: i64) -> GazePoint {
        GazePoint {
            host_ns,
            pixel_xy: [host_ns as f32, 0.0],
        }
    }

    #[test]
    fn each_frame_gets_the_points_of_its_half_open_interval() {
        let mut binner = FrameBinner::new(16, 1_000);
        let mut out = Vec::new();
        binner.close_frame(100, &mut out);
        for t in [100, 101, 150, 200, 201] {
            binner.push(point(t));
        }
        // The point at 100 belongs to frame 100, which was already closed: late.
        assert_eq!(binner.counters().late, 1);
        assert_eq!(binner.close_frame(200, &mut out), 3);
        let times: Vec<i64> = out.iter().map(|p| p.host_ns).collect();
        assert_eq!(times, [101, 150, 200]);
        assert_eq!(binner.pending(), 1);
        out.clear();
        assert_eq!(binner.close_frame(300, &mut out), 1);
        assert_eq!(out[0].host_ns, 201);
    }

    #[test]
    fn a_long_pause_does_not_pile_old_gaze_into_one_frame() {
        let mut binner = FrameBinner::new(16, 50);
        let mut out = Vec::new();
        for t in [10, 20, 960, 990] {
            binner.push(point(t));
        }
        assert_eq!(binner.close_frame(1_000, &mut out), 2);
        assert_eq!(binner.counters().expired, 2);
    }

    #[test]
    fn a_full_store_drops_the_oldest_and_out_of_order_frames_get_nothing() {
        let mut binner = FrameBinner::new(2, 1_000);
        let mut out = Vec::new();
        for t in [10, 20, 30] {
            binner.push(point(t));
        }
        assert_eq!(binner.counters().overflowed, 1);
        assert_eq!(binner.close_frame(40, &mut out), 2);
        assert_eq!(out[0].host_ns, 20);
        assert_eq!(binner.close_frame(40, &mut out), 0);
        assert_eq!(binner.counters().frames_out_of_order, 1);
    }
}
