//! The history service's logic: the estimator's input windows, assembled from gaze heatmaps and
//! the segmenter's fed-back masks (`docs/ARCHITECTURE.md`, channels).
//!
//! For each gaze heatmap `t` the [`WindowAssembler`] pushes the heatmap into the gaze ring and the
//! newest mask that exists at that moment into the mask ring, both under the sequence number `t`:
//! the mask of a frame is computed from that frame's window, so the newest usable one is older
//! than `t` (normally `t - 1`). The loop never waits for a mask: none, or only one older than
//! `max_mask_lag_frames`, is an all-zero frame ("no mask"), counted in `missing_masks`.
//!
//! Both rings always see the same sequence numbers, so their windows share one time axis: a gap
//! in the gaze sequence inserts zero frames in both (the ring's rule), a duplicate or reordered
//! heatmap is refused by both. A sequence that starts again far below the newest (a restarted
//! grabber) clears both rings and starts a new axis.
//!
//! The rings live here, not in the estimator, so a restarted estimator gets a full window with
//! its first sample; a restarted history service starts from empty, and the window header says
//! how much of the window is real (`filled`).

use crate::drift::GazeDriftCorrector;
use russ_vision::{HistoryCounters, HistoryError, HistoryParams, HistoryRing, VisionError};
use std::fmt;

/// Masks remembered, newest by arrival: enough to find the newest mask older than a heatmap
/// when the segmenter is a frame or two ahead of the history's queue.
const MASK_SLOTS: usize = 4;

/// Why a heatmap or mask was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssembleError {
    /// Bad sizes at construction.
    #[error("history sizes: {0}")]
    Sizes(#[from] VisionError),
    /// The gaze ring refused the heatmap (length, duplicate, out of order).
    #[error("gaze heatmap refused: {0}")]
    Heatmap(HistoryError),
    /// A mask does not have `segmenter_size^2` pixels.
    #[error("mask of sequence {seq} has {got} pixels, expected {expected}")]
    MaskLength {
        seq: u64,
        expected: usize,
        got: usize,
    },
    /// The output buffer does not hold `2 * T * side^2` values.
    #[error("window buffer has {got} values, expected {expected}")]
    WindowLength { expected: usize, got: usize },
}

/// Sizes of the assembler, from `[sizes]` and `[history]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowSizes {
    /// Frames per window, `T` (`sizes.history_frames`).
    pub frames: usize,
    /// Side of the heatmaps and window frames, px (`sizes.history_size`).
    pub side_px: usize,
    /// Side of the segmenter's masks, px (`sizes.segmenter_size`).
    pub mask_side_px: usize,
    /// Oldest mask that still counts, frames before the heatmap (`history.max_mask_lag_frames`).
    pub max_mask_lag_frames: u64,
}

/// What the assembler did, beyond the two rings' own counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssemblerCounters {
    /// Windows assembled.
    pub windows: u64,
    /// Masks received and stored.
    pub masks: u64,
    /// Masks refused for their size.
    pub masks_bad_length: u64,
    /// Windows whose newest mask frame is zero because no recent enough mask existed.
    pub missing_masks: u64,
    /// Times the gaze sequence started again far below the newest, clearing both rings.
    pub sequence_restarts: u64,
}

/// What one window holds, for its header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowInfo {
    /// Frames of real history in the window (the rest, at the old end, are zero).
    pub filled: usize,
    /// Sequence number of the mask used for the newest frame, `None` for a missing mask.
    pub mask_seq: Option<u64>,
    /// Zero frames inserted before this heatmap for missing sequence numbers.
    pub gap_frames: u64,
}

/// A mask resized to the window's frame size.
#[derive(Debug, Clone)]
struct MaskSlot {
    seq: Option<u64>,
    frame: Vec<f32>,
}

/// The two rings and the recent masks; see the module doc. Allocates only in `new`.
#[derive(Debug, Clone)]
pub struct WindowAssembler {
    sizes: WindowSizes,
    gaze: HistoryRing,
    masks: HistoryRing,
    recent_masks: [MaskSlot; MASK_SLOTS],
    /// Slot the next mask goes to (the oldest by arrival).
    next_mask_slot: usize,
    /// A mask as 0/1 f32 at the segmenter's size, before resizing.
    mask_f32: Vec<f32>,
    counters: AssemblerCounters,
}

impl WindowAssembler {
    pub fn new(sizes: WindowSizes) -> Result<Self, AssembleError> {
        let params = HistoryParams {
            frames: sizes.frames,
        };
        let side = sizes.side_px;
        let gaze = HistoryRing::new(&params, side, side)?;
        let masks = HistoryRing::new(&params, side, side)?;
        if sizes.mask_side_px == 0 {
            return Err(VisionError::EmptyImage {
                what: "mask",
                height: 0,
                width: 0,
            }
            .into());
        }
        let slot = MaskSlot {
            seq: None,
            frame: vec![0.0; side * side],
        };
        Ok(Self {
            sizes,
            gaze,
            masks,
            recent_masks: std::array::from_fn(|_| slot.clone()),
            next_mask_slot: 0,
            mask_f32: vec![0.0; sizes.mask_side_px * sizes.mask_side_px],
            counters: AssemblerCounters::default(),
        })
    }

    /// Values of one window: gaze window then mask window, `2 * T * side^2`.
    pub fn window_len(&self) -> usize {
        2 * self.sizes.frames * self.sizes.side_px * self.sizes.side_px
    }

    /// Remembers the segmenter's mask of frame `seq` (u8, non-zero = vessel), resized to the
    /// window's frame size as 0/1 values interpolated bilinearly.
    pub fn add_mask(&mut self, seq: u64, mask: &[u8]) -> Result<(), AssembleError> {
        if mask.len() != self.mask_f32.len() {
            self.counters.masks_bad_length += 1;
            return Err(AssembleError::MaskLength {
                seq,
                expected: self.mask_f32.len(),
                got: mask.len(),
            });
        }
        for (dst, &src) in self.mask_f32.iter_mut().zip(mask) {
            *dst = if src != 0 { 1.0 } else { 0.0 };
        }
        let slot = &mut self.recent_masks[self.next_mask_slot];
        let (m, s) = (self.sizes.mask_side_px, self.sizes.side_px);
        russ_vision::resize_bilinear(&self.mask_f32, [m, m], &mut slot.frame, [s, s])?;
        slot.seq = Some(seq);
        self.next_mask_slot = (self.next_mask_slot + 1) % MASK_SLOTS;
        self.counters.masks += 1;
        Ok(())
    }

    /// Takes the gaze heatmap of frame `seq` and the newest usable mask into the rings.
    pub fn add_heatmap(&mut self, seq: u64, heatmap: &[f32]) -> Result<WindowInfo, AssembleError> {
        let restarted = self
            .gaze
            .newest_seq()
            .is_some_and(|newest| seq.saturating_add(self.sizes.frames as u64) < newest);
        if restarted && heatmap.len() == self.gaze.frame_len() {
            self.gaze.clear();
            self.masks.clear();
            self.counters.sequence_restarts += 1;
        }
        let pushed = self
            .gaze
            .push(seq, heatmap)
            .map_err(AssembleError::Heatmap)?;
        let mask = self.usable_mask(seq);
        // The mask ring sees exactly the gaze ring's sequence numbers, so it accepts them too.
        let mask_seq = match mask {
            Some(slot) => {
                let slot = &self.recent_masks[slot];
                self.masks.push(seq, &slot.frame)
            }
            None => self.masks.push_zero(seq),
        }
        .map(|_| mask.and_then(|slot| self.recent_masks[slot].seq))
        .map_err(AssembleError::Heatmap)?;
        if mask_seq.is_none() {
            self.counters.missing_masks += 1;
        }
        self.counters.windows += 1;
        Ok(WindowInfo {
            filled: self.gaze.fill_level(),
            mask_seq,
            gap_frames: pushed.gap_frames,
        })
    }

    /// Whether the mask of frame `seq`, or of a later one, has been stored: the window of heatmap
    /// `seq + 1` then has its defined mask (a mask never arrives for a frame the segmenter
    /// skipped, but a later one tells that it will not).
    pub fn has_mask_since(&self, seq: u64) -> bool {
        self.recent_masks
            .iter()
            .any(|slot| slot.seq.is_some_and(|s| s >= seq))
    }

    /// The slot of the newest mask older than frame `seq` and at most the lag limit older.
    fn usable_mask(&self, seq: u64) -> Option<usize> {
        let oldest = seq.saturating_sub(self.sizes.max_mask_lag_frames);
        self.recent_masks
            .iter()
            .enumerate()
            .filter_map(|(i, slot)| slot.seq.map(|s| (i, s)))
            .filter(|&(_, s)| s < seq && s >= oldest)
            .max_by_key(|&(_, s)| s)
            .map(|(i, _)| i)
    }

    /// Writes the current window into `out`: the gaze window, then the mask window, each `T`
    /// frames oldest first (the payload of `channels::HistoryWindows`).
    pub fn write_window(&self, out: &mut [f32]) -> Result<(), AssembleError> {
        if out.len() != self.window_len() {
            return Err(AssembleError::WindowLength {
                expected: self.window_len(),
                got: out.len(),
            });
        }
        let (gaze_out, mask_out) = out.split_at_mut(self.window_len() / 2);
        gaze_out.copy_from_slice(self.gaze.window());
        mask_out.copy_from_slice(self.masks.window());
        Ok(())
    }

    pub fn counters(&self) -> AssemblerCounters {
        self.counters
    }

    /// Counters of the gaze ring (duplicates, reordering, gaps); the mask ring mirrors them.
    pub fn ring_counters(&self) -> HistoryCounters {
        self.gaze.counters()
    }
}

/// The service's statistics line (printed periodically and at exit).
pub struct Stats<'a> {
    pub assembler: &'a WindowAssembler,
    /// Receive errors of the service's subscribers.
    pub receive_errors: u64,
    /// Heatmaps whose window the service did not publish because a newer one was queued.
    pub windows_superseded: u64,
    /// Heatmaps whose previous frame's mask did not come within `history.mask_wait_ms`.
    pub late_masks: u64,
    /// Windows whose awaited vessel map did not come within
    /// `history.drift_correction.map_wait_ms`.
    pub late_vessel_maps: u64,
    /// The drift correction's state.
    pub drift: &'a GazeDriftCorrector,
}

impl fmt::Display for Stats<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = self.assembler.counters();
        let r = self.assembler.ring_counters();
        let (offset, d) = (self.drift.offset_px(), self.drift.counters());
        write!(
            f,
            "history counters: windows={} windows_superseded={} masks={} missing_masks={} late_masks={} \
             masks_bad_length={} duplicates={} out_of_order={} heatmaps_bad_length={} gap_frames={} resets={} \
             sequence_restarts={} receive_errors={} drift_offset_px={:.2},{:.2} drift_fixations={} \
             vessel_maps={} late_vessel_maps={} drift_votes={}",
            c.windows,
            self.windows_superseded,
            c.masks,
            c.missing_masks,
            self.late_masks,
            c.masks_bad_length,
            r.duplicates,
            r.out_of_order,
            r.wrong_length,
            r.gap_frames_inserted,
            r.resets,
            c.sequence_restarts,
            self.receive_errors,
            offset[0],
            offset[1],
            d.fixations,
            d.vessel_maps,
            self.late_vessel_maps,
            d.votes,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIDE: usize = 4;
    const T: usize = 5;

    fn assembler() -> WindowAssembler {
        WindowAssembler::new(WindowSizes {
            frames: T,
            side_px: SIDE,
            mask_side_px: 2 * SIDE,
            max_mask_lag_frames: 2,
        })
        .unwrap()
    }

    fn heatmap(seq: u64) -> Vec<f32> {
        vec![seq as f32; SIDE * SIDE]
    }

    /// A mask whose left `cols` of 8 columns are set.
    fn mask(cols: usize) -> Vec<u8> {
        (0..64).map(|i| u8::from(i % 8 < cols)).collect()
    }

    fn frame(window: &[f32], half: usize, k: usize) -> &[f32] {
        let frame_len = SIDE * SIDE;
        &window[half * T * frame_len + k * frame_len..][..frame_len]
    }

    #[test]
    fn each_window_pairs_heatmap_t_with_the_newest_older_mask() {
        let mut a = assembler();
        let mut out = vec![f32::NAN; a.window_len()];
        let first = a.add_heatmap(10, &heatmap(10)).unwrap();
        assert_eq!((first.filled, first.mask_seq), (1, None));
        // Mask 10 (all set) arrives, then heatmap 11 uses it.
        a.add_mask(10, &mask(8)).unwrap();
        // A mask of the same frame as the heatmap is not its feedback.
        a.add_mask(11, &mask(0)).unwrap();
        let second = a.add_heatmap(11, &heatmap(11)).unwrap();
        assert_eq!((second.filled, second.mask_seq), (2, Some(10)));
        a.write_window(&mut out).unwrap();
        assert!(frame(&out, 0, T - 1).iter().all(|&v| v == 11.0));
        assert!(frame(&out, 0, T - 2).iter().all(|&v| v == 10.0));
        assert!(frame(&out, 0, 0).iter().all(|&v| v == 0.0));
        assert!(frame(&out, 1, T - 1).iter().all(|&v| v == 1.0));
        assert!(frame(&out, 1, T - 2).iter().all(|&v| v == 0.0));
        assert_eq!(a.counters().missing_masks, 1);
    }

    #[test]
    fn masks_are_resized_as_zero_one_values() {
        let mut a = assembler();
        a.add_mask(0, &mask(4)).unwrap();
        a.add_heatmap(1, &heatmap(1)).unwrap();
        let mut out = vec![0.0; a.window_len()];
        a.write_window(&mut out).unwrap();
        // 8 -> 4 columns: each output column averages two input columns.
        let newest = frame(&out, 1, T - 1);
        assert_eq!(&newest[..SIDE], &[1.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn a_mask_older_than_the_lag_limit_is_missing() {
        let mut a = assembler();
        a.add_mask(0, &mask(8)).unwrap();
        assert_eq!(a.add_heatmap(2, &heatmap(2)).unwrap().mask_seq, Some(0));
        assert_eq!(a.add_heatmap(3, &heatmap(3)).unwrap().mask_seq, None);
        assert_eq!(a.counters().missing_masks, 1);
    }

    #[test]
    fn gaps_duplicates_and_restarts_keep_both_rings_on_one_axis() {
        let mut a = assembler();
        for seq in [100, 101, 103] {
            a.add_mask(seq - 1, &mask(8)).unwrap();
            a.add_heatmap(seq, &heatmap(seq)).unwrap();
        }
        assert!(matches!(
            a.add_heatmap(103, &heatmap(103)),
            Err(AssembleError::Heatmap(HistoryError::Duplicate { seq: 103 }))
        ));
        let mut out = vec![0.0; a.window_len()];
        a.write_window(&mut out).unwrap();
        // Window frames: 99 (padding), 100, 101, 102 (gap), 103.
        let gaze: Vec<f32> = (0..T).map(|k| frame(&out, 0, k)[0]).collect();
        let masks: Vec<f32> = (0..T).map(|k| frame(&out, 1, k)[0]).collect();
        assert_eq!(gaze, [0.0, 100.0, 101.0, 0.0, 103.0]);
        assert_eq!(masks, [0.0, 1.0, 1.0, 0.0, 1.0]);
        assert_eq!(a.ring_counters().gap_frames_inserted, 1);
        // The grabber started again at 0: a new axis, not 100 rejected frames.
        let info = a.add_heatmap(0, &heatmap(0)).unwrap();
        assert_eq!((info.filled, info.mask_seq), (1, None));
        assert_eq!(a.counters().sequence_restarts, 1);
        a.write_window(&mut out).unwrap();
        assert!(out[..(T - 1) * SIDE * SIDE].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn wrong_sizes_are_refused() {
        let mut a = assembler();
        assert!(matches!(
            a.add_mask(1, &[0; 3]),
            Err(AssembleError::MaskLength { got: 3, .. })
        ));
        assert!(matches!(
            a.add_heatmap(1, &[0.0; 3]),
            Err(AssembleError::Heatmap(
                HistoryError::WrongFrameLength { .. }
            ))
        ));
        assert!(matches!(
            a.write_window(&mut [0.0; 3]),
            Err(AssembleError::WindowLength { .. })
        ));
        assert_eq!(a.counters().masks_bad_length, 1);
    }
}
