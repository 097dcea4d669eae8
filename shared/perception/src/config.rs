//! `[models]`: ONNX Runtime, the estimator and the segmenter; `[history]`: the window.

use russ_core::validate::{Problems, Validate, key};
use russ_infer::{InferError, InferParams, Manifest, ModelEntry, ModelRole};
use russ_vision::ConfidenceParams;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelsSection {
    pub runtime: InferParams,
    /// The scan-line confidence map computed beside each segmentation.
    pub confidence: ConfidenceParams,
    /// How the estimator service turns history windows into attention. Default `heuristic`.
    pub estimator: EstimatorMode,
    /// Manifest name of the estimator model for `estimator = "model"`. Unset (default): the
    /// manifest's first estimator of `runtime.variant`.
    pub estimator_model: Option<String>,
    /// The non-learned estimator (`estimator = "heuristic"`, and the fallback of `model`).
    pub heuristic: HeuristicParams,
    /// Which network the segmenter service runs. Default `guided`.
    pub segmenter: SegmenterMode,
    /// Manifest name of the segmenter model. Unset (default): the manifest's first model of the
    /// mode's role (segmenter, or unet_baseline for `baseline`) and `runtime.variant`.
    pub segmenter_model: Option<String>,
    /// Which frame's attention map a mask is made with, in frames before the mask's own: 0, the
    /// same frame's (the estimator in series with the segmenter, as in the paper), or 1, the
    /// previous frame's (the estimator beside the critical path: its map is normally there when
    /// the frame arrives). Default 0. Either way each mask has one defined map, so a replay
    /// makes the same masks (`docs/ARCHITECTURE.md`, determinism).
    pub attention_lag_frames: u64,
    /// Longest time the segmenter waits, after a frame arrived, for the attention map that
    /// `attention_lag_frames` names before it uses the newest one it has (counted as stale),
    /// ms. Default 10: the estimator usually finishes within a few ms of its frame, and the
    /// wait is part of the frame-to-command budget.
    pub attention_wait_ms: u64,
    /// Frames between vessel maps: the `vessel-map` service segments every frame whose number
    /// is a multiple of this with an all-zero attention (every vessel), and the history's drift
    /// correction votes with those maps (`[history.drift_correction]`). 0: never (the service
    /// refuses to start). Default 3 (10 Hz at 30 fps). The service runs at low priority beside
    /// the frame-to-command path, so under load its maps come later, not the masks.
    pub vessel_map_every_frames: u64,
    /// How the segmenter picks the target vessel among the predicted components. Default
    /// `attention`.
    pub target: TargetRule,
    /// Intra-op threads of the estimator process's ONNX Runtime pool. Unset (default):
    /// `runtime.intra_threads`. Part of the CPU plan (`docs/ARCHITECTURE.md`, CPU plan).
    pub estimator_threads: Option<usize>,
    /// Intra-op threads of the segmenter process's pool. Unset (default): `runtime.intra_threads`.
    pub segmenter_threads: Option<usize>,
    /// Intra-op threads of the vessel-map process's pool. Unset (default): `runtime.intra_threads`.
    pub vessel_map_threads: Option<usize>,
}

/// Where the estimator's attention maps come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorMode {
    /// The learned intention estimator (ONNX); falls back to `heuristic`, with a warning, when
    /// the manifest has no such model or it cannot be loaded.
    Model,
    /// Dwell-time voting over the vessel instances of the mask history, weighted by the gaze
    /// history, with hysteresis (no learning).
    #[default]
    Heuristic,
}

/// Which segmentation network the segmenter runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmenterMode {
    /// The gaze-guided segmenter: image and attention heatmap.
    #[default]
    Guided,
    /// The image-only U-Net, for comparison; attention is ignored.
    Baseline,
}

/// How the target vessel is chosen among the connected components of the predicted mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetRule {
    /// The component holding the most attention mass; the largest when the attention map is
    /// empty (the segmenter was asked for every vessel).
    #[default]
    Attention,
    /// The largest component.
    Largest,
}

/// Parameters of the heuristic estimator. Pixel sizes are at the history resolution
/// (`sizes.history_size`).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeuristicParams {
    /// Newest frames of the window over which gaze dwell is accumulated, frames. Default 20
    /// (0.67 s at 30 fps): long enough to ignore a glance, short enough to follow a switch.
    pub dwell_frames: u32,
    /// A candidate replaces the current target only when its dwell exceeds the target's by
    /// this factor (hysteresis), ratio. Default 1.5.
    pub switch_ratio: f64,
    /// ... and does so in this many windows (frames) in a row: a glance wins a window only
    /// while it fills enough of the dwell window, a deliberate switch keeps winning. Default 16
    /// (0.53 s at 30 fps): in the closed loop 8 still let glances of 0.3-0.4 s switch the
    /// target for a few frames, 16 none on the demo's seeds (`models/README.md`).
    pub switch_confirm_windows: u32,
    /// Smallest share of the dwell window's gaze mass a candidate needs to become the target,
    /// fraction in [0, 1]. Default 0.2.
    pub min_dwell_fraction: f64,
    /// Gaze this far outside a vessel's bounding box still counts as dwell on it (gaze
    /// heatmaps are wider than the lumen, and the tracker is offset by calibration), px.
    /// Default 4 (2.5 mm at 64 px over 40 mm).
    pub capture_margin_px: u32,
    /// The previous target is recognised in the newest mask as the component whose centroid
    /// lies within this distance of the previous one, px. Default 6.
    pub track_radius_px: f64,
    /// Side of the box blur that turns the target's mask into a heatmap, px at 256 px (scaled
    /// to the history size like the gaze heatmap's kernel). Default 30: the paper's kernel, so
    /// the map resembles the pseudo heatmaps the segmenter was trained with.
    pub reference_kernel_px: u32,
}

impl Default for HeuristicParams {
    fn default() -> Self {
        HeuristicParams {
            dwell_frames: 20,
            switch_ratio: 1.5,
            switch_confirm_windows: 16,
            min_dwell_fraction: 0.2,
            capture_margin_px: 4,
            track_radius_px: 6.0,
            reference_kernel_px: 30,
        }
    }
}

impl Validate for HeuristicParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "dwell_frames"), self.dwell_frames, 1, 256);
        p.range(key(at, "switch_ratio"), self.switch_ratio, 1.0, 100.0);
        p.range(
            key(at, "switch_confirm_windows"),
            self.switch_confirm_windows,
            1,
            256,
        );
        p.range(
            key(at, "min_dwell_fraction"),
            self.min_dwell_fraction,
            0.0,
            1.0,
        );
        p.range(key(at, "capture_margin_px"), self.capture_margin_px, 0, 64);
        p.range(key(at, "track_radius_px"), self.track_radius_px, 0.0, 512.0);
        p.range(
            key(at, "reference_kernel_px"),
            self.reference_kernel_px,
            1,
            256,
        );
    }
}

/// Longest accepted `attention_wait_ms`: beyond a frame period the wait only adds latency.
const MAX_ATTENTION_WAIT_MS: u64 = 100;
/// Largest accepted `attention_lag_frames`: an older map no longer shows the current gaze.
const MAX_ATTENTION_LAG_FRAMES: u64 = 1;
/// Largest per-process thread count accepted: more than any machine this runs on has cores.
const MAX_PROCESS_THREADS: usize = 256;

impl ModelsSection {
    /// The manifest entry the segmenter loads: `segmenter_model` by name, else the manifest's
    /// model of the `segmenter` mode's role for `runtime.variant`.
    pub fn segmenter_entry<'m>(
        &self,
        manifest: &'m Manifest,
    ) -> Result<&'m ModelEntry, InferError> {
        match &self.segmenter_model {
            Some(name) => manifest.get(name),
            None => {
                let role = match self.segmenter {
                    SegmenterMode::Guided => ModelRole::Segmenter,
                    SegmenterMode::Baseline => ModelRole::UnetBaseline,
                };
                manifest.find(role, self.runtime.variant)
            }
        }
    }

    /// The runtime settings of the estimator process (its own thread count).
    pub fn estimator_runtime(&self) -> InferParams {
        self.runtime_with(self.estimator_threads)
    }

    /// The runtime settings of the segmenter process (its own thread count).
    pub fn segmenter_runtime(&self) -> InferParams {
        self.runtime_with(self.segmenter_threads)
    }

    /// The runtime settings of the vessel-map process (its own thread count).
    pub fn vessel_map_runtime(&self) -> InferParams {
        self.runtime_with(self.vessel_map_threads)
    }

    fn runtime_with(&self, threads: Option<usize>) -> InferParams {
        InferParams {
            intra_threads: threads.unwrap_or(self.runtime.intra_threads),
            ..self.runtime.clone()
        }
    }

    /// The manifest entry the estimator loads with `estimator = "model"`: `estimator_model` by
    /// name, else the manifest's estimator for `runtime.variant`.
    pub fn estimator_entry<'m>(
        &self,
        manifest: &'m Manifest,
    ) -> Result<&'m ModelEntry, InferError> {
        match &self.estimator_model {
            Some(name) => manifest.get(name),
            None => manifest.find(ModelRole::Estimator, self.runtime.variant),
        }
    }

    /// Every entry a system with this config loads, with the service that loads it.
    pub fn configured_entries<'m>(
        &self,
        manifest: &'m Manifest,
    ) -> Result<Vec<(&'static str, &'m ModelEntry)>, InferError> {
        let mut entries = vec![("segmenter", self.segmenter_entry(manifest)?)];
        if self.estimator == EstimatorMode::Model {
            entries.push(("estimator", self.estimator_entry(manifest)?));
        }
        Ok(entries)
    }
}

impl Validate for ModelsSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.runtime.validate(&key(at, "runtime"), p);
        self.confidence.validate(&key(at, "confidence"), p);
        self.heuristic.validate(&key(at, "heuristic"), p);
        for (name, model) in [
            ("estimator_model", &self.estimator_model),
            ("segmenter_model", &self.segmenter_model),
        ] {
            if model.as_deref() == Some("") {
                p.push(
                    key(at, name),
                    "\"\"",
                    "a model name from the manifest, or the key left out",
                );
            }
        }
        for (name, threads) in [
            ("estimator_threads", self.estimator_threads),
            ("segmenter_threads", self.segmenter_threads),
            ("vessel_map_threads", self.vessel_map_threads),
        ] {
            if let Some(n) = threads {
                p.range(key(at, name), n, 1, MAX_PROCESS_THREADS);
            }
        }
        p.range(
            key(at, "attention_lag_frames"),
            self.attention_lag_frames,
            0,
            MAX_ATTENTION_LAG_FRAMES,
        );
        p.range(
            key(at, "attention_wait_ms"),
            self.attention_wait_ms,
            0,
            MAX_ATTENTION_WAIT_MS,
        );
        p.range(
            key(at, "vessel_map_every_frames"),
            self.vessel_map_every_frames,
            0,
            MAX_VESSEL_MAP_EVERY_FRAMES,
        );
    }
}

/// Rarest accepted vessel map: beyond about 10 s apart the maps vote too seldom to follow a
/// drifting calibration.
const MAX_VESSEL_MAP_EVERY_FRAMES: u64 = 300;

impl Default for ModelsSection {
    fn default() -> Self {
        ModelsSection {
            runtime: InferParams::default(),
            confidence: ConfidenceParams::default(),
            estimator: EstimatorMode::default(),
            estimator_model: None,
            heuristic: HeuristicParams::default(),
            segmenter: SegmenterMode::default(),
            segmenter_model: None,
            attention_lag_frames: 0,
            attention_wait_ms: 10,
            vessel_map_every_frames: 3,
            target: TargetRule::default(),
            estimator_threads: None,
            segmenter_threads: None,
            vessel_map_threads: None,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistorySection {
    /// Oldest mask, in frames before a gaze heatmap, that still counts as that frame's feedback;
    /// an older one (the segmenter stopped) is a missing mask, an all-zero frame. Default 3
    /// (normally the mask of the previous frame is there; two more frames of slack).
    pub max_mask_lag_frames: u64,
    /// Longest time a heatmap waits for the previous frame's mask before its window takes the
    /// newest older one there is (counted as `late_masks`), ms. Default 10: that mask is
    /// normally out before the next frame's heatmap, and with it every window has one defined
    /// content, so a replay makes the same windows (`docs/ARCHITECTURE.md`, determinism).
    pub mask_wait_ms: u64,
    /// The online correction of the tracker's calibration error
    /// ([`crate::drift::GazeDriftCorrector`]); it votes with the vessel maps the segmenter
    /// makes every `models.vessel_map_every_frames`.
    pub drift_correction: DriftCorrectionParams,
}

impl Default for HistorySection {
    fn default() -> Self {
        HistorySection {
            max_mask_lag_frames: 3,
            mask_wait_ms: 10,
            drift_correction: DriftCorrectionParams::default(),
        }
    }
}

/// `[history.drift_correction]`: see [`crate::drift`]. Distances are px of the gaze heatmap
/// (`sizes.history_size`; 0.6 mm at 64 px of the simulated 38 x 40 mm image).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriftCorrectionParams {
    /// Correct the gaze at all. Default true (with no vessel maps it never moves the gaze).
    pub enabled: bool,
    /// Largest offset corrected, px. Default 9 (5.4 mm in the simulated image, about 2.3
    /// degrees on the simulated screen: beyond any calibration worth keeping, and under half
    /// the distance between two vessels).
    pub max_offset_px: f32,
    /// Frames over which old votes fade to 1/e. Default 600 (20 s at 30 fps: a calibration
    /// error drifts over minutes, and a scan's scene changes within seconds).
    pub memory_frames: u32,
    /// Fixation frames that must have voted before the first correction, unless
    /// `confirm_fixations` confirmed it sooner. Default 30 (about 3 s of vessel maps every 3rd
    /// frame). A correction from a few fixations can be wrong, and a wrong one moves the gaze
    /// onto another vessel: started after 5 unconfirmed ones, a noisy tracker's deep-vessel
    /// Dice fell from 0.899 to 0.825 (models/README.md, Evaluation).
    pub min_fixations: u32,
    /// A correction starts before `min_fixations` once the votes' peak has predicted where
    /// this many fixations in a row landed (each new fixation, moved by minus the peak found
    /// without it, lands within 1.5 mm of a vessel of its map), at least one of them at a place
    /// `confirm_distance_px` away from where that run began. Default 3; 0: only
    /// `min_fixations` starts it.
    pub confirm_fixations: u32,
    /// See `confirm_fixations`, px. Default 3 (1.8 mm: beyond a fixation's jitter).
    pub confirm_distance_px: f32,
    /// Largest move of the gaze centroid from one frame to the next that is still a fixation,
    /// px. Default 1.5 (a saccade moves it by several px a frame).
    pub max_step_px: f32,
    /// Radius of the window that finds the centre of the votes' peak, px. Default 6 (3.6 mm):
    /// one vessel's votes spread over its radius plus twice the landing points' spread, and a
    /// narrower window stops off that blob's centre, by 1-2 px with a noisy tracker. Vessels
    /// whose offsets lie closer than this (two vessels 3.6 mm apart) are taken as one, their
    /// offsets averaged (docs/ARCHITECTURE.md, Gaze drift correction).
    pub peak_window_px: f32,
    /// A window's gaze is moved by the offset found with the vessel maps of frames at least
    /// this many before its own. Default 6 (200 ms at 30 fps): time for the low-priority
    /// vessel-map service to make a map, so that which maps a window's offset includes does
    /// not depend on how fast that service ran (docs/ARCHITECTURE.md, Determinism).
    pub map_lag_frames: u64,
    /// Longest time the history waits, before a window, for the vessel map `map_lag_frames`
    /// ago, ms (one that does not come is counted as late, and while maps stay late no window
    /// waits). Default 10.
    pub map_wait_ms: u64,
}

impl Default for DriftCorrectionParams {
    fn default() -> Self {
        DriftCorrectionParams {
            enabled: true,
            max_offset_px: 9.0,
            memory_frames: 600,
            min_fixations: 30,
            confirm_fixations: 3,
            confirm_distance_px: 3.0,
            max_step_px: 1.5,
            peak_window_px: 6.0,
            map_lag_frames: 6,
            map_wait_ms: 10,
        }
    }
}

/// Largest accepted `map_lag_frames`: a map later than that no longer finds its frame's
/// fixation (`russ_perception::drift` remembers 30 frames), so it could never vote.
const MAX_MAP_LAG_FRAMES: u64 = 24;
/// Longest accepted `map_wait_ms`, as for the other waits: beyond a few frame periods the wait
/// only holds the estimator's input back.
const MAX_MAP_WAIT_MS: u64 = 100;

impl Validate for DriftCorrectionParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "max_offset_px"), self.max_offset_px, 0.5, 32.0);
        p.range(key(at, "memory_frames"), self.memory_frames, 1, 100_000);
        p.range(key(at, "min_fixations"), self.min_fixations, 1, 100_000);
        p.range(
            key(at, "confirm_fixations"),
            self.confirm_fixations,
            0,
            100_000,
        );
        p.range(
            key(at, "confirm_distance_px"),
            self.confirm_distance_px,
            0.0,
            32.0,
        );
        p.range(key(at, "max_step_px"), self.max_step_px, 0.1, 16.0);
        p.range(
            key(at, "peak_window_px"),
            self.peak_window_px,
            0.5,
            self.max_offset_px.max(0.5),
        );
        p.range(
            key(at, "map_lag_frames"),
            self.map_lag_frames,
            0,
            MAX_MAP_LAG_FRAMES,
        );
        p.range(key(at, "map_wait_ms"), self.map_wait_ms, 0, MAX_MAP_WAIT_MS);
    }
}

impl Validate for HistorySection {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(
            key(at, "max_mask_lag_frames"),
            self.max_mask_lag_frames,
            1,
            256,
        );
        p.range(
            key(at, "mask_wait_ms"),
            self.mask_wait_ms,
            0,
            MAX_MASK_WAIT_MS,
        );
        self.drift_correction
            .validate(&key(at, "drift_correction"), p);
    }
}

/// Longest accepted `mask_wait_ms`: beyond a frame period the wait only delays the window.
const MAX_MASK_WAIT_MS: u64 = 100;

/// The sections the estimator and the segmenter services read: `[models]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub struct ModelsConfig {
    pub models: ModelsSection,
}

impl Validate for ModelsConfig {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.models.validate(&key(at, "models"), p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_heuristic() {
        let section = ModelsSection::default();
        let mut p = Problems::default();
        section.validate("models", &mut p);
        assert!(p.is_empty(), "{p:?}");
        assert_eq!(section.estimator, EstimatorMode::Heuristic);
        assert_eq!(section.segmenter, SegmenterMode::Guided);
    }

    #[test]
    fn parses_modes_and_reports_bad_values_by_key() {
        let section: ModelsSection = toml::from_str(
            "estimator = \"model\"\nsegmenter = \"baseline\"\ntarget = \"largest\"\n\
             segmenter_model = \"\"\nattention_wait_ms = 500\n\
             [heuristic]\nswitch_ratio = 0.5\ndwell_frames = 0",
        )
        .unwrap();
        assert_eq!(section.estimator, EstimatorMode::Model);
        assert_eq!(section.segmenter, SegmenterMode::Baseline);
        assert_eq!(section.target, TargetRule::Largest);
        let mut p = Problems::default();
        section.validate("models", &mut p);
        let keys: Vec<&str> = p.0.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "models.heuristic.dwell_frames",
                "models.heuristic.switch_ratio",
                "models.segmenter_model",
                "models.attention_wait_ms"
            ]
        );
    }

    #[test]
    fn unknown_modes_and_keys_are_rejected() {
        assert!(toml::from_str::<ModelsSection>("estimator = \"oracle\"").is_err());
        assert!(toml::from_str::<ModelsSection>("[heuristic]\ndwell = 3").is_err());
    }
}
