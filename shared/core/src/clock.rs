//! The one clock of the system and the per-message trace of stage stamps.
//!
//! All processes on the host read `CLOCK_MONOTONIC`, so stamps written by different processes
//! are directly comparable (`docs/ARCHITECTURE.md`, timing).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Nanoseconds of `CLOCK_MONOTONIC`, the shared time base of every stamp in the system.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The processing stages a frame passes through, in pipeline order. The discriminant is the
/// index of the stage's stamp in [`Trace::stamps`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Stage {
    Grabber = 0,
    Gaze = 1,
    History = 2,
    Estimator = 3,
    Segmenter = 4,
    Controller = 5,
    /// The operator display: received is when it took the frame, done when the window showing
    /// it was presented. Off the frame-to-command path; nothing waits for it.
    Display = 6,
}

impl Stage {
    pub const COUNT: usize = 7;
    pub const ALL: [Stage; Stage::COUNT] = [
        Stage::Grabber,
        Stage::Gaze,
        Stage::History,
        Stage::Estimator,
        Stage::Segmenter,
        Stage::Controller,
        Stage::Display,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Grabber => "grabber",
            Stage::Gaze => "gaze",
            Stage::History => "history",
            Stage::Estimator => "estimator",
            Stage::Segmenter => "segmenter",
            Stage::Controller => "controller",
            Stage::Display => "display",
        }
    }
}

/// When one stage received a message and when it finished its output (0 = stage not passed).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::StageStamp")]
pub struct StageStamp {
    pub received_ns: u64,
    pub done_ns: u64,
}

impl StageStamp {
    pub fn is_set(&self) -> bool {
        self.done_ns != 0
    }
}

/// Carried in the header of every per-frame message: which frame it descends from, when that
/// frame was captured, and what each stage did with it.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::Trace")]
pub struct Trace {
    /// Sequence number of the ultrasound frame this message descends from.
    pub seq: u64,
    /// Capture time of that frame, `CLOCK_MONOTONIC` ns.
    pub capture_ns: u64,
    /// One stamp per [`Stage`], indexed by its discriminant.
    pub stamps: [StageStamp; Stage::COUNT],
}

impl Trace {
    pub fn new(seq: u64, capture_ns: u64) -> Self {
        Trace {
            seq,
            capture_ns,
            stamps: [StageStamp::default(); Stage::COUNT],
        }
    }

    pub fn stamp(&self, stage: Stage) -> StageStamp {
        self.stamps[stage as usize]
    }

    pub fn set_received(&mut self, stage: Stage, t_ns: u64) {
        self.stamps[stage as usize].received_ns = t_ns;
    }

    pub fn set_done(&mut self, stage: Stage, t_ns: u64) {
        self.stamps[stage as usize].done_ns = t_ns;
    }

    /// Folds the stamps of another trace of the same frame into this one, where a stage joins
    /// two inputs (the segmenter joins the frame and its attention). Stamps already set win.
    pub fn merge(&mut self, other: &Trace) {
        for (mine, theirs) in self.stamps.iter_mut().zip(other.stamps.iter()) {
            if !mine.is_set() {
                *mine = *theirs;
            }
        }
    }

    /// Age of the frame at `now_ns` (0 if the clock reads earlier than the capture).
    pub fn age_ns(&self, now_ns: u64) -> u64 {
        now_ns.saturating_sub(self.capture_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_does_not_go_backwards() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a && a > 0);
    }

    #[test]
    fn merge_keeps_own_stamps_and_adds_missing_ones() {
        let mut frame = Trace::new(7, 100);
        frame.set_received(Stage::Grabber, 100);
        frame.set_done(Stage::Grabber, 110);
        let mut attention = Trace::new(7, 100);
        attention.set_done(Stage::Grabber, 999);
        attention.set_received(Stage::Estimator, 200);
        attention.set_done(Stage::Estimator, 250);
        frame.merge(&attention);
        assert_eq!(frame.stamp(Stage::Grabber).done_ns, 110);
        assert_eq!(
            frame.stamp(Stage::Estimator),
            StageStamp {
                received_ns: 200,
                done_ns: 250
            }
        );
    }
}
