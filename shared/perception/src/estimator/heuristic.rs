//! The non-learned intention estimator: dwell-time voting with hysteresis.
//!
//! The candidates are the vessel instances (connected components) of the newest non-empty mask
//! of the window, plus "elsewhere": gaze that falls on no instance (a vessel the segmenter has
//! not picked out yet). The gaze heatmaps of the newest `dwell_frames` frames are summed; each
//! pixel's gaze mass goes to the instance whose centroid is nearest among those whose bounding
//! box, grown by `capture_margin_px`, contains the pixel, or to "elsewhere". A candidate's dwell
//! is its share of the summed mass.
//!
//! The current target stays until another candidate's dwell exceeds its own by `switch_ratio`
//! (and reaches `min_dwell_fraction`) in `switch_confirm_windows` windows in a row. A glance
//! moves the dwell only while it lasts, so it wins at most a few windows; a deliberate fixation
//! on another vessel keeps winning and takes over. The previous
//! target is found again in the newest mask by its centroid (`track_radius_px`). Without any
//! gaze the target is kept while its vessel is visible.
//!
//! The output is a heatmap in `[0, 1]` at the segmenter's size: for a vessel, its mask blurred
//! by a box of the paper's heatmap kernel (scaled), so it looks like the pseudo heatmaps the
//! segmenter was trained with; for "elsewhere", the window's summed gaze. With no
//! target it is all zero, which asks the segmenter for every vessel.

use crate::config::HeuristicParams;
use russ_vision::heatmap::scaled_kernel_px;
use russ_vision::{ComponentLabeler, Connectivity, VisionError, resize_bilinear};

/// Largest number of vessel instances voted over (the largest ones of the mask); more are
/// segmentation noise, and a bounded count keeps the per-pixel attribution cheap.
const MAX_CANDIDATES: usize = 8;

/// What the heuristic settled on for one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeuristicTarget {
    /// A vessel instance of the mask history, by its centroid in history pixels `[x, y]`.
    Vessel { centroid_px: [f32; 2] },
    /// Gaze that lies on no segmented vessel.
    Gaze,
    /// No target: the output is all zero (segment every vessel).
    None,
}

/// The result of one [`HeuristicEstimator::estimate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeuristicOutcome {
    pub target: HeuristicTarget,
    /// Whether the target changed with this window.
    pub switched: bool,
    /// The target's share of the dwell window's gaze mass, in `[0, 1]`.
    pub dwell_fraction: f32,
}

/// A vessel instance taking part in the vote.
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    label: u32,
    area_px: u32,
    centroid_px: [f32; 2],
    /// Grown bounding box `[x0, y0, x1, y1]`, inclusive, px.
    capture_box: [usize; 4],
    dwell: f32,
}

/// Which candidate a decision refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pick {
    Vessel(usize),
    Gaze,
}

/// Dwell-time voting estimator for windows of `frames x side x side`; every buffer is sized at
/// construction, so [`estimate`](Self::estimate) does not allocate.
#[derive(Debug)]
pub struct HeuristicEstimator {
    frames: usize,
    side: usize,
    out_side: usize,
    params: HeuristicParams,
    kernel_px: usize,
    labeler: ComponentLabeler,
    /// Gaze summed over the dwell frames.
    dwell_map: Vec<f32>,
    /// The heatmap at history resolution, and the blur's intermediate.
    heat: Vec<f32>,
    blur_tmp: Vec<f32>,
    candidates: [Candidate; MAX_CANDIDATES],
    n_candidates: usize,
    target: HeuristicTarget,
    /// The candidate that beat the target in the latest windows, and in how many in a row.
    challenger: Option<(HeuristicTarget, u32)>,
}

impl HeuristicEstimator {
    /// An estimator for windows of `frames` frames of `side x side` px whose output is
    /// `out_side x out_side` px. `params` must be valid (the config checked them).
    pub fn new(
        frames: usize,
        side: usize,
        out_side: usize,
        params: &HeuristicParams,
    ) -> Result<Self, VisionError> {
        if frames == 0 || out_side == 0 {
            return Err(VisionError::EmptyImage {
                what: "heuristic estimator window",
                height: frames,
                width: out_side,
            });
        }
        let n = side * side;
        Ok(HeuristicEstimator {
            frames,
            side,
            out_side,
            params: params.clone(),
            kernel_px: scaled_kernel_px(params.reference_kernel_px as usize, side),
            labeler: ComponentLabeler::new(side, side)?,
            dwell_map: vec![0.0; n],
            heat: vec![0.0; n],
            blur_tmp: vec![0.0; n],
            candidates: [Candidate::default(); MAX_CANDIDATES],
            n_candidates: 0,
            target: HeuristicTarget::None,
            challenger: None,
        })
    }

    /// The window and output sizes this estimator was made for.
    pub fn sizes(&self) -> super::EstimatorSizes {
        super::EstimatorSizes {
            frames: self.frames,
            side: self.side,
            out_side: self.out_side,
        }
    }

    /// Turns one window (`gaze` and `mask` histories, each `frames * side * side`, oldest frame
    /// first) into an attention heatmap in `out` (`out_side * out_side`).
    pub fn estimate(
        &mut self,
        gaze: &[f32],
        mask: &[f32],
        out: &mut [f32],
    ) -> Result<HeuristicOutcome, VisionError> {
        let frame_len = self.side * self.side;
        for (what, buffer) in [
            ("heuristic gaze window", gaze),
            ("heuristic mask window", mask),
        ] {
            if buffer.len() != self.frames * frame_len {
                return Err(VisionError::LengthMismatch {
                    what,
                    expected: self.frames * frame_len,
                    got: buffer.len(),
                });
            }
        }
        let dwell_frames = (self.params.dwell_frames as usize).min(self.frames);
        let recent = self.frames - dwell_frames;
        self.find_candidates(mask, recent)?;
        let total = self.accumulate_dwell(gaze, recent);
        let elsewhere = self.attribute_dwell(total);

        let current = match self.target {
            HeuristicTarget::Vessel { centroid_px } => self.track(centroid_px).map(Pick::Vessel),
            HeuristicTarget::Gaze => Some(Pick::Gaze),
            HeuristicTarget::None => None,
        };
        let dwell_of = |pick: Pick, est: &Self| match pick {
            Pick::Vessel(k) => est.candidates[k].dwell,
            Pick::Gaze => elsewhere,
        };
        let best = (0..self.n_candidates)
            .map(Pick::Vessel)
            .chain((elsewhere > 0.0).then_some(Pick::Gaze))
            .reduce(|a, b| {
                if dwell_of(b, self) > dwell_of(a, self) {
                    b
                } else {
                    a
                }
            });
        let min_dwell = self.params.min_dwell_fraction as f32;
        let chosen = match (current, best) {
            // No gaze at all: keep a visible target (a blink or a pause is not a switch).
            (Some(Pick::Vessel(k)), _) if total <= 0.0 => Some(Pick::Vessel(k)),
            (_, _) if total <= 0.0 => None,
            (Some(cur), Some(best)) => {
                let (d_cur, d_best) = (dwell_of(cur, self), dwell_of(best, self));
                let clearly_more = d_best >= min_dwell
                    && f64::from(d_best) > self.params.switch_ratio * f64::from(d_cur);
                let challenging = best != cur && clearly_more;
                if !challenging {
                    self.challenger = None;
                }
                Some(if challenging && self.challenged_by(best) {
                    best
                } else {
                    cur
                })
            }
            (None, Some(best)) if dwell_of(best, self) >= min_dwell => Some(best),
            _ => None,
        };

        let previous = self.target;
        if chosen != current {
            self.challenger = None;
        }
        self.target = match chosen {
            Some(Pick::Vessel(k)) => HeuristicTarget::Vessel {
                centroid_px: self.candidates[k].centroid_px,
            },
            Some(Pick::Gaze) => HeuristicTarget::Gaze,
            None => HeuristicTarget::None,
        };
        let switched = match (previous, chosen) {
            (HeuristicTarget::Vessel { .. }, Some(Pick::Vessel(k))) => {
                current != Some(Pick::Vessel(k))
            }
            (HeuristicTarget::Vessel { .. }, _) => true,
            (HeuristicTarget::Gaze, chosen) => chosen != Some(Pick::Gaze),
            (HeuristicTarget::None, chosen) => chosen.is_some(),
        };
        self.render(chosen, out)?;
        Ok(HeuristicOutcome {
            target: self.target,
            switched,
            dwell_fraction: chosen.map_or(0.0, |pick| dwell_of(pick, self)),
        })
    }

    /// Labels the newest non-empty mask among frames `recent..` and keeps its largest
    /// components as candidates.
    fn find_candidates(&mut self, mask: &[f32], recent: usize) -> Result<(), VisionError> {
        let frame_len = self.side * self.side;
        self.n_candidates = 0;
        let Some(newest) = mask[recent * frame_len..]
            .chunks_exact(frame_len)
            .rev()
            .find(|frame| frame.iter().any(|&v| v > 0.5))
        else {
            return Ok(());
        };
        let components = self.labeler.label(newest, Connectivity::Eight)?;
        let margin = self.params.capture_margin_px as usize;
        let last = self.side - 1;
        for component in components {
            let candidate = Candidate {
                label: component.label,
                area_px: component.area_px,
                centroid_px: component.centroid_px,
                capture_box: [
                    (component.bbox_px[0] as usize).saturating_sub(margin),
                    (component.bbox_px[1] as usize).saturating_sub(margin),
                    (component.bbox_px[2] as usize + margin).min(last),
                    (component.bbox_px[3] as usize + margin).min(last),
                ],
                dwell: 0.0,
            };
            if self.n_candidates < MAX_CANDIDATES {
                self.candidates[self.n_candidates] = candidate;
                self.n_candidates += 1;
            } else if let Some(smallest) =
                (0..MAX_CANDIDATES).min_by_key(|&k| self.candidates[k].area_px)
                && self.candidates[smallest].area_px < candidate.area_px
            {
                self.candidates[smallest] = candidate;
            }
        }
        Ok(())
    }

    /// Sums the gaze heatmaps of frames `recent..` into `dwell_map`; returns the total mass.
    fn accumulate_dwell(&mut self, gaze: &[f32], recent: usize) -> f32 {
        let frame_len = self.side * self.side;
        self.dwell_map.fill(0.0);
        for frame in gaze[recent * frame_len..].chunks_exact(frame_len) {
            for (acc, &g) in self.dwell_map.iter_mut().zip(frame) {
                // Heatmaps are [0, 1]; a NaN or negative value from a broken producer adds nothing.
                if g > 0.0 {
                    *acc += g.min(1.0);
                }
            }
        }
        self.dwell_map.iter().sum()
    }

    /// Gives each pixel's dwell to the nearest capturing candidate; sets the candidates' dwell
    /// fractions and returns the fraction that went elsewhere.
    fn attribute_dwell(&mut self, total: f32) -> f32 {
        let side = self.side;
        let mut elsewhere = 0.0;
        let candidates = &mut self.candidates[..self.n_candidates];
        for (i, &mass) in self.dwell_map.iter().enumerate() {
            let (x, y) = (i % side, i / side);
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let mut nearest: Option<(usize, f32)> = None;
            for (k, c) in candidates.iter().enumerate() {
                let [x0, y0, x1, y1] = c.capture_box;
                if x < x0 || x > x1 || y < y0 || y > y1 {
                    continue;
                }
                let d = (c.centroid_px[0] - px).powi(2) + (c.centroid_px[1] - py).powi(2);
                if nearest.is_none_or(|(_, best)| d < best) {
                    nearest = Some((k, d));
                }
            }
            match nearest {
                Some((k, _)) => candidates[k].dwell += mass,
                None => elsewhere += mass,
            }
        }
        if total <= 0.0 {
            return 0.0;
        }
        for c in candidates.iter_mut() {
            c.dwell /= total;
        }
        elsewhere / total
    }

    /// The candidate whose centroid is nearest to `centroid_px`, if within the track radius.
    /// Counts one more window in which `best` beat the target (a new challenger starts at
    /// one); whether it has now done so in `switch_confirm_windows` windows in a row.
    fn challenged_by(&mut self, best: Pick) -> bool {
        let radius_sq = (self.params.track_radius_px * self.params.track_radius_px) as f32;
        let now = match best {
            Pick::Vessel(k) => HeuristicTarget::Vessel {
                centroid_px: self.candidates[k].centroid_px,
            },
            Pick::Gaze => HeuristicTarget::Gaze,
        };
        let same = |a: HeuristicTarget, b: HeuristicTarget| match (a, b) {
            (
                HeuristicTarget::Vessel { centroid_px: p },
                HeuristicTarget::Vessel { centroid_px: q },
            ) => (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= radius_sq,
            (a, b) => a == b,
        };
        let windows = match self.challenger {
            Some((before, n)) if same(before, now) => n + 1,
            _ => 1,
        };
        self.challenger = Some((now, windows));
        windows >= self.params.switch_confirm_windows
    }

    fn track(&self, centroid_px: [f32; 2]) -> Option<usize> {
        let radius_sq = (self.params.track_radius_px * self.params.track_radius_px) as f32;
        (0..self.n_candidates)
            .map(|k| {
                let c = self.candidates[k].centroid_px;
                (
                    k,
                    (c[0] - centroid_px[0]).powi(2) + (c[1] - centroid_px[1]).powi(2),
                )
            })
            .filter(|&(_, d)| d <= radius_sq)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k)
    }

    /// Writes the heatmap of `chosen` into `out`.
    fn render(&mut self, chosen: Option<Pick>, out: &mut [f32]) -> Result<(), VisionError> {
        match chosen {
            None => {
                if out.len() != self.out_side * self.out_side {
                    return Err(VisionError::LengthMismatch {
                        what: "heuristic attention output",
                        expected: self.out_side * self.out_side,
                        got: out.len(),
                    });
                }
                out.fill(0.0);
                return Ok(());
            }
            Some(Pick::Vessel(k)) => {
                let label = self.candidates[k].label;
                for (t, &l) in self.blur_tmp.iter_mut().zip(self.labeler.labels()) {
                    *t = if l == label { 1.0 } else { 0.0 };
                }
                box_blur(
                    &mut self.blur_tmp,
                    &mut self.heat,
                    self.side,
                    self.kernel_px,
                );
            }
            // All of the window's gaze, the part on segmented vessels included: with only the
            // part elsewhere, a map drawn while the mask holds one vessel points at the other,
            // whose mask then makes the first one "elsewhere", and target and mask flip every
            // couple of frames after a glance.
            Some(Pick::Gaze) => self.heat.copy_from_slice(&self.dwell_map),
        }
        let peak = self.heat.iter().fold(0.0f32, |m, &v| m.max(v));
        if peak > 0.0 {
            let scale = 1.0 / peak;
            self.heat.iter_mut().for_each(|v| *v *= scale);
        }
        resize_bilinear(
            &self.heat,
            [self.side, self.side],
            out,
            [self.out_side, self.out_side],
        )
    }
}

/// Centred box sum of side `kernel` of the `side x side` image `image` into `out` (zero
/// padding); `image` is overwritten with the horizontal pass. Two running-sum passes, O(n).
fn box_blur(image: &mut [f32], out: &mut [f32], side: usize, kernel: usize) {
    let before = kernel / 2;
    let after = kernel - 1 - before;
    // Horizontal pass: out holds row sums of the window [x - before, x + after].
    for (row_in, row_out) in image.chunks_exact(side).zip(out.chunks_exact_mut(side)) {
        window_sums(row_in, row_out, before, after);
    }
    // Vertical pass, column by column, back into `image`, then copied to `out`.
    for x in 0..side {
        let mut sum = 0.0f32;
        for y in 0..(after + 1).min(side) {
            sum += out[y * side + x];
        }
        for y in 0..side {
            image[y * side + x] = sum;
            if y + after + 1 < side {
                sum += out[(y + after + 1) * side + x];
            }
            if y >= before {
                sum -= out[(y - before) * side + x];
            }
        }
    }
    out.copy_from_slice(image);
}

/// Sliding sums over `[i - before, i + after]` of one row (zero outside it).
fn window_sums(input: &[f32], output: &mut [f32], before: usize, after: usize) {
    let n = input.len();
    let mut sum: f32 = input[..(after + 1).min(n)].iter().sum();
    for i in 0..n {
        output[i] = sum;
        if i + after + 1 < n {
            sum += input[i + after + 1];
        }
        if i >= before {
            sum -= input[i - before];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIDE: usize = 32;
    const FRAMES: usize = 16;

    /// A disc of radius `r` px at `(cx, cy)` into one `SIDE x SIDE` frame.
    fn disc(frame: &mut [f32], cx: f32, cy: f32, r: f32, value: f32) {
        for (i, v) in frame.iter_mut().enumerate() {
            let (x, y) = ((i % SIDE) as f32 + 0.5, (i / SIDE) as f32 + 0.5);
            if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
                *v = value;
            }
        }
    }

    /// Two vessels in every mask frame; gaze on the left one for `left_frames` newest-but-one
    /// frames, then on the right one for the newest `right_frames`.
    fn window(left_frames: usize, right_frames: usize) -> (Vec<f32>, Vec<f32>) {
        let n = SIDE * SIDE;
        let mut mask = vec![0.0; FRAMES * n];
        let mut gaze = vec![0.0; FRAMES * n];
        for t in 0..FRAMES {
            disc(&mut mask[t * n..][..n], 8.0, 16.0, 3.0, 1.0);
            disc(&mut mask[t * n..][..n], 24.0, 16.0, 3.0, 1.0);
        }
        for t in FRAMES - left_frames - right_frames..FRAMES - right_frames {
            disc(&mut gaze[t * n..][..n], 9.0, 15.0, 4.0, 1.0);
        }
        for t in FRAMES - right_frames..FRAMES {
            disc(&mut gaze[t * n..][..n], 23.0, 17.0, 4.0, 1.0);
        }
        (gaze, mask)
    }

    fn params() -> HeuristicParams {
        HeuristicParams {
            dwell_frames: 10,
            switch_confirm_windows: 1,
            ..HeuristicParams::default()
        }
    }

    fn peak_x(out: &[f32], out_side: usize) -> f32 {
        let (i, _) = out
            .iter()
            .enumerate()
            .fold((0, f32::MIN), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
        (i % out_side) as f32 + 0.5
    }

    #[test]
    fn another_vessel_takes_over_only_after_winning_the_confirm_windows_in_a_row() {
        let confirm = HeuristicParams {
            switch_confirm_windows: 3,
            ..params()
        };
        let mut est = HeuristicEstimator::new(FRAMES, SIDE, 64, &confirm).unwrap();
        let mut out = vec![0.0; 64 * 64];
        let on_left = |o: HeuristicOutcome| matches!(o.target, HeuristicTarget::Vessel { centroid_px } if centroid_px[0] < 16.0);
        let (left, mask) = window(10, 0);
        assert!(on_left(est.estimate(&left, &mask, &mut out).unwrap()));
        // The right vessel wins (8 of 10 dwell frames) twice: a glance; then the left again.
        let (right, _) = window(2, 8);
        for _ in 0..2 {
            assert!(on_left(est.estimate(&right, &mask, &mut out).unwrap()));
        }
        assert!(on_left(est.estimate(&left, &mask, &mut out).unwrap()));
        // Two more wins are not three in a row either; the third in a row takes over.
        for _ in 0..2 {
            assert!(on_left(est.estimate(&right, &mask, &mut out).unwrap()));
        }
        let outcome = est.estimate(&right, &mask, &mut out).unwrap();
        assert!(!on_left(outcome) && outcome.switched, "{outcome:?}");
    }

    #[test]
    fn picks_the_fixated_vessel_and_centres_the_heatmap_on_it() {
        let mut est = HeuristicEstimator::new(FRAMES, SIDE, 64, &params()).unwrap();
        let (gaze, mask) = window(10, 0);
        let mut out = vec![0.0; 64 * 64];
        let outcome = est.estimate(&gaze, &mask, &mut out).unwrap();
        let HeuristicTarget::Vessel { centroid_px } = outcome.target else {
            panic!("{outcome:?}");
        };
        assert!((centroid_px[0] - 8.0).abs() < 1.0, "{centroid_px:?}");
        assert!(
            outcome.switched && outcome.dwell_fraction > 0.5,
            "{outcome:?}"
        );
        // Output at 2x: the peak over the left vessel, values in [0, 1].
        assert!((peak_x(&out, 64) - 16.0).abs() < 3.0);
        assert!(out.iter().all(|&v| (0.0..=1.0 + 1e-6).contains(&v)));
        assert!(out.iter().cloned().fold(0.0, f32::max) > 0.99);
    }

    #[test]
    fn a_glance_does_not_switch_but_a_fixation_does() {
        let mut est = HeuristicEstimator::new(FRAMES, SIDE, SIDE, &params()).unwrap();
        let mut out = vec![0.0; SIDE * SIDE];
        let (gaze, mask) = window(10, 0);
        est.estimate(&gaze, &mask, &mut out).unwrap();
        // 3 of 10 dwell frames on the right vessel: a glance.
        let (gaze, mask) = window(7, 3);
        let glance = est.estimate(&gaze, &mask, &mut out).unwrap();
        assert!(!glance.switched, "{glance:?}");
        assert!(
            matches!(glance.target, HeuristicTarget::Vessel { centroid_px } if centroid_px[0] < 16.0)
        );
        // 5 of 10: equal dwell, still no switch (hysteresis).
        let (gaze, mask) = window(5, 5);
        assert!(!est.estimate(&gaze, &mask, &mut out).unwrap().switched);
        // 8 of 10: clearly more dwell on the right vessel.
        let (gaze, mask) = window(2, 8);
        let fixation = est.estimate(&gaze, &mask, &mut out).unwrap();
        assert!(fixation.switched, "{fixation:?}");
        assert!(
            matches!(fixation.target, HeuristicTarget::Vessel { centroid_px } if centroid_px[0] > 16.0)
        );
        assert!(peak_x(&out, SIDE) > 16.0);
    }

    #[test]
    fn gaze_off_every_vessel_becomes_the_target_and_no_input_gives_zero() {
        let n = SIDE * SIDE;
        let mut est = HeuristicEstimator::new(FRAMES, SIDE, SIDE, &params()).unwrap();
        let mut out = vec![1.0; n];
        let (gaze, mask) = (vec![0.0; FRAMES * n], vec![0.0; FRAMES * n]);
        let outcome = est.estimate(&gaze, &mask, &mut out).unwrap();
        assert_eq!(outcome.target, HeuristicTarget::None);
        assert!(out.iter().all(|&v| v == 0.0));
        // Gaze on an empty mask (nothing segmented yet): the gaze itself guides.
        let mut gaze = gaze;
        for t in FRAMES - 10..FRAMES {
            disc(&mut gaze[t * n..][..n], 20.0, 10.0, 3.0, 0.8);
        }
        let outcome = est.estimate(&gaze, &mask, &mut out).unwrap();
        assert_eq!(outcome.target, HeuristicTarget::Gaze);
        assert!((peak_x(&out, SIDE) - 20.0).abs() < 4.0);
    }

    #[test]
    fn wrong_window_length_is_an_error() {
        let mut est = HeuristicEstimator::new(FRAMES, SIDE, SIDE, &params()).unwrap();
        let mut out = vec![0.0; SIDE * SIDE];
        let err = est
            .estimate(&[0.0; 10], &vec![0.0; FRAMES * SIDE * SIDE], &mut out)
            .unwrap_err();
        assert!(matches!(err, VisionError::LengthMismatch { .. }), "{err}");
    }

    #[test]
    fn box_blur_spreads_a_point_over_the_kernel() {
        let side = 9;
        let mut image = vec![0.0; side * side];
        image[4 * side + 4] = 1.0;
        let mut out = vec![0.0; side * side];
        box_blur(&mut image, &mut out, side, 3);
        let ones: Vec<usize> = (0..side * side).filter(|&i| out[i] == 1.0).collect();
        assert_eq!(ones.len(), 9);
        assert_eq!(out.iter().sum::<f32>(), 9.0);
        assert_eq!(out[3 * side + 3], 1.0);
        assert_eq!(out[2 * side + 4], 0.0);
    }
}
