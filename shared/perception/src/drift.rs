//! Online correction of the eye tracker's systematic calibration error (drift correction).
//!
//! A tracker calibrated once at the start of a scan is off by 0.5-1 degree under good
//! conditions and by more as the operator moves (docs/ARCHITECTURE.md, Gaze drift correction).
//! At the operator's viewing distance 1.5 degrees put the gaze about 3.5 mm beside the vessel
//! looked at, farther than a forearm vessel's radius, and the gaze-guided segmenter then finds
//! nothing near the gaze. But the operator fixates vessels: paired with the vessels the
//! segmenter finds without any attention (an all-zero heatmap segments every vessel), each
//! fixation says where the gaze would have to be moved to lie on one of them.
//!
//! [`GazeDriftCorrector`] is a Hough vote over those moves. Every fixation frame `g` and every
//! vessel pixel `p` of the same frame within `max_offset_px` of it vote for the offset `g - p`;
//! the votes fade with a time constant of `memory_frames`. A fixation on the intended vessel,
//! a glance at another vessel and the next fixation on either all vote for the one offset the
//! tracker adds to every sample, while the offsets to the vessels not looked at vary with the
//! scene and spread out. The correction is the votes' peak, weighted by a wide prior towards
//! zero (of two equally supported offsets the smaller is the likelier calibration error) and
//! refined to subpixel by mean shift on the votes. Every history window's gaze frames are then
//! moved by minus that offset, so the estimator and the segmenter see the gaze where the
//! operator looks. Until `min_fixations` fixation frames have voted the offset is zero (no
//! evidence, no correction), unless fewer confirmed it: the peak found with the votes so far
//! predicts where the next fixation lands (moved by minus the peak, it lies within
//! [`LANDING_REACH_PX`] of a vessel of its map), and once `confirm_fixations` fixations in a
//! row were predicted, one of them at a new gaze place, the correction starts. A peak set by
//! one ambiguous fixation (the gaze between two vessels) predicts the next fixation elsewhere
//! wrongly and waits.
//!
//! A frame counts as a fixation when its heatmap has mass and its gaze point moved at most
//! `max_step_px` since the previous frame's (a velocity threshold: saccades move the gaze by
//! several pixels a frame, a fixation by the tracker noise). At the image's edge the edge cuts
//! the heatmap off and its centroid lies inside of the gaze, by up to half a kernel; there the
//! gaze point comes from the far ends of the kernels, which the cut leaves whole
//! ([`gaze_point`]). Such frames vote like any other: leaving them out leaves, of the fixations
//! on a vessel near the edge, those whose landing point lay away from it, and the offset found
//! is then off towards the image's middle by as much as the landing points spread
//! (docs/ARCHITECTURE.md, Gaze drift correction).
//!
//! The gaze renderer's even kernel puts every heatmap half a pixel past its gaze point
//! ([`russ_vision::heatmap::centroid_shift_px`]), the pseudo heatmaps the estimator was
//! trained toward as well. The fixation's gaze point is its centroid less that shift, so the
//! offset found is the tracker's alone, and the corrected heatmaps keep the renderer's shift
//! that every training heatmap had.

use crate::config::DriftCorrectionParams;
use russ_vision::heatmap::centroid_shift_px;
use std::collections::VecDeque;

/// Why the drift correction could not start or refused a heatmap or map.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriftError {
    #[error("drift correction: the {what} side is 0 px")]
    EmptySide { what: &'static str },
    #[error("drift correction: gaze frames of {got} values are no whole frames of {frame}")]
    FramesLength { frame: usize, got: usize },
    #[error("drift correction: {what} of sequence {seq} has {got} values, expected {expected}")]
    Length {
        what: &'static str,
        seq: u64,
        expected: usize,
        got: usize,
    },
}

/// Frames whose fixation centroid is remembered for pairing with a later vessel map: the map
/// of a frame comes after its heatmap, and the low-priority vessel-map process may make it up
/// to about a second later on a busy machine (30 frames at 30 fps); a later map casts no vote.
const FIXATION_SLOTS: usize = 30;

/// Offsets waiting to come into force: a map every frame with the largest `map_lag_frames`
/// leaves 25 waiting.
const PENDING_OFFSETS: usize = 32;

/// How far from a vessel of its map a fixation may land and still count as predicted by the
/// peak, px of the heatmap (1.5 mm): the landing points of fixations spread by about 0.8 mm
/// about a vessel's centre, and the peak itself is off by a fraction of that, while a wrong peak
/// is off by the distance between two vessels.
const LANDING_REACH_PX: f32 = 2.5;

/// Most mean-shift steps per update (it converges in two or three).
const MODE_SHIFT_STEPS: usize = 8;

/// Fixations in a row whose landing the peak predicted (see the module doc).
#[derive(Debug, Clone, Copy)]
struct PredictedRun {
    /// Where the first of them looked, px of the vessel map.
    origin: [f32; 2],
    count: u32,
    /// One of them looked `confirm_distance_px` or farther from `origin`.
    moved: bool,
}

/// The gaze of one frame, in px of the vessel map.
#[derive(Debug, Clone, Copy)]
struct Fixation {
    seq: u64,
    /// The gaze point: the heatmap's centroid less the renderer's shift.
    gaze: [f32; 2],
}

/// See the module doc. Allocates only in `new`.
#[derive(Debug, Clone)]
pub struct GazeDriftCorrector {
    params: DriftCorrectionParams,
    heatmap_side: usize,
    map_side: usize,
    /// Vessel-map px per heatmap px.
    scale: f32,
    /// Side of the renderer's square kernel, heatmap px.
    kernel_px: usize,
    /// A heatmap's column and row sums, for [`gaze_point`].
    profiles: Vec<f64>,
    /// Vote radius, px of the vessel map.
    radius: i32,
    /// Votes for the offsets `-radius..=radius` on both axes, row major (`dy` rows).
    votes: Vec<f32>,
    /// The prior's weight per offset, same layout.
    prior: Vec<f32>,
    /// Fixation frames voted so far, faded as the votes are.
    evidence: f32,
    /// The fixations the peak predicted, until one it did not.
    run: Option<PredictedRun>,
    /// Sequence number of the last vote, for the fading.
    last_vote_seq: Option<u64>,
    /// The previous heatmap's centroid (heatmap px) and sequence number.
    previous: Option<(u64, [f32; 2])>,
    fixations: [Option<Fixation>; FIXATION_SLOTS],
    next_slot: usize,
    /// The correction in force, px of the heatmap, `[x, y]`: the gaze is moved by minus this.
    offset: [f32; 2],
    /// The offset found after each vessel map, `(map seq, offset)`, oldest first, until it
    /// comes into force `map_lag_frames` after its map's frame (at most
    /// [`PENDING_OFFSETS`]: the oldest comes into force early rather than be lost).
    pending: VecDeque<(u64, [f32; 2])>,
    /// The newest vessel map's sequence number.
    last_map_seq: Option<u64>,
    /// One heatmap, for moving frames in place.
    scratch: Vec<f32>,
    counters: DriftCounters,
}

/// What the corrector counts, for the history's report.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DriftCounters {
    /// Heatmaps taken as fixation frames.
    pub fixations: u64,
    /// Vessel maps received.
    pub vessel_maps: u64,
    /// Vessel maps paired with a fixation of their frame and voted with.
    pub votes: u64,
}

impl GazeDriftCorrector {
    /// A corrector for gaze heatmaps of `heatmap_side` px rendered with a kernel of
    /// `heatmap_kernel_px` and vessel maps of `map_side` px (both square, covering the same
    /// image).
    pub fn new(
        params: &DriftCorrectionParams,
        heatmap_side: usize,
        heatmap_kernel_px: usize,
        map_side: usize,
    ) -> Result<Self, DriftError> {
        for (what, side) in [("gaze heatmap", heatmap_side), ("vessel map", map_side)] {
            if side == 0 {
                return Err(DriftError::EmptySide { what });
            }
        }
        let scale = map_side as f32 / heatmap_side as f32;
        let radius = (params.max_offset_px * scale).ceil() as i32;
        let n = (2 * radius + 1) as usize;
        // A prior of one standard deviation at the largest offset: it only decides between
        // offsets of similar support.
        let sigma = (radius as f32).max(1.0);
        let prior = (0..n * n)
            .map(|i| {
                let dx = (i % n) as f32 - radius as f32;
                let dy = (i / n) as f32 - radius as f32;
                (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp()
            })
            .collect();
        Ok(GazeDriftCorrector {
            params: params.clone(),
            heatmap_side,
            map_side,
            scale,
            kernel_px: heatmap_kernel_px,
            profiles: vec![0.0; 2 * heatmap_side],
            radius,
            votes: vec![0.0; n * n],
            prior,
            evidence: 0.0,
            run: None,
            last_vote_seq: None,
            previous: None,
            fixations: [None; FIXATION_SLOTS],
            next_slot: 0,
            offset: [0.0; 2],
            pending: VecDeque::with_capacity(PENDING_OFFSETS),
            last_map_seq: None,
            scratch: vec![0.0; heatmap_side * heatmap_side],
            counters: DriftCounters::default(),
        })
    }

    /// The correction in force, px of the heatmap, `[x, y]`: the tracker's estimated offset.
    pub fn offset_px(&self) -> [f32; 2] {
        self.offset
    }

    pub fn counters(&self) -> DriftCounters {
        self.counters
    }

    /// Stops learning and moves every later window by minus `offset_px` (heatmap px,
    /// `[x, y]`): the correction that knows the tracker's offset. An evaluation runs it to
    /// tell the online correction's error from the estimator's; live, nothing knows the offset.
    pub fn fix_offset(&mut self, offset_px: [f32; 2]) {
        self.params.enabled = false;
        self.pending.clear();
        self.offset = offset_px;
    }

    /// Takes the raw heatmap of frame `seq` (`heatmap_side^2`) and remembers it when it is a
    /// fixation.
    pub fn observe_gaze(&mut self, seq: u64, heatmap: &[f32]) -> Result<(), DriftError> {
        check_length("gaze heatmap", seq, self.heatmap_side, heatmap.len())?;
        if self.params.enabled {
            self.note_fixation(seq, heatmap);
        }
        Ok(())
    }

    /// Whether the offset of the window of frame `window_seq` must still include a vessel map
    /// that has not come: the newest due at `window_seq - map_lag_frames`, with a map every
    /// `every_frames` ([`vessel_map_due`]; 0: none is coming). False with the correction off.
    pub fn lacks_map_for(&self, window_seq: u64, every_frames: u64) -> bool {
        if !self.params.enabled || every_frames == 0 {
            return false;
        }
        let Some(newest) = window_seq.checked_sub(self.params.map_lag_frames) else {
            return false;
        };
        let due = newest - newest % every_frames;
        self.last_map_seq.is_none_or(|seq| seq < due)
    }

    /// Moves every heatmap of `frames` (whole `heatmap_side^2` frames, the gaze half of the
    /// history window that ends with frame `window_seq`) by minus the offset found with the
    /// maps of frames up to `window_seq - map_lag_frames`, in place (bilinear, zero outside).
    /// The whole window moves with that one offset, so that a correction never shows the
    /// estimator a jump of the gaze that the operator did not make. `window_seq` must not
    /// decrease from call to call.
    pub fn correct_frames(
        &mut self,
        window_seq: u64,
        frames: &mut [f32],
    ) -> Result<(), DriftError> {
        let n = self.heatmap_side * self.heatmap_side;
        if !frames.len().is_multiple_of(n) {
            return Err(DriftError::FramesLength {
                frame: n,
                got: frames.len(),
            });
        }
        while let Some(&(seq, offset)) = self.pending.front() {
            if seq.saturating_add(self.params.map_lag_frames) > window_seq {
                break;
            }
            self.offset = offset;
            self.pending.pop_front();
        }
        if self.offset == [0.0, 0.0] {
            return Ok(());
        }
        for frame in frames.chunks_exact_mut(n) {
            self.scratch.copy_from_slice(frame);
            translate_bilinear(&self.scratch, self.heatmap_side, self.offset, frame);
        }
        Ok(())
    }

    /// Takes the vessel map of frame `seq` (`map_side^2`, non-zero = vessel: the segmenter's
    /// mask for an all-zero attention) and, when that frame's gaze was a fixation, votes and
    /// updates the offset.
    pub fn observe_vessels(&mut self, seq: u64, map: &[u8]) -> Result<(), DriftError> {
        check_length("vessel map", seq, self.map_side, map.len())?;
        if !self.params.enabled {
            return Ok(());
        }
        self.counters.vessel_maps += 1;
        if self.last_map_seq.is_some_and(|last| seq <= last) {
            // The frames are numbered anew (a restarted grabber): the tracker's offset is
            // still what was found, and offsets waiting under the old numbers would wait for
            // ever.
            if let Some(&(_, newest)) = self.pending.back() {
                self.offset = newest;
            }
            self.pending.clear();
        }
        self.last_map_seq = Some(seq);
        let found = self.vote(seq, map);
        if self.pending.len() == PENDING_OFFSETS
            && let Some((_, oldest)) = self.pending.pop_front()
        {
            self.offset = oldest;
        }
        self.pending.push_back((seq, found));
        Ok(())
    }

    /// Votes with the map of frame `seq` when that frame's gaze was a fixation, and returns
    /// the offset found with every vote so far (zero before `min_fixations`).
    fn vote(&mut self, seq: u64, map: &[u8]) -> [f32; 2] {
        let previous = self.pending.back().map_or(self.offset, |&(_, o)| o);
        let Some(fixation) = self.fixations.iter().flatten().find(|f| f.seq == seq) else {
            return previous;
        };
        let g = fixation.gaze;
        let confirmed = self.confirms(g, map);
        let fade = match self.last_vote_seq {
            Some(last) if seq > last => {
                (-((seq - last) as f32) / self.params.memory_frames as f32).exp()
            }
            _ => 1.0,
        };
        if fade < 1.0 {
            self.votes.iter_mut().for_each(|v| *v *= fade);
            self.evidence *= fade;
        }
        self.last_vote_seq = Some(seq);
        let (r, side) = (self.radius, self.map_side as i32);
        let w = (2 * r + 1) as usize;
        // Pixel `(gx - dx, gy - dy)` lies at exactly the offset `(dx + fx, dy + fy)` from the
        // gaze: its vote is shared bilinearly between the four bins around that offset.
        let (bx, by) = (g[0] - 0.5, g[1] - 0.5);
        let (gx, gy) = (bx.floor() as i32, by.floor() as i32);
        let (fx, fy) = (bx - bx.floor(), by - by.floor());
        let mut any = false;
        for dy in -r..=r {
            let py = gy - dy;
            if !(0..side).contains(&py) {
                continue;
            }
            for dx in -r..=r {
                let px = gx - dx;
                if !(0..side).contains(&px) || map[(py * side + px) as usize] == 0 {
                    continue;
                }
                any = true;
                for (ox, wx) in [(0, 1.0 - fx), (1, fx)] {
                    for (oy, wy) in [(0, 1.0 - fy), (1, fy)] {
                        let (vx, vy) = (dx + ox, dy + oy);
                        if vx <= r && vy <= r {
                            self.votes[(vy + r) as usize * w + (vx + r) as usize] += wx * wy;
                        }
                    }
                }
            }
        }
        if any {
            self.evidence += 1.0;
            self.counters.votes += 1;
        }
        if confirmed || self.evidence >= self.params.min_fixations as f32 {
            self.peak()
        } else {
            previous
        }
    }

    /// Whether the fixation at `g` (px of `map`) confirms the peak of the earlier votes: it is
    /// the last of `confirm_fixations` in a row that the peak predicted, one of them at a new
    /// place. Predicts only before `min_fixations` (after that the peak needs no confirming).
    fn confirms(&mut self, g: [f32; 2], map: &[u8]) -> bool {
        let needed = self.params.confirm_fixations;
        if needed == 0 || self.evidence <= 0.0 || self.evidence >= self.params.min_fixations as f32
        {
            return false;
        }
        let p = self.peak();
        let landing = [g[0] - p[0] * self.scale, g[1] - p[1] * self.scale];
        if !self.vessel_near(landing, map) {
            self.run = None;
            return false;
        }
        let far = self.params.confirm_distance_px * self.scale;
        let run = self.run.get_or_insert(PredictedRun {
            origin: g,
            count: 0,
            moved: false,
        });
        run.count += 1;
        let (dx, dy) = (g[0] - run.origin[0], g[1] - run.origin[1]);
        run.moved |= dx * dx + dy * dy >= far * far;
        run.count >= needed && run.moved
    }

    /// Whether `map` has a vessel pixel within [`LANDING_REACH_PX`] of `at` (px of the map).
    fn vessel_near(&self, at: [f32; 2], map: &[u8]) -> bool {
        let side = self.map_side as i32;
        let reach = LANDING_REACH_PX * self.scale;
        let (x0, x1) = (
            (at[0] - reach).floor() as i32,
            (at[0] + reach).floor() as i32,
        );
        let (y0, y1) = (
            (at[1] - reach).floor() as i32,
            (at[1] + reach).floor() as i32,
        );
        (y0.max(0)..=y1.min(side - 1)).any(|y| {
            (x0.max(0)..=x1.min(side - 1)).any(|x| {
                let (cx, cy) = (x as f32 + 0.5 - at[0], y as f32 + 0.5 - at[1]);
                cx * cx + cy * cy <= reach * reach && map[(y * side + x) as usize] != 0
            })
        })
    }

    /// Remembers the gaze point of `heatmap` ([`gaze_point`]) as frame `seq`'s fixation when
    /// it moved at most `max_step_px` since the previous frame's.
    fn note_fixation(&mut self, seq: u64, heatmap: &[f32]) {
        let side = self.heatmap_side;
        let Some(point) = gaze_point(heatmap, side, self.kernel_px, &mut self.profiles) else {
            self.previous = None;
            return;
        };
        let steady = self.previous.is_some_and(|(prev_seq, prev)| {
            prev_seq + 1 == seq && {
                let (dx, dy) = (point[0] - prev[0], point[1] - prev[1]);
                (dx * dx + dy * dy).sqrt() <= self.params.max_step_px
            }
        });
        self.previous = Some((seq, point));
        if steady {
            let gaze = point.map(|c| c * self.scale);
            self.fixations[self.next_slot] = Some(Fixation { seq, gaze });
            self.next_slot = (self.next_slot + 1) % FIXATION_SLOTS;
            self.counters.fixations += 1;
        }
    }

    /// The votes' mode, in px of the heatmap: the prior-weighted peak, then mean shift with
    /// the unweighted votes (a flat window of `peak_window_px`) to the centre of the blob
    /// it lies on (one vessel's votes are its cross-section spread by the fixations' landing
    /// points; the prior alone would pull the peak to the blob's edge nearest zero, and a
    /// window narrower than the blob stops off its centre).
    fn peak(&self) -> [f32; 2] {
        let r = self.radius;
        let w = (2 * r + 1) as usize;
        let best = (0..self.votes.len())
            .max_by(|&a, &b| {
                (self.votes[a] * self.prior[a]).total_cmp(&(self.votes[b] * self.prior[b]))
            })
            .expect("at least one offset");
        let mut at = [(best % w) as f32, (best / w) as f32];
        let h = self.params.peak_window_px * self.scale;
        for _ in 0..MODE_SHIFT_STEPS {
            let (mut sum, mut sx, mut sy) = (0.0f32, 0.0f32, 0.0f32);
            let (x0, x1) = (
                (at[0] - h).ceil().max(0.0),
                (at[0] + h).floor().min(2.0 * r as f32),
            );
            let (y0, y1) = (
                (at[1] - h).ceil().max(0.0),
                (at[1] + h).floor().min(2.0 * r as f32),
            );
            for y in y0 as usize..=y1 as usize {
                for x in x0 as usize..=x1 as usize {
                    let (dx, dy) = (x as f32 - at[0], y as f32 - at[1]);
                    if dx * dx + dy * dy <= h * h {
                        let v = self.votes[y * w + x];
                        sum += v;
                        sx += v * x as f32;
                        sy += v * y as f32;
                    }
                }
            }
            if sum <= 0.0 {
                break;
            }
            let next = [sx / sum, sy / sum];
            let moved = (next[0] - at[0]).abs() + (next[1] - at[1]).abs();
            at = next;
            if moved < 0.01 {
                break;
            }
        }
        [
            (at[0] - r as f32) / self.scale,
            (at[1] - r as f32) / self.scale,
        ]
    }
}

/// The vessel maps' schedule: frame `seq` has one when its number is a multiple of
/// `every_frames` (`models.vessel_map_every_frames`; 0: no frame has one). Fixed by the
/// frames' numbers so that which maps exist does not depend on how fast they were made.
pub fn vessel_map_due(seq: u64, every_frames: u64) -> bool {
    every_frames > 0 && seq.is_multiple_of(every_frames)
}

/// Refuses a `what` of frame `seq` that is not `side^2` values.
fn check_length(what: &'static str, seq: u64, side: usize, got: usize) -> Result<(), DriftError> {
    let expected = side * side;
    if got == expected {
        Ok(())
    } else {
        Err(DriftError::Length {
            what,
            seq,
            expected,
            got,
        })
    }
}

/// Share of a heatmap's maximum from which a pixel on its border says the image's edge cut
/// the heatmap off. The renderer's kernel puts at least `1/n` of the maximum on every pixel it
/// covers, `n` the frame's samples (4 at 120 Hz and 30 fps, 8 at 250 Hz), while a point's
/// kernel that ends inside the image leaves its border at zero.
const EDGE_SHARE: f32 = 0.1;

/// The gaze point of a square heatmap of the renderer (`kernel_px` box kernels, maximum one),
/// px with pixel centres at +0.5, or `None` when it has no mass or the image's edges cut it
/// off on both sides of an axis.
///
/// Along an axis on which the heatmap ends inside the image the point is the centroid less
/// the renderer's shift ([`centroid_shift_px`]). Where the image's edge cut the heatmap off
/// (mass on the border), the centroid lies inside of the gaze by up to half a kernel, and the
/// point comes from the kernels' far ends instead, which the cut leaves whole: a point in
/// pixel `p` covers `p - (k - 1 - k/2) ..= p + k/2` (the renderer's anchor), so its profile
/// along the axis falls at `p + k/2` and rises at `p - (k - 1 - k/2)`. A frame's gaze spans
/// less than a kernel, so the profile's falls are exactly the far ends of its points'
/// kernels. Leaving such frames out instead biases the correction towards the image's middle:
/// of the fixation frames on a superficial vessel 3.5-5.5 mm deep, 83-90 % reach the top edge,
/// and the rest are those whose gaze landed low (docs/ARCHITECTURE.md, Gaze drift correction).
fn gaze_point(
    heatmap: &[f32],
    side: usize,
    kernel_px: usize,
    profiles: &mut [f64],
) -> Option<[f32; 2]> {
    let max = heatmap.iter().fold(0.0f32, |m, &v| m.max(v));
    if max <= 0.0 {
        return None;
    }
    // The heatmap's profiles: column sums (along x), then row sums (along y).
    let (columns, rows) = profiles.split_at_mut(side);
    columns.fill(0.0);
    rows.fill(0.0);
    for (row, values) in rows.iter_mut().zip(heatmap.chunks_exact(side)) {
        for (column, &v) in columns.iter_mut().zip(values) {
            *column += f64::from(v);
            *row += f64::from(v);
        }
    }
    let last = side - 1;
    let edge = EDGE_SHARE * max;
    // Whether the image's first and last line across each axis carry mass: columns 0 and
    // `last` for x, rows 0 and `last` for y.
    let cut = [
        [
            (0..side).any(|r| heatmap[r * side] >= edge),
            (0..side).any(|r| heatmap[r * side + last] >= edge),
        ],
        [
            heatmap[..side].iter().any(|&v| v >= edge),
            heatmap[last * side..].iter().any(|&v| v >= edge),
        ],
    ];
    let (before, after) = (
        (kernel_px / 2) as f32,
        (kernel_px - 1 - kernel_px / 2) as f32,
    );
    let shift = centroid_shift_px(kernel_px);
    let mut point = [0.0f32; 2];
    for (axis, profile) in [&*columns, &*rows].into_iter().enumerate() {
        let mean = |weight: &dyn Fn(usize) -> f64| {
            let (mut m, mut s) = (0.0f64, 0.0f64);
            for i in 0..side {
                let w = weight(i);
                m += w;
                s += w * (i as f64 + 0.5);
            }
            (m > 0.0).then(|| (s / m) as f32)
        };
        point[axis] = match cut[axis] {
            [false, false] => mean(&|i| profile[i])? - shift,
            // The profile's falls: the kernels' far ends after the gaze.
            [true, false] => {
                let next = |i: usize| if i < last { profile[i + 1] } else { 0.0 };
                mean(&|i| (profile[i] - next(i)).max(0.0))? - before
            }
            // The profile's rises: the kernels' far ends before the gaze.
            [false, true] => {
                let prev = |i: usize| if i > 0 { profile[i - 1] } else { 0.0 };
                mean(&|i| (profile[i] - prev(i)).max(0.0))? + after
            }
            [true, true] => return None,
        };
    }
    Some(point)
}

/// `out(x, y) = src(x + offset[0], y + offset[1])`, bilinear, zero outside the image. Only the
/// output pixels that can read a non-zero source pixel are computed: a gaze heatmap is a few
/// box-kernel blobs on zeros, and a history window moves 64 of them per frame.
fn translate_bilinear(src: &[f32], side: usize, offset: [f32; 2], out: &mut [f32]) {
    out.fill(0.0);
    let Some([col_lo, col_hi, row_lo, row_hi]) = nonzero_bounds(src, side) else {
        return;
    };
    let (ox, oy) = (offset[0].floor(), offset[1].floor());
    let (fx, fy) = (offset[0] - ox, offset[1] - oy);
    let (ox, oy) = (ox as i64, oy as i64);
    let s = side as i64;
    let at = |x: i64, y: i64| -> f32 {
        if (0..s).contains(&x) && (0..s).contains(&y) {
            src[(y * s + x) as usize]
        } else {
            0.0
        }
    };
    // Output (x, y) reads source columns x + ox and x + ox + 1, rows y + oy and y + oy + 1.
    let span = |lo: i64, hi: i64, o: i64| (lo - o - 1).max(0)..=(hi - o).min(s - 1);
    for y in span(row_lo, row_hi, oy) {
        for x in span(col_lo, col_hi, ox) {
            let (x0, y0) = (x + ox, y + oy);
            let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
            let bottom = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
            out[(y * s + x) as usize] = top * (1.0 - fy) + bottom * fy;
        }
    }
}

/// The first and last column and row of `src` holding a non-zero value, `[col_lo, col_hi,
/// row_lo, row_hi]`, or `None` when it is all zeros.
fn nonzero_bounds(src: &[f32], side: usize) -> Option<[i64; 4]> {
    let mut bounds: Option<[i64; 4]> = None;
    for (i, _) in src.iter().enumerate().filter(|(_, v)| **v != 0.0) {
        let (x, y) = ((i % side) as i64, (i / side) as i64);
        let b = bounds.get_or_insert([x, x, y, y]);
        *b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
    }
    bounds
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEATMAP: usize = 32;
    const MAP: usize = 64;
    /// An odd kernel: the test heatmaps are Gaussians centred on the gaze, shifted by nothing.
    const KERNEL: usize = 5;

    /// The mass-weighted centroid of a square heatmap, px (pixel centres at +0.5), or `None`
    /// when it has no mass.
    fn centroid(heatmap: &[f32], side: usize) -> Option<[f32; 2]> {
        let (mut m, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
        for (i, &v) in heatmap.iter().enumerate() {
            if v > 0.0 {
                let v = f64::from(v);
                m += v;
                sx += v * ((i % side) as f64 + 0.5);
                sy += v * ((i / side) as f64 + 0.5);
            }
        }
        (m > 0.0).then(|| [(sx / m) as f32, (sy / m) as f32])
    }

    /// A gaze heatmap: a Gaussian of sigma 1.5 px at `at` (heatmap px).
    fn gaze(at: [f32; 2]) -> Vec<f32> {
        (0..HEATMAP * HEATMAP)
            .map(|i| {
                let dx = (i % HEATMAP) as f32 + 0.5 - at[0];
                let dy = (i / HEATMAP) as f32 + 0.5 - at[1];
                (-(dx * dx + dy * dy) / (2.0 * 1.5 * 1.5)).exp()
            })
            .collect()
    }

    /// A vessel map with discs of `radius` map px at `centres` (map px).
    fn vessels(centres: &[[f32; 2]], radius: f32) -> Vec<u8> {
        (0..MAP * MAP)
            .map(|i| {
                let (x, y) = ((i % MAP) as f32 + 0.5, (i / MAP) as f32 + 0.5);
                u8::from(centres.iter().any(|c| {
                    let (dx, dy) = (x - c[0], y - c[1]);
                    dx * dx + dy * dy <= radius * radius
                }))
            })
            .collect()
    }

    /// The gaze service's renderer for `HEATMAP` px heatmaps: 30 at 32 px is a kernel of 4
    /// (even: its heatmaps lie half a pixel past the gaze), 40 one of 5 (odd: centred).
    fn renderer(reference_kernel_px: usize) -> russ_vision::heatmap::GazeHeatmapper {
        russ_vision::heatmap::GazeHeatmapper::new(&russ_vision::heatmap::HeatmapParams {
            height_px: HEATMAP,
            width_px: HEATMAP,
            reference_kernel_px,
        })
        .unwrap()
    }

    /// A small deterministic jitter in [-0.5, 0.5).
    fn jitter(k: u64) -> f32 {
        let z = k.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
        (z as f32 / (1u64 << 24) as f32) - 0.5
    }

    /// Runs `frames` frames of an operator who fixates, for 10 frames each, the vessels of a
    /// slowly moving two-vessel scene in turn (the first one 3 fixations of 4, a glance at
    /// the second every 4th), seen with a tracker offset of `offset` heatmap px. Returns the
    /// corrector and the last corrected heatmap's centroid against the vessel looked at.
    fn scan(
        params: &DriftCorrectionParams,
        offset: [f32; 2],
        frames: u64,
        with_maps: bool,
    ) -> (GazeDriftCorrector, [f32; 2], [f32; 2]) {
        let mut c = GazeDriftCorrector::new(params, HEATMAP, KERNEL, MAP).unwrap();
        let mut out = vec![0.0; HEATMAP * HEATMAP];
        let (mut seen, mut looked) = ([0.0; 2], [0.0; 2]);
        for seq in 0..frames {
            let drift = seq as f32 * 0.01;
            let centres = [[20.0 + drift, 18.0], [42.0 - drift, 40.0 + drift]];
            let fixation = seq / 10;
            let target = centres[usize::from(fixation % 4 == 3)];
            // The gaze in heatmap px: the vessel's centre, a landing point per fixation, the
            // tracker's offset.
            let at = [
                target[0] / 2.0 + jitter(fixation) + offset[0],
                target[1] / 2.0 + jitter(fixation + 7) + offset[1],
            ];
            out.copy_from_slice(&gaze(at));
            c.observe_gaze(seq, &out).unwrap();
            c.correct_frames(seq, &mut out).unwrap();
            if with_maps {
                c.observe_vessels(seq, &vessels(&centres, 3.0)).unwrap();
            }
            seen = centroid(&out, HEATMAP).unwrap();
            looked = [target[0] / 2.0, target[1] / 2.0];
        }
        (c, seen, looked)
    }

    fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn a_constant_tracker_offset_is_found_and_the_gaze_moved_back_onto_the_vessel() {
        let params = DriftCorrectionParams::default();
        for offset in [[3.0, 2.0], [-4.0, 1.5], [0.0, -5.0], [0.0, 0.0]] {
            let (c, seen, looked) = scan(&params, offset, 600, true);
            let found = c.offset_px();
            assert!(
                distance(found, offset) < 0.6,
                "offset {offset:?}: found {found:?}"
            );
            assert!(
                distance(seen, looked) < 1.0,
                "offset {offset:?}: gaze at {seen:?}, vessel at {looked:?}"
            );
            assert!(c.counters().votes > 50, "{:?}", c.counters());
        }
    }

    #[test]
    fn the_offset_found_with_the_gaze_renderers_heatmaps_is_the_trackers_whatever_the_kernel() {
        let offset = [2.0, -1.0];
        // Two vessels farther apart than the largest offset, fixated in turn at their centres.
        let centres = [[21.0, 17.0], [45.0, 49.0]];
        let map = vessels(&centres, 3.0);
        for reference_kernel_px in [30, 40] {
            let mut renderer = renderer(reference_kernel_px);
            let kernel = renderer.kernel_px()[1];
            let params = DriftCorrectionParams::default();
            let mut c = GazeDriftCorrector::new(&params, HEATMAP, kernel, MAP).unwrap();
            let mut heatmap = vec![0.0; HEATMAP * HEATMAP];
            for seq in 0..300 {
                let target = centres[(seq / 10 % 2) as usize];
                let at = [target[0] / 2.0 + offset[0], target[1] / 2.0 + offset[1]];
                renderer.render(&[at], &mut heatmap).unwrap();
                c.observe_gaze(seq, &heatmap).unwrap();
                c.observe_vessels(seq, &map).unwrap();
            }
            let found = c.offset_px();
            assert!(
                distance(found, offset) < 0.2,
                "kernel {kernel}: found {found:?} for the tracker's {offset:?}"
            );
        }
    }

    #[test]
    fn a_wide_spread_of_landing_points_still_gives_the_trackers_offset() {
        // A noisy tracker's landing points spread 1.6 mm per axis about the vessel looked at,
        // 2.7 px of the 64 px history of a 38 mm image and wider than a vessel's radius; here
        // the same 2.7 px about vessels of 1.5 px. Each fixation's votes are the vessel's disc
        // about the tracker's offset plus its landing point.
        let offset = [2.0, -1.3];
        let centres = [[24.0, 20.0], [40.0, 46.0]];
        let map = vessels(&centres, 3.0);
        // Roughly normal, sd 2.7 px: the sum of four uniform jitters (sd 0.58) scaled.
        let landing = |k: u64| (0..4).map(|i| jitter(k * 4 + i)).sum::<f32>() * 4.7;
        let mut c =
            GazeDriftCorrector::new(&DriftCorrectionParams::default(), HEATMAP, KERNEL, MAP)
                .unwrap();
        for seq in 0..600 {
            let fixation = seq / 10;
            let target = centres[usize::from(fixation % 4 == 3)];
            let at = [
                target[0] / 2.0 + landing(fixation) + offset[0],
                target[1] / 2.0 + landing(fixation + 1000) + offset[1],
            ];
            c.observe_gaze(seq, &gaze(at)).unwrap();
            c.observe_vessels(seq, &map).unwrap();
        }
        // A peak window of 2.5 px instead of the default stops 1.2 px off here.
        let found = c.offset_px();
        assert!(
            distance(found, offset) < 0.5,
            "found {found:?} for the tracker's {offset:?}"
        );
    }

    #[test]
    fn without_vessel_maps_or_enough_fixations_the_gaze_is_not_moved() {
        let params = DriftCorrectionParams::default();
        let (c, seen, looked) = scan(&params, [3.0, 2.0], 300, false);
        assert_eq!(c.offset_px(), [0.0, 0.0]);
        assert!(distance(seen, [looked[0] + 3.0, looked[1] + 2.0]) < 1.0);
        // 25 frames hold fewer fixation frames than `min_fixations` (and without confirming
        // fixations nothing else starts the correction).
        let unconfirmed = DriftCorrectionParams {
            confirm_fixations: 0,
            ..params
        };
        let (c, _, _) = scan(&unconfirmed, [3.0, 2.0], 25, true);
        assert_eq!(c.offset_px(), [0.0, 0.0], "{:?}", c.counters());
    }

    /// Fixates `at` (heatmap px) in frames `frames` with `map` every frame; returns the offset
    /// in force after each.
    fn fixate(
        c: &mut GazeDriftCorrector,
        frames: std::ops::Range<u64>,
        at: [f32; 2],
        map: &[u8],
    ) -> Vec<[f32; 2]> {
        let mut out = vec![0.0; HEATMAP * HEATMAP];
        frames
            .map(|seq| {
                out.copy_from_slice(&gaze(at));
                c.observe_gaze(seq, &out).unwrap();
                c.observe_vessels(seq, map).unwrap();
                c.correct_frames(seq, &mut out).unwrap();
                c.offset_px()
            })
            .collect()
    }

    #[test]
    fn a_peak_that_predicts_fixations_at_two_places_starts_the_correction_before_min_fixations() {
        let params = DriftCorrectionParams::default();
        // Two vessels 13 px apart (heatmap px 10, 9 and 10, 22), the tracker 3 px right.
        let map = vessels(&[[20.0, 18.0], [20.0, 44.0]], 3.0);
        let mut c = GazeDriftCorrector::new(&params, HEATMAP, KERNEL, MAP).unwrap();
        let mut offsets = fixate(&mut c, 0..10, [13.0, 9.0], &map);
        offsets.extend(fixate(&mut c, 10..30, [13.0, 22.0], &map));
        assert!(c.counters().votes < u64::from(params.min_fixations));
        let first = offsets.iter().position(|o| *o != [0.0, 0.0]);
        // Confirmed by the first fixation at the second place (frame 10 is the saccade to it),
        // in force `map_lag_frames` later.
        assert_eq!(
            first,
            Some(11 + params.map_lag_frames as usize),
            "{offsets:?}"
        );
        assert!(
            distance(c.offset_px(), [3.0, 0.0]) < 0.3,
            "{:?}",
            c.offset_px()
        );

        let mut unconfirmed = GazeDriftCorrector::new(
            &DriftCorrectionParams {
                confirm_fixations: 0,
                ..params
            },
            HEATMAP,
            KERNEL,
            MAP,
        )
        .unwrap();
        fixate(&mut unconfirmed, 0..10, [13.0, 9.0], &map);
        fixate(&mut unconfirmed, 10..30, [13.0, 22.0], &map);
        assert_eq!(unconfirmed.offset_px(), [0.0, 0.0]);
    }

    #[test]
    fn a_mispredicted_fixation_restarts_the_confirmation() {
        let params = DriftCorrectionParams::default();
        let lag = params.map_lag_frames as usize;
        // The tracker is 5 px right. The first fixation, on vessel A (10, 9), lands between A
        // and vessel B (19, 9): B's offset (-4, 0) is the smaller and wins the first peak (9 px
        // from A's, beyond the peak window).
        let ab = vessels(&[[20.0, 18.0], [38.0, 18.0]], 3.0);
        // Then vessel C (10, 22), alone: that peak puts its first fixation frame at (19, 22),
        // on no vessel, and the later ones there confirm the corrected peak (5, 0) only when
        // the gaze is back at A, a new place.
        let c_only = vessels(&[[20.0, 44.0]], 3.0);
        let mut c = GazeDriftCorrector::new(&params, HEATMAP, KERNEL, MAP).unwrap();
        let mut offsets = fixate(&mut c, 0..10, [15.0, 9.0], &ab);
        offsets.extend(fixate(&mut c, 10..20, [15.0, 22.0], &c_only));
        offsets.extend(fixate(&mut c, 20..30, [15.0, 9.0], &ab));
        assert!(c.counters().votes < u64::from(params.min_fixations));
        let first = offsets.iter().position(|o| *o != [0.0, 0.0]);
        // Frame 20 is the saccade back to A.
        assert_eq!(first, Some(21 + lag), "{offsets:?}");
        assert!(
            distance(c.offset_px(), [5.0, 0.0]) < 0.3,
            "{:?}",
            c.offset_px()
        );
    }

    #[test]
    fn disabled_correction_copies_every_heatmap_and_never_votes() {
        let params = DriftCorrectionParams {
            enabled: false,
            ..DriftCorrectionParams::default()
        };
        let (c, seen, looked) = scan(&params, [3.0, 2.0], 300, true);
        assert_eq!(c.offset_px(), [0.0, 0.0]);
        assert_eq!(c.counters(), DriftCounters::default());
        assert!(distance(seen, [looked[0] + 3.0, looked[1] + 2.0]) < 1.0);
    }

    #[test]
    fn a_fixed_offset_replaces_the_learned_one_and_no_later_map_changes_it() {
        let params = DriftCorrectionParams::default();
        let (mut c, _, _) = scan(&params, [3.0, 2.0], 600, true);
        assert!(distance(c.offset_px(), [3.0, 2.0]) < 0.6);
        let learned = c.counters();
        c.fix_offset([-1.0, 4.0]);
        // Fixations on a vessel that votes for an offset of zero, with maps due every frame.
        let map = vessels(&[[20.0, 18.0]], 3.0);
        let n = HEATMAP * HEATMAP;
        for seq in 600..700u64 {
            c.observe_gaze(seq, &gaze([10.0, 9.0])).unwrap();
            c.observe_vessels(seq, &map).unwrap();
            assert!(
                !c.lacks_map_for(seq + 100, 1),
                "a fixed offset waits for no map"
            );
            let mut window = gaze([10.0, 9.0]);
            c.correct_frames(seq, &mut window).unwrap();
            let moved = centroid(&window[..n], HEATMAP).unwrap();
            assert!(
                distance(moved, [11.0, 5.0]) < 0.05,
                "frame {seq}: {moved:?}"
            );
        }
        assert_eq!(c.offset_px(), [-1.0, 4.0]);
        assert_eq!(
            c.counters(),
            learned,
            "nothing voted after the offset was fixed"
        );
    }

    #[test]
    fn saccade_frames_do_not_vote() {
        let params = DriftCorrectionParams::default();
        let mut c = GazeDriftCorrector::new(&params, HEATMAP, KERNEL, MAP).unwrap();
        let map = vessels(&[[20.0, 18.0]], 3.0);
        for seq in 0..100u64 {
            // Every frame 4 px from the last: a saccade, never a fixation.
            let x = if seq % 2 == 0 { 8.0 } else { 12.0 };
            c.observe_gaze(seq, &gaze([x, 9.0])).unwrap();
            c.observe_vessels(seq, &map).unwrap();
        }
        let counters = c.counters();
        assert_eq!((counters.fixations, counters.votes), (0, 0), "{counters:?}");
        assert_eq!(counters.vessel_maps, 100);
    }

    #[test]
    fn a_heatmap_cut_off_by_the_images_edge_gives_its_gaze_point_from_the_kernels_far_ends() {
        for reference_kernel_px in [30, 40] {
            let mut renderer = renderer(reference_kernel_px);
            let kernel = renderer.kernel_px()[1];
            let mut heatmap = vec![0.0; HEATMAP * HEATMAP];
            // Above the image (its kernel's overlap alone on the map), just inside each edge,
            // in a corner, and in the middle; a point anywhere in pixel p is at p + 0.5.
            for at in [
                [16.2, -1.5],
                [31.2, 16.0],
                [0.4, 9.7],
                [20.0, 31.6],
                [0.3, 0.8],
                [16.0, 16.0],
            ] {
                renderer.render(&[at], &mut heatmap).unwrap();
                let point = gaze_point(&heatmap, HEATMAP, kernel, &mut [0.0; 2 * HEATMAP]).unwrap();
                let expected = at.map(|c| c.floor() + 0.5);
                assert!(
                    distance(point, expected) < 1e-4,
                    "kernel {kernel}, gaze at {at:?}: point {point:?}, expected {expected:?}"
                );
            }
            // Points of one frame in pixels (5, 0), (6, 0) and (5, 1): along the cut axis the
            // far ends give their mean row exactly; along the other the centroid weights each
            // by its kernel's part on the image (the point in row 1 has more of it there).
            renderer
                .render(&[[5.2, 0.1], [6.7, 0.4], [5.9, 1.8]], &mut heatmap)
                .unwrap();
            let point = gaze_point(&heatmap, HEATMAP, kernel, &mut [0.0; 2 * HEATMAP]).unwrap();
            assert!(
                (point[1] - (0.5 + 1.0 / 3.0)).abs() < 1e-4,
                "kernel {kernel}: {point:?}"
            );
            assert!(
                (point[0] - (5.5 + 1.0 / 3.0)).abs() < 0.1,
                "kernel {kernel}: {point:?}"
            );
        }
    }

    #[test]
    fn the_offset_is_found_from_fixations_at_the_images_edge_alone() {
        let mut renderer = renderer(30);
        let kernel = renderer.kernel_px()[1];
        // One vessel near the top of the image, fixated with a landing point per fixation, by
        // a tracker whose offset puts the gaze closer to the top: every heatmap but those of
        // the lowest landing points reaches the top edge.
        let offset = [1.5, -1.0];
        let map = vessels(&[[21.0, 6.0]], 3.0);
        let mut c =
            GazeDriftCorrector::new(&DriftCorrectionParams::default(), HEATMAP, kernel, MAP)
                .unwrap();
        let mut heatmap = vec![0.0; HEATMAP * HEATMAP];
        for seq in 0..600 {
            let fixation = seq / 10;
            let at = [
                10.5 + 2.0 * jitter(fixation) + offset[0],
                3.0 + 2.0 * jitter(fixation + 7) + offset[1],
            ];
            renderer.render(&[at], &mut heatmap).unwrap();
            c.observe_gaze(seq, &heatmap).unwrap();
            c.observe_vessels(seq, &map).unwrap();
        }
        let found = c.offset_px();
        assert!(
            distance(found, offset) < 0.3,
            "found {found:?} for {offset:?}"
        );
    }

    #[test]
    fn an_empty_heatmap_is_no_fixation() {
        let mut c =
            GazeDriftCorrector::new(&DriftCorrectionParams::default(), HEATMAP, KERNEL, MAP)
                .unwrap();
        for seq in 0..5 {
            c.observe_gaze(seq, &vec![0.0; HEATMAP * HEATMAP]).unwrap();
        }
        assert_eq!(c.counters().fixations, 0);
    }

    #[test]
    fn every_frame_of_a_window_moves_by_the_offset() {
        let params = DriftCorrectionParams::default();
        let (mut c, _, _) = scan(&params, [3.0, 2.0], 600, true);
        let offset = c.offset_px();
        let (a, b) = (gaze([10.0, 9.0]), gaze([20.0, 14.0]));
        let mut window = [a, b].concat();
        c.correct_frames(599, &mut window).unwrap();
        let n = HEATMAP * HEATMAP;
        for (k, at) in [[10.0, 9.0], [20.0, 14.0]].into_iter().enumerate() {
            let moved = centroid(&window[k * n..][..n], HEATMAP).unwrap();
            let expected = [at[0] - offset[0], at[1] - offset[1]];
            assert!(distance(moved, expected) < 0.05, "frame {k}: {moved:?}");
        }
        assert_eq!(
            c.correct_frames(599, &mut window[..n + 3]).unwrap_err(),
            DriftError::FramesLength {
                frame: n,
                got: n + 3
            }
        );
    }

    #[test]
    fn a_window_is_moved_by_the_offset_of_the_maps_map_lag_frames_before_it_however_early_later_maps_came()
     {
        let lagged = DriftCorrectionParams {
            min_fixations: 5,
            ..DriftCorrectionParams::default()
        };
        let unlagged = DriftCorrectionParams {
            map_lag_frames: 0,
            ..lagged.clone()
        };
        let lag = lagged.map_lag_frames;
        let (mut early, mut reference) = (
            GazeDriftCorrector::new(&lagged, HEATMAP, KERNEL, MAP).unwrap(),
            GazeDriftCorrector::new(&unlagged, HEATMAP, KERNEL, MAP).unwrap(),
        );
        let centres = [[20.0, 18.0], [42.0, 40.0]];
        let map = vessels(&centres, 3.0);
        // The gaze rests on the first vessel, 3 px right of it; every frame has a map.
        let heatmap = gaze([centres[0][0] / 2.0 + 3.0, centres[0][1] / 2.0]);
        let mut in_force = Vec::new();
        let mut frame = heatmap.clone();
        for seq in 0..40 {
            reference.observe_gaze(seq, &heatmap).unwrap();
            reference.observe_vessels(seq, &map).unwrap();
            reference.correct_frames(seq, &mut frame).unwrap();
            in_force.push(reference.offset_px());
        }
        assert!(
            in_force[39][0] > 2.0,
            "the reference found the offset: {in_force:?}"
        );
        // Every map arrives up to 8 frames before the window that could use it.
        for seq in 0..40u64 {
            early.observe_gaze(seq, &heatmap).unwrap();
            early.observe_vessels(seq, &map).unwrap();
            if let Some(window) = seq.checked_sub(8) {
                early.correct_frames(window, &mut frame).unwrap();
                let want = window
                    .checked_sub(lag)
                    .map_or([0.0, 0.0], |m| in_force[m as usize]);
                assert_eq!(early.offset_px(), want, "window {window}");
            }
        }
    }

    #[test]
    fn a_window_lacks_the_newest_map_due_map_lag_frames_before_it_until_that_map_came() {
        let params = DriftCorrectionParams::default();
        let lag = params.map_lag_frames;
        let mut c = GazeDriftCorrector::new(&params, HEATMAP, KERNEL, MAP).unwrap();
        let map = vessels(&[[20.0, 18.0]], 3.0);
        // Maps every 3rd frame: window 20 + lag needs the map of frame 18.
        assert!(!c.lacks_map_for(lag - 1, 3), "no frame that old yet");
        assert!(c.lacks_map_for(20 + lag, 3));
        c.observe_vessels(15, &map).unwrap();
        assert!(c.lacks_map_for(20 + lag, 3));
        c.observe_vessels(18, &map).unwrap();
        assert!(!c.lacks_map_for(20 + lag, 3));
        assert!(c.lacks_map_for(21 + lag, 3), "frame 21 is due");
        assert!(!c.lacks_map_for(21 + lag, 0), "no maps are coming");
        let off = DriftCorrectionParams {
            enabled: false,
            ..params
        };
        let c = GazeDriftCorrector::new(&off, HEATMAP, KERNEL, MAP).unwrap();
        assert!(
            !c.lacks_map_for(100, 3),
            "the correction off waits for nothing"
        );
        assert!(vessel_map_due(0, 3) && vessel_map_due(9, 3) && !vessel_map_due(10, 3));
        assert!(!vessel_map_due(0, 0));
    }

    #[test]
    fn wrong_sizes_are_refused_by_name() {
        let params = DriftCorrectionParams::default();
        assert_eq!(
            GazeDriftCorrector::new(&params, 0, KERNEL, MAP).unwrap_err(),
            DriftError::EmptySide {
                what: "gaze heatmap"
            }
        );
        let mut c = GazeDriftCorrector::new(&params, HEATMAP, KERNEL, MAP).unwrap();
        let err = c.observe_gaze(4, &[0.0; 10]).unwrap_err();
        assert_eq!(
            err,
            DriftError::Length {
                what: "gaze heatmap",
                seq: 4,
                expected: HEATMAP * HEATMAP,
                got: 10
            }
        );
        let err = c.observe_vessels(5, &[0; 7]).unwrap_err();
        assert!(
            err.to_string()
                .contains("vessel map of sequence 5 has 7 values"),
            "{err}"
        );
    }

    #[test]
    fn translation_moves_the_centroid_by_minus_the_offset() {
        let src = gaze([15.0, 12.0]);
        let mut out = vec![0.0; HEATMAP * HEATMAP];
        translate_bilinear(&src, HEATMAP, [2.5, -1.25], &mut out);
        let c = centroid(&out, HEATMAP).unwrap();
        assert!(distance(c, [12.5, 13.25]) < 0.05, "{c:?}");
    }

    #[test]
    fn translation_of_a_sparse_heatmap_equals_sampling_every_pixel() {
        // Box blobs (as the gaze service draws them), one at an edge, on zeros.
        let mut src = vec![0.0f32; HEATMAP * HEATMAP];
        for (x0, y0, v) in [(3, 4, 0.5f32), (20, 25, 1.0), (28, 0, 0.25)] {
            for y in y0..(y0 + 4).min(HEATMAP) {
                for x in x0..(x0 + 4).min(HEATMAP) {
                    src[y * HEATMAP + x] += v;
                }
            }
        }
        let sample = |x: i64, y: i64| -> f32 {
            let s = HEATMAP as i64;
            if (0..s).contains(&x) && (0..s).contains(&y) {
                src[(y * s + x) as usize]
            } else {
                0.0
            }
        };
        for offset in [
            [2.5, -1.25],
            [-3.75, 0.5],
            [0.0, 0.0],
            [-0.3, 7.9],
            [40.0, 1.0],
        ] {
            let mut out = vec![f32::NAN; HEATMAP * HEATMAP];
            translate_bilinear(&src, HEATMAP, offset, &mut out);
            let (fx, fy) = (offset[0] - offset[0].floor(), offset[1] - offset[1].floor());
            for (i, &got) in out.iter().enumerate() {
                let x = (i % HEATMAP) as i64 + offset[0].floor() as i64;
                let y = (i / HEATMAP) as i64 + offset[1].floor() as i64;
                let top = sample(x, y) * (1.0 - fx) + sample(x + 1, y) * fx;
                let bottom = sample(x, y + 1) * (1.0 - fx) + sample(x + 1, y + 1) * fx;
                let want = top * (1.0 - fy) + bottom * fy;
                assert!(
                    (got - want).abs() < 1e-6,
                    "{offset:?} px {i}: {got} != {want}"
                );
            }
        }
        let mut out = vec![f32::NAN; HEATMAP * HEATMAP];
        translate_bilinear(&vec![0.0; HEATMAP * HEATMAP], HEATMAP, [1.5, 1.5], &mut out);
        assert!(
            out.iter().all(|&v| v == 0.0),
            "an empty heatmap stays empty"
        );
    }
}
