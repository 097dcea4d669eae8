//! The models of the evaluation, run through the services' own code: the segmenter service's
//! [`Segmenter`] (resize, network, threshold), the estimator service's [`AttentionEstimator`]
//! (learned or heuristic) fed by the history service's [`WindowAssembler`], and the pseudo
//! heatmaps of `russ-vision`.

use super::EvalError;
use super::data::{RealFrame, SimSweep};
use russ_infer::{Manifest, Model, ModelEntry, ModelRole, Runtime, Variant};
use russ_perception::SegmenterMode;
use russ_perception::drift::{GazeDriftCorrector, vessel_map_due};
use russ_perception::estimator::{
    AttentionEstimator, EstimatorSizes, HeuristicEstimator, ModelEstimator,
};
use russ_perception::history::{WindowAssembler, WindowSizes};
use russ_perception::segmenter::Segmenter;
use russ_system::SystemConfig;
use russ_vision::heatmap::{REFERENCE_SIDE_PX, scaled_kernel_px};
use russ_vision::pseudo::seeded_rng;
use russ_vision::{HeatmapParams, PseudoHeatmapGenerator, PseudoHeatmapParams, resize_bilinear};

/// Points per pseudo heatmap: the training code's `POINTS` (russ_models/heatmap.py), so the
/// segmenter is scored with the guidance it was trained on (russ-vision's default is 20).
const TRAINING_PSEUDO_POINTS: usize = 50;

/// Pixel spacing handed to the segmenter for real frames, mm. usgra-seg does not give one; the
/// segmenter only uses it for the confidence map and the target's size in mm, which the
/// evaluation does not read.
const REAL_NOMINAL_SPACING_MM: [f32; 2] = [0.3, 0.3];

/// How the replay takes the tracker's calibration offset off the gaze (`--drift-correction`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DriftMode {
    /// Learned from fixations and vessel maps, as the history does live
    /// (`[history.drift_correction]`).
    Online,
    /// Each recording's gaze moved by its operator's true offset: a correction without error,
    /// so that what is left is the estimator's.
    Known,
    /// Not corrected.
    Off,
}

/// Name, trained flag and validation Dice of a model, for the reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ModelInfo {
    pub name: String,
    pub trained: bool,
    pub validation_dice: Option<f64>,
}

impl From<&ModelEntry> for ModelInfo {
    fn from(entry: &ModelEntry) -> Self {
        ModelInfo {
            name: entry.name.clone(),
            trained: entry.trained,
            validation_dice: entry.validation_dice,
        }
    }
}

/// The runtime, the manifest and the chosen entries.
pub struct Models {
    runtime: Runtime,
    manifest: Manifest,
    config: SystemConfig,
    segmenter: ModelEntry,
    unet: ModelEntry,
    estimator: ModelEntry,
    /// Side of the segmenter's input and output, px.
    pub seg_side: usize,
    pub estimator_sizes: EstimatorSizes,
}

/// The square side of a `[1, 1, s, s]` tensor.
fn square_side(entry: &ModelEntry, shape: &[usize]) -> Result<usize, EvalError> {
    match shape {
        [1, 1, h, w] if h == w => Ok(*h),
        [1, 1, _, h, w] if h == w => Ok(*h),
        _ => Err(EvalError::Model(format!(
            "model `{}` has a tensor of shape {shape:?}, the evaluation needs [1, 1, s, s] \
             or [1, 1, T, s, s]",
            entry.name
        ))),
    }
}

impl Models {
    /// Looks up the variant's segmenter, U-Net baseline and estimator in the manifest of
    /// `config.models.runtime` and starts ONNX Runtime.
    pub fn open(config: &SystemConfig, variant: Variant) -> Result<Self, EvalError> {
        let params = &config.models.runtime;
        let runtime = Runtime::init(params)?;
        let manifest = Manifest::load(&params.manifest)?;
        let segmenter = manifest.find(ModelRole::Segmenter, variant)?.clone();
        let unet = manifest.find(ModelRole::UnetBaseline, variant)?.clone();
        let estimator = manifest.find(ModelRole::Estimator, variant)?.clone();
        let seg_side = square_side(&segmenter, &segmenter.inputs[0].shape)?;
        let history = &estimator.inputs[0].shape;
        let estimator_sizes = EstimatorSizes {
            frames: history.get(2).copied().unwrap_or(0),
            side: square_side(&estimator, history)?,
            out_side: seg_side,
        };
        Ok(Models {
            runtime,
            manifest,
            config: config.clone(),
            segmenter,
            unet,
            estimator,
            seg_side,
            estimator_sizes,
        })
    }

    pub fn info(&self) -> [(&'static str, ModelInfo); 3] {
        [
            ("segmenter", (&self.segmenter).into()),
            ("unet_baseline", (&self.unet).into()),
            ("estimator", (&self.estimator).into()),
        ]
    }

    /// The segmenter service's [`Segmenter`] for frames of `frame_hw` px: gaze-guided, or the
    /// image-only U-Net for [`SegmenterMode::Baseline`].
    pub fn segmenter(
        &self,
        mode: SegmenterMode,
        frame_hw: [usize; 2],
    ) -> Result<Segmenter, EvalError> {
        let entry = match mode {
            SegmenterMode::Guided => &self.segmenter,
            SegmenterMode::Baseline => &self.unet,
        };
        let model = Model::from_entry(&self.runtime, &self.manifest, entry)?;
        Ok(Segmenter::new(
            model,
            mode,
            self.config.models.target,
            self.seg_side,
            frame_hw,
            &self.config.models.confidence,
        )?)
    }

    /// The learned estimator, as the estimator service runs it.
    pub fn learned_estimator(&self) -> Result<AttentionEstimator, EvalError> {
        let model = Model::from_entry(&self.runtime, &self.manifest, &self.estimator)?;
        Ok(AttentionEstimator::Model(Box::new(ModelEstimator::new(
            model,
            self.estimator_sizes,
        )?)))
    }

    /// The dwell-time heuristic with the config's `[models.heuristic]`.
    pub fn heuristic_estimator(&self) -> Result<AttentionEstimator, EvalError> {
        let s = self.estimator_sizes;
        Ok(AttentionEstimator::Heuristic(Box::new(
            HeuristicEstimator::new(s.frames, s.side, s.out_side, &self.config.models.heuristic)
                .map_err(russ_perception::estimator::EstimatorError::from)?,
        )))
    }

    /// The history service's window assembler for the estimator's sizes.
    pub fn drift_corrector(&self) -> Result<GazeDriftCorrector, EvalError> {
        let side = self.estimator_sizes.side;
        Ok(GazeDriftCorrector::new(
            &self.config.history.drift_correction,
            side,
            scaled_kernel_px(self.config.gaze.reference_kernel_px, side),
            self.seg_side,
        )?)
    }

    /// The drift correction as the replay runs it in `mode`, for the reports.
    pub fn drift_description(&self, mode: DriftMode) -> String {
        let d = &self.config.history.drift_correction;
        let every = self.config.models.vessel_map_every_frames;
        match mode {
            DriftMode::Known => "known (each recording's gaze moved by its operator's true \
                                 calibration offset)"
                .into(),
            DriftMode::Off => "off".into(),
            DriftMode::Online if !d.enabled || every == 0 => "off".into(),
            DriftMode::Online => format!(
                "on (a vessel map every {every} frame(s), in force {} frame(s) after its frame, \
                 {} voting fixation frames before the first correction or {} predicted ones, \
                 one {} px from the first, offsets up to {} px)",
                d.map_lag_frames,
                d.min_fixations,
                d.confirm_fixations,
                d.confirm_distance_px,
                d.max_offset_px
            ),
        }
    }

    /// Frames between the vessel maps (`models.vessel_map_every_frames`; 0: none).
    pub fn vessel_map_every_frames(&self) -> u64 {
        self.config.models.vessel_map_every_frames
    }

    pub fn window_assembler(&self) -> Result<WindowAssembler, EvalError> {
        let s = self.estimator_sizes;
        Ok(WindowAssembler::new(WindowSizes {
            frames: s.frames,
            side_px: s.side,
            mask_side_px: self.seg_side,
            max_mask_lag_frames: self.config.history.max_mask_lag_frames,
        })?)
    }
}

/// A stateless seed mixer (SplitMix64 finaliser): one fixed seed per sample, independent of
/// which other samples are evaluated.
pub fn sample_seed(parts: &[u64]) -> u64 {
    parts.iter().fold(0x9e37_79b9_7f4a_7c15u64, |acc, &p| {
        let mut z = acc ^ p.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    })
}

/// Pseudo heatmaps as the segmenter was trained with them: drawn at the paper's 256 x 256
/// (eqs. 1-2, [`TRAINING_PSEUDO_POINTS`] points) and resized bilinearly to the segmenter's side
/// (a 2x2 mean for 256 -> 128, the training code's average pooling).
pub struct PseudoHeatmaps {
    generator: PseudoHeatmapGenerator,
    full: Vec<f32>,
    seg_side: usize,
}

impl PseudoHeatmaps {
    pub fn new(seg_side: usize) -> Result<Self, EvalError> {
        let side = REFERENCE_SIDE_PX;
        let heatmap = HeatmapParams {
            height_px: side,
            width_px: side,
            ..HeatmapParams::default()
        };
        let params = PseudoHeatmapParams {
            points: TRAINING_PSEUDO_POINTS,
            ..PseudoHeatmapParams::default()
        };
        Ok(PseudoHeatmaps {
            generator: PseudoHeatmapGenerator::new(&heatmap, &params)?,
            full: vec![0.0; side * side],
            seg_side,
        })
    }

    /// Draws the map of the vessel `mask` (`seg_side^2`, its label centre is the mask's
    /// centroid) with the sample's `seed` into `out` (`seg_side^2`).
    pub fn draw(&mut self, mask: &[u8], seed: u64, out: &mut [f32]) -> Result<(), EvalError> {
        let side = self.seg_side;
        let (mut n, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
        for (i, _) in mask.iter().enumerate().filter(|&(_, &m)| m != 0) {
            n += 1.0;
            sx += (i % side) as f64 + 0.5;
            sy += (i / side) as f64 + 0.5;
        }
        if n == 0.0 {
            out.fill(0.0);
            return Ok(());
        }
        let scale = REFERENCE_SIDE_PX as f64 / side as f64;
        let centre = [sx / n * scale, sy / n * scale];
        self.generator
            .generate(&mut seeded_rng(seed), centre, &mut self.full)?;
        let full = [REFERENCE_SIDE_PX; 2];
        resize_bilinear(&self.full, full, out, [side, side])?;
        Ok(())
    }
}

/// Runs `segmenter` on a real frame (already at the segmenter's size).
pub fn segment_real(
    segmenter: &mut Segmenter,
    frame: &RealFrame,
    attention: Option<&[f32]>,
    mask: &mut [u8],
) -> Result<(), EvalError> {
    segmenter.segment(&frame.image, REAL_NOMINAL_SPACING_MM, attention, mask)?;
    Ok(())
}

/// The raw gaze heatmap of recording `r`, frame `t` as f32 in `[0, 1]` at `side` px (resized
/// bilinearly when the dataset's heatmaps have another size).
pub fn gaze_heatmap(
    sweep: &SimSweep,
    r: usize,
    t: usize,
    side: usize,
    scratch: &mut Vec<f32>,
    out: &mut [f32],
) -> Result<(), EvalError> {
    let gaze = sweep
        .gaze
        .as_ref()
        .expect("caller checked the gaze recordings");
    let stored = gaze.heatmaps.slice(ndarray::s![r, t, .., ..]);
    let s = stored.shape()[0];
    if s == side {
        for (o, &v) in out.iter_mut().zip(stored.iter()) {
            *o = f32::from(v) / 255.0;
        }
    } else {
        scratch.clear();
        scratch.extend(stored.iter().map(|&v| f32::from(v) / 255.0));
        resize_bilinear(scratch.as_slice(), [s, s], out, [side, side])?;
    }
    Ok(())
}

/// Replays recording `r` of `sweep` through time as the live system does: for each frame `t`
/// the gaze heatmap of `t` and the newest earlier mask go into the history window (its gaze
/// moved by the drift correction's offset), the estimator turns the window into attention, the
/// segmenter segments frame `t` with it and its mask is fed back. `on_frame(t, attention, mask)`
/// sees every scored frame (all but those of the contact phase), with the attention the
/// segmenter used. Every `models.vessel_map_every_frames` the segmenter also segments the frame
/// with no attention, as the vessel-map service does, and the drift correction votes with that
/// map (in force `map_lag_frames` later, as in the history).
///
/// With an attention lag of `k` frames the segmenter segments a frame with the attention of
/// the frame shown `k` before it (all zeros before that), as the live segmenter does with
/// `models.attention_lag_frames = k`.
pub struct Replay {
    /// An empty assembler, copied at the start of every recording.
    empty: WindowAssembler,
    assembler: WindowAssembler,
    /// A fresh corrector, copied at the start of every recording.
    empty_drift: GazeDriftCorrector,
    drift: GazeDriftCorrector,
    vessel_map_every_frames: u64,
    vessel_map: Vec<u8>,
    window: Vec<f32>,
    gaze: Vec<f32>,
    gaze_scratch: Vec<f32>,
    /// The attention of the last `lag + 1` frames, frame `t` at `t % (lag + 1)`.
    attention: Vec<Vec<f32>>,
    /// All zeros: the attention before the first lagged map exists.
    no_attention: Vec<f32>,
    mask: Vec<u8>,
    history_side: usize,
    /// Seconds of contact phase replayed before each recording.
    contact_s: f64,
    drift_mode: DriftMode,
    /// The correction in force at each scored frame of the last recording, heatmap px.
    offsets_px: Vec<[f32; 2]>,
}

impl Replay {
    pub fn new(
        models: &Models,
        attention_lag_frames: usize,
        contact_s: f64,
        drift_mode: DriftMode,
    ) -> Result<Self, EvalError> {
        let assembler = models.window_assembler()?;
        let s = models.estimator_sizes;
        let map_len = models.seg_side * models.seg_side;
        let drift = models.drift_corrector()?;
        Ok(Replay {
            window: vec![0.0; assembler.window_len()],
            empty: assembler.clone(),
            assembler,
            empty_drift: drift.clone(),
            drift,
            vessel_map_every_frames: models.vessel_map_every_frames(),
            vessel_map: vec![0; map_len],
            gaze: vec![0.0; s.side * s.side],
            gaze_scratch: Vec::new(),
            attention: vec![vec![0.0; map_len]; attention_lag_frames + 1],
            no_attention: vec![0.0; map_len],
            mask: vec![0; models.seg_side * models.seg_side],
            history_side: s.side,
            contact_s,
            drift_mode,
            offsets_px: Vec::new(),
        })
    }

    /// See the type's doc. The window and the drift correction start empty for every
    /// recording; the frames of its first `contact_s` seconds are replayed first, for the
    /// contact phase, and `on_frame` sees only the frames after them ([`replay_frames`]).
    pub fn run(
        &mut self,
        sweep: &SimSweep,
        r: usize,
        spacing_mm: [f32; 2],
        estimator: &mut AttentionEstimator,
        segmenter: &mut Segmenter,
        mut on_frame: impl FnMut(usize, &[f32], &[u8]),
    ) -> Result<(), EvalError> {
        self.assembler.clone_from(&self.empty);
        self.drift.clone_from(&self.empty_drift);
        match self.drift_mode {
            DriftMode::Online => {}
            DriftMode::Known => {
                self.drift
                    .fix_offset(known_offset_px(sweep, r, spacing_mm, self.history_side)?)
            }
            DriftMode::Off => self.drift.fix_offset([0.0; 2]),
        }
        self.offsets_px.clear();
        self.offsets_px.resize(sweep.len(), [0.0; 2]);
        let contact_frames = sweep.frames_within(self.contact_s);
        for (seq, t, scored) in replay_frames(contact_frames, sweep.len()) {
            gaze_heatmap(
                sweep,
                r,
                t,
                self.history_side,
                &mut self.gaze_scratch,
                &mut self.gaze,
            )?;
            self.drift.observe_gaze(seq, &self.gaze)?;
            self.assembler.add_heatmap(seq, &self.gaze)?;
            self.assembler.write_window(&mut self.window)?;
            let gaze_frames = self.window.len() / 2;
            self.drift
                .correct_frames(seq, &mut self.window[..gaze_frames])?;
            let ring = self.attention.len() as u64;
            estimator.estimate(&self.window, &mut self.attention[(seq % ring) as usize])?;
            let attention = match seq.checked_sub(ring - 1) {
                Some(source) => &self.attention[(source % ring) as usize],
                None => &self.no_attention,
            };
            let frame = sweep
                .frames
                .slice(ndarray::s![t, .., ..])
                .to_slice()
                .expect("standard layout");
            segmenter.segment(frame, spacing_mm, Some(attention), &mut self.mask)?;
            self.assembler.add_mask(seq, &self.mask)?;
            if scored {
                self.offsets_px[t] = self.drift.offset_px();
                on_frame(t, attention, &self.mask);
            }
            if self.drift_mode == DriftMode::Online
                && vessel_map_due(seq, self.vessel_map_every_frames)
            {
                segmenter.segment(frame, spacing_mm, None, &mut self.vessel_map)?;
                self.drift.observe_vessels(seq, &self.vessel_map)?;
            }
        }
        Ok(())
    }

    /// The drift correction in force at each frame of the recording last run (heatmap px,
    /// `[x, y]`; zero where none was).
    pub fn offsets_px(&self) -> &[[f32; 2]] {
        &self.offsets_px
    }
}

/// Recording `r`'s calibration offset in px of the history's `side` px heatmaps, which span the
/// frame as the recorder's do: mm over the frame's spacing (`[lateral, axial]` mm per px) is
/// frame px, scaled by `side` over the frame's width and height.
pub fn known_offset_px(
    sweep: &SimSweep,
    r: usize,
    spacing_mm: [f32; 2],
    side: usize,
) -> Result<[f32; 2], EvalError> {
    let offset_mm = sweep
        .gaze
        .as_ref()
        .and_then(|g| g.calibration_offset_mm.get(r))
        .ok_or_else(|| {
            EvalError::Args(format!(
                "v{:03}/s{:02}: no calibration offset of recording {r}",
                sweep.volunteer, sweep.sweep
            ))
        })?;
    let [h, w] = [sweep.frames.shape()[1], sweep.frames.shape()[2]];
    Ok([
        (offset_mm[0] / f64::from(spacing_mm[0]) * side as f64 / w as f64) as f32,
        (offset_mm[1] / f64::from(spacing_mm[1]) * side as f64 / h as f64) as f32,
    ])
}

/// The frames a replay of a recording of `n` frames shows, in order, as `(seq, t, scored)`:
/// its first `contact` frames (at most `n`) for the contact phase, unscored, then all of them
/// from the start, scored. `seq` counts the frames shown, as the grabber's sequence numbers do.
pub fn replay_frames(contact: usize, n: usize) -> impl Iterator<Item = (u64, usize, bool)> {
    (0..contact.min(n))
        .map(|t| (t, false))
        .chain((0..n).map(|t| (t, true)))
        .enumerate()
        .map(|(seq, (t, scored))| (seq as u64, t, scored))
}

/// The order recordings are taken in when only some are evaluated: switching ones first (odd
/// `r`), alternating between the two start vessels (`r < R/2` start on vessel 1), so that two
/// recordings already hold both start vessels and a deliberate switch each.
pub fn recording_order(recordings: usize) -> Vec<usize> {
    let half = recordings / 2;
    let mut order = Vec::with_capacity(recordings);
    for k in (1..half).step_by(2).chain((0..half).step_by(2)) {
        order.push(k);
        order.push(half + k);
    }
    // An odd count leaves the last recording.
    order.extend(2 * half..recordings);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replay_shows_the_contact_frames_unscored_then_the_whole_recording_scored() {
        let shown: Vec<_> = replay_frames(2, 4).collect();
        assert_eq!(
            shown,
            [
                (0, 0, false),
                (1, 1, false),
                (2, 0, true),
                (3, 1, true),
                (4, 2, true),
                (5, 3, true)
            ]
        );
        assert_eq!(replay_frames(0, 3).filter(|f| !f.2).count(), 0);
        assert_eq!(replay_frames(9, 3).filter(|f| !f.2).count(), 3);
    }

    #[test]
    fn recording_order_interleaves_start_vessels_and_puts_switches_first() {
        assert_eq!(recording_order(8), vec![1, 5, 3, 7, 0, 4, 2, 6]);
        assert_eq!(recording_order(2), vec![0, 1]);
        assert_eq!(recording_order(3), vec![0, 1, 2]);
        let mut all = recording_order(10);
        all.sort();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn a_known_offset_is_the_operators_millimetres_in_pixels_of_the_history() {
        use super::super::data::GazeRecordings;
        use ndarray::{Array1, Array2, Array3, Array4};
        // 38 x 40 mm imaged on 256 x 200 px, a 64 px history.
        let sweep = SimSweep {
            volunteer: 6,
            sweep: 0,
            frames: Array3::zeros((1, 200, 256)),
            masks: Array4::zeros((1, 1, 8, 8)),
            vessel_ids: vec![1],
            times_s: Array1::zeros(1),
            gaze: Some(GazeRecordings {
                intention: Array2::zeros((2, 1)),
                target: Array2::zeros((2, 1)),
                heatmaps: Array4::zeros((2, 1, 64, 64)),
                calibration_offset_mm: vec![[1.2, -0.8], [0.0, 2.5]],
            }),
        };
        let spacing = [38.0 / 256.0, 40.0 / 200.0];
        let got = known_offset_px(&sweep, 0, spacing, 64).unwrap();
        let want = [1.2 / 38.0 * 64.0, -0.8 / 40.0 * 64.0];
        assert!(
            (got[0] - want[0]).abs() < 1e-4 && (got[1] - want[1]).abs() < 1e-4,
            "{got:?} != {want:?}"
        );
        let got = known_offset_px(&sweep, 1, spacing, 64).unwrap();
        assert!(got[0] == 0.0 && (got[1] - 4.0).abs() < 1e-4, "{got:?}");
        let e = known_offset_px(&sweep, 2, spacing, 64).unwrap_err();
        assert!(e.to_string().contains("of recording 2"), "{e}");
    }

    #[test]
    fn sample_seeds_differ_per_sample_and_repeat() {
        assert_eq!(sample_seed(&[1, 2, 3]), sample_seed(&[1, 2, 3]));
        assert_ne!(sample_seed(&[1, 2, 3]), sample_seed(&[1, 3, 2]));
        assert_ne!(sample_seed(&[0]), sample_seed(&[0, 0]));
    }
}
