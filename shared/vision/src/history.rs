//! The ring history of the last `T` frames (gaze heatmaps or masks) whose window is one
//! contiguous slice in time order, so the estimator reads `T x h x w` without another copy.
//!
//! Storage is a buffer of `2 T` frame slots. Frame slot `s` (0..T) is written twice, at `s` and at
//! `s + T`, so for any write position the last `T` frames are slots `head .. head + T` of the
//! double buffer, oldest first. A push costs two frame copies; reading costs nothing.
//!
//! Before `T` frames have been pushed the window is **zero-padded at the old end**: the oldest
//! slots hold all-zero frames, which the estimator reads as "no gaze / no mask" at those times.
//!
//! Sequence numbers are the frame sequence of the grabber. The time axis of the window must stay
//! true, so:
//! - a duplicate (`seq == last`) or older (`seq < last`) frame is rejected and counted;
//! - a gap (`seq > last + 1`) inserts one all-zero frame per missing sequence number before the
//!   new frame, counted in `gap_frames_inserted`; a gap of `T` or more frames clears the whole
//!   window instead (the same result, without writing `T` zero frames repeatedly), counted in
//!   `resets`.

use crate::error::{VisionError, check_params, check_size};
use russ_core::validate::{Problems, Validate, key};

/// Largest history length accepted, frames.
const MAX_FRAMES: usize = 1024;

/// History length (config section `history`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistoryParams {
    /// Number of frames `T` in a window. Default 64 (the paper: about 2.13 s at 30 fps).
    pub frames: usize,
}

impl Default for HistoryParams {
    fn default() -> Self {
        Self { frames: 64 }
    }
}

impl Validate for HistoryParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(key(at, "frames"), self.frames, 1, MAX_FRAMES);
    }
}

/// Why a frame was not taken into the history.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HistoryError {
    /// The frame does not have `height * width` values.
    #[error("history frame has {got} values, expected {expected}")]
    WrongFrameLength { expected: usize, got: usize },
    /// The sequence number was already pushed.
    #[error("duplicate frame sequence number {seq}")]
    Duplicate { seq: u64 },
    /// The sequence number is older than the newest frame.
    #[error("out-of-order frame sequence number {seq} (newest is {newest})")]
    OutOfOrder { seq: u64, newest: u64 },
}

/// What a successful push did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pushed {
    /// All-zero frames inserted for missing sequence numbers before this frame
    /// (`T` when the gap cleared the whole window).
    pub gap_frames: u64,
}

/// Counts of everything the ring has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HistoryCounters {
    /// Frames stored (not counting inserted zero frames).
    pub accepted: u64,
    /// Frames rejected because their sequence number was already stored.
    pub duplicates: u64,
    /// Frames rejected because their sequence number was older than the newest.
    pub out_of_order: u64,
    /// Frames rejected because of their length.
    pub wrong_length: u64,
    /// Zero frames inserted for gaps shorter than `T`.
    pub gap_frames_inserted: u64,
    /// Gaps of `T` or more frames, each of which cleared the window.
    pub resets: u64,
}

/// The fixed-capacity ring; see the module doc.
#[derive(Debug, Clone)]
pub struct HistoryRing {
    frames: usize,
    frame_len: usize,
    /// `2 * frames * frame_len` values.
    buffer: Vec<f32>,
    /// Slot (0..frames) the next frame goes to; also the oldest frame of the window.
    head: usize,
    /// Frames (including inserted zero frames) in the window, at most `frames`.
    filled: usize,
    newest_seq: Option<u64>,
    counters: HistoryCounters,
}

impl HistoryRing {
    /// An all-zero history of `params.frames` frames of `height x width`.
    pub fn new(params: &HistoryParams, height: usize, width: usize) -> Result<Self, VisionError> {
        check_params(params, "history")?;
        check_size("history frame", height, width)?;
        let frame_len = height * width;
        Ok(Self {
            frames: params.frames,
            frame_len,
            buffer: vec![0.0; 2 * params.frames * frame_len],
            head: 0,
            filled: 0,
            newest_seq: None,
            counters: HistoryCounters::default(),
        })
    }

    /// Stores `frame` as sequence number `seq` (see the module doc for gaps and rejections).
    pub fn push(&mut self, seq: u64, frame: &[f32]) -> Result<Pushed, HistoryError> {
        if frame.len() != self.frame_len {
            self.counters.wrong_length += 1;
            return Err(HistoryError::WrongFrameLength {
                expected: self.frame_len,
                got: frame.len(),
            });
        }
        let gap_frames = self.advance_to(seq)?;
        self.write_slot(Some(frame));
        self.counters.accepted += 1;
        Ok(Pushed { gap_frames })
    }

    /// Stores an all-zero frame as `seq`: what a missing input (no mask yet, no gaze) means.
    pub fn push_zero(&mut self, seq: u64) -> Result<Pushed, HistoryError> {
        let gap_frames = self.advance_to(seq)?;
        self.write_slot(None);
        self.counters.accepted += 1;
        Ok(Pushed { gap_frames })
    }

    /// Checks `seq` against the newest and fills a gap before it; returns the zero frames added.
    fn advance_to(&mut self, seq: u64) -> Result<u64, HistoryError> {
        let Some(newest) = self.newest_seq else {
            self.newest_seq = Some(seq);
            return Ok(0);
        };
        if seq == newest {
            self.counters.duplicates += 1;
            return Err(HistoryError::Duplicate { seq });
        }
        if seq < newest {
            self.counters.out_of_order += 1;
            return Err(HistoryError::OutOfOrder { seq, newest });
        }
        self.newest_seq = Some(seq);
        let missing = seq - newest - 1;
        if missing >= self.frames as u64 {
            self.buffer.fill(0.0);
            self.filled = self.frames;
            self.counters.resets += 1;
            return Ok(self.frames as u64);
        }
        for _ in 0..missing {
            self.write_slot(None);
        }
        self.counters.gap_frames_inserted += missing;
        Ok(missing)
    }

    /// Writes `frame` (or zeros) at the head slot and its mirror, then advances the head.
    fn write_slot(&mut self, frame: Option<&[f32]>) {
        let len = self.frame_len;
        for slot in [self.head, self.head + self.frames] {
            let dst = &mut self.buffer[slot * len..][..len];
            match frame {
                Some(src) => dst.copy_from_slice(src),
                None => dst.fill(0.0),
            }
        }
        self.head = (self.head + 1) % self.frames;
        self.filled = (self.filled + 1).min(self.frames);
    }

    /// Empties the window (all zero, fill level 0, no newest sequence number) and keeps the
    /// counters: for a source whose sequence numbers started again (a restarted grabber), whose
    /// frames can no longer be placed on the old time axis.
    pub fn clear(&mut self) {
        self.buffer.fill(0.0);
        self.head = 0;
        self.filled = 0;
        self.newest_seq = None;
    }

    /// The last `T` frames, oldest first, `T * height * width` values, zero-padded at the old
    /// end until `T` frames have been pushed.
    pub fn window(&self) -> &[f32] {
        &self.buffer[self.head * self.frame_len..][..self.frames * self.frame_len]
    }

    /// The newest frame (all zero before the first push).
    pub fn newest(&self) -> &[f32] {
        let slot = self.head + self.frames - 1;
        &self.buffer[slot * self.frame_len..][..self.frame_len]
    }

    /// Sequence number of the newest frame, `None` before the first push.
    pub fn newest_seq(&self) -> Option<u64> {
        self.newest_seq
    }

    /// Frames in the window that were pushed or inserted (the rest is initial zero padding).
    pub fn fill_level(&self) -> usize {
        self.filled
    }

    /// History length `T`, frames.
    pub fn capacity(&self) -> usize {
        self.frames
    }

    /// Values per frame (`height * width`).
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    /// What the ring has accepted and rejected so far.
    pub fn counters(&self) -> HistoryCounters {
        self.counters
    }
}
