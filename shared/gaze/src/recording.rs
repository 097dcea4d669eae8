//! Simulated gaze recordings of the simulated dataset's sweeps (format:
//! `shared/sim/DATASET.md`, "Gaze recordings").
//!
//! Per sweep, `R` recordings of the [`OperatorModel`] watching the sweep's frames: recording
//! `r < R/2` starts intending vessel 1, `r >= R/2` vessel 2, and odd `r` switch once to the
//! other vessel at a random time in the middle third of the sweep (the paper used 16
//! recordings per sweep, half for each vessel). The operator sees only the vessels in view in
//! each frame (the renderer's truth). Each frame's raw gaze heatmap is rendered by the same
//! [`GazeHeatmapper`] the live gaze service uses, from the valid samples of the frame's
//! interval `(t[k-1], t[k]]` (the first frame: the sample at `t = 0`), scaled from frame pixels
//! to the heatmap exactly as the service scales them.
//!
//! Every recording draws from its own ChaCha8 stream of the dataset seed, keyed by (volunteer,
//! sweep, recording), so the files are byte-identical for the same arguments and adding
//! recordings does not change the existing ones.

use crate::operator::{
    FrameGeometry, IntentionSwitch, OperatorModel, OperatorParams, VisibleVessel,
};
use crate::population::{OperatorHabits, OperatorPopulation};
use crate::{GazeParamsError, SimulatedGaze};
use ndarray::{Array2, Array3, Array4, ArrayView2, ArrayView3, ArrayView4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_sim::SimError;
use russ_sim::dataset::{
    DatasetIndex, DatasetOptions, DatasetProgress, RenderedSweep, SweepRecord, write_index,
    write_sweeps,
};
use russ_vision::heatmap::scaled_kernel_px;
use russ_vision::{GazeHeatmapper, HeatmapParams, VisionError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Keys of the recording files in a sweep record's `extra_files`.
pub const SAMPLES_KEY: &str = "gaze_samples";
pub const INTENTION_KEY: &str = "gaze_intention";
pub const TARGET_KEY: &str = "gaze_target";
pub const HEATMAPS_KEY: &str = "gaze_heatmaps";

/// Recordings per sweep by default (the paper's 16, half for each vessel).
pub const DEFAULT_RECORDINGS_PER_SWEEP: usize = 16;

/// Values per tracker sample in `gaze_samples.npy`: `t_s, x_px, y_px, valid`.
pub const SAMPLE_FIELDS: usize = 4;

/// High bit of the ChaCha stream of a recording: the volunteers' streams are small numbers.
const GAZE_STREAM: u64 = 1 << 63;
/// Next bit: the stream a recording's habits are drawn from, apart from its schedule's, so
/// that a population dataset keeps the schedules and seeds of the single-operator one.
const HABITS_STREAM: u64 = 1 << 62;

/// Largest heatmap side, px.
const MAX_HEATMAP_PX: usize = 1024;

/// Why gaze recordings could not be made, read or plotted.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Operator(#[from] GazeParamsError),
    #[error(transparent)]
    Heatmap(#[from] VisionError),
    /// An NPY array could not be read or written.
    #[error("{path}: NPY: {reason}")]
    Npy { path: PathBuf, reason: String },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The dataset lacks what was asked for, or its arrays disagree.
    #[error("{0}")]
    Dataset(String),
}

/// What recordings to make per sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingParams {
    /// Recordings per sweep `R`; 0 makes none.
    pub recordings_per_sweep: usize,
    /// Side `S` of the square raw gaze heatmaps, px. Default 64 (the estimator's history size).
    pub heatmap_size_px: usize,
    /// Side of the all-ones kernel at 256 x 256, px, scaled to `S`. Default 30 (the paper).
    pub reference_kernel_px: usize,
    /// The operator's habits; `schedule` and `seed` are set per recording.
    pub operator: OperatorParams,
    /// Draw each recording's habits from this population instead (over `operator`).
    pub population: Option<OperatorPopulation>,
}

impl Default for RecordingParams {
    fn default() -> Self {
        Self {
            recordings_per_sweep: DEFAULT_RECORDINGS_PER_SWEEP,
            heatmap_size_px: 64,
            reference_kernel_px: russ_vision::heatmap::PAPER_KERNEL_PX,
            operator: OperatorParams::default(),
            population: None,
        }
    }
}

/// The intention schedule and seed of one recording (in `index.json` `gaze.recordings`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecordingSchedule {
    pub volunteer: usize,
    pub sweep: usize,
    pub recording: usize,
    /// Vessel intended from the sweep start (1 or 2).
    pub start_vessel: u8,
    /// Time of the one intention switch, s from the sweep start; `None` without a switch.
    pub switch_time_s: Option<f64>,
    /// Vessel intended from `switch_time_s` on.
    pub switch_vessel: Option<u8>,
    /// Seed of the operator's random stream.
    pub operator_seed: u64,
    /// This recording's habits, when drawn from a population (`--operator-population`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub habits: Option<OperatorHabits>,
}

impl RecordingSchedule {
    /// The vessel intended `t_s` after the sweep start.
    pub fn intended_at(&self, t_s: f64) -> u8 {
        match (self.switch_time_s, self.switch_vessel) {
            (Some(at), Some(vessel)) if t_s >= at => vessel,
            _ => self.start_vessel,
        }
    }
}

/// The top-level `gaze` object of `index.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GazeIndex {
    /// Tracker sample rate, Hz (the `M` axis of `gaze_samples`).
    pub tracker_rate_hz: f64,
    pub recordings_per_sweep: usize,
    /// Heatmap side `S`, px.
    pub heatmap_size_px: usize,
    /// Kernel side at 256 px, and as applied at `S` (`[rows, columns]`), px.
    pub reference_kernel_px: usize,
    pub kernel_px: [usize; 2],
    /// The operator's habits; each recording replaces `schedule` and `seed` (below).
    pub operator: OperatorParams,
    /// One entry per recording, by volunteer, sweep, recording.
    pub recordings: Vec<RecordingSchedule>,
}

impl GazeIndex {
    /// The schedule of one recording.
    pub fn schedule(
        &self,
        volunteer: usize,
        sweep: usize,
        recording: usize,
    ) -> Option<&RecordingSchedule> {
        self.recordings
            .iter()
            .find(|r| (r.volunteer, r.sweep, r.recording) == (volunteer, sweep, recording))
    }
}

/// `index.json` of a dataset with gaze recordings (format version 2): the simulator's index
/// plus `gaze` (absent in older or gaze-less datasets).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GazeDatasetIndex {
    #[serde(flatten)]
    pub dataset: DatasetIndex,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gaze: Option<GazeIndex>,
}

impl GazeDatasetIndex {
    /// Reads `root/index.json`.
    pub fn load(root: &Path) -> Result<Self, RecordingError> {
        Ok(russ_sim::dataset::read_index(root)?)
    }

    /// The record of one sweep.
    pub fn sweep(&self, volunteer: usize, sweep: usize) -> Result<&SweepRecord, RecordingError> {
        self.dataset
            .sweeps
            .iter()
            .find(|s| s.volunteer == volunteer && s.sweep == sweep)
            .ok_or_else(|| {
                RecordingError::Dataset(format!("no sweep {sweep} of volunteer {volunteer}"))
            })
    }
}

/// Writes a simulated dataset (`write_sweeps`) with `params.recordings_per_sweep` gaze
/// recordings per sweep, and its `index.json`. Returns the index written.
pub fn write_dataset_with_gaze(
    out_dir: &Path,
    options: &DatasetOptions,
    params: &RecordingParams,
    progress: impl FnMut(DatasetProgress),
) -> Result<GazeDatasetIndex, RecordingError> {
    let mut recorder = GazeRecorder::new(params, options.seed)?;
    let dataset = write_sweeps(
        out_dir,
        options,
        |sweep| recorder.record_sweep(sweep),
        progress,
    )?;
    let index = GazeDatasetIndex {
        dataset,
        gaze: recorder.into_index(),
    };
    write_index(out_dir, &index)?;
    Ok(index)
}

/// The recordings of one sweep, as stored (row-major, shapes in the field docs).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRecordings {
    /// `R`, `N` frames, `M` samples per recording, `S` heatmap side.
    pub recordings: usize,
    pub frames: usize,
    pub samples: usize,
    pub heatmap_px: usize,
    /// `[R, M, 4]`: `t_s, x_px, y_px, valid` (NaN x, y when invalid).
    pub gaze_samples: Vec<f64>,
    /// `[R, N]` intended vessel per frame.
    pub intention: Vec<u8>,
    /// `[R, N]` vessel the gaze was on per frame (0: elsewhere or no valid sample).
    pub target: Vec<u8>,
    /// `[R, N, S, S]` raw gaze heatmaps, `round(value * 255)`.
    pub heatmaps: Vec<u8>,
}

impl SweepRecordings {
    /// Sample `i` of recording `r`: `[t_s, x_px, y_px, valid]`.
    pub fn sample(&self, r: usize, i: usize) -> [f64; 4] {
        let at = (r * self.samples + i) * SAMPLE_FIELDS;
        [
            self.gaze_samples[at],
            self.gaze_samples[at + 1],
            self.gaze_samples[at + 2],
            self.gaze_samples[at + 3],
        ]
    }

    /// Heatmap of frame `k` of recording `r`, `S * S`.
    pub fn heatmap(&self, r: usize, k: usize) -> &[u8] {
        let plane = self.heatmap_px * self.heatmap_px;
        &self.heatmaps[(r * self.frames + k) * plane..][..plane]
    }

    /// Reads the recordings of `sweep` (a record of the dataset at `root`).
    pub fn load(root: &Path, sweep: &SweepRecord) -> Result<Self, RecordingError> {
        let file = |key: &str| -> Result<PathBuf, RecordingError> {
            sweep
                .extra_files
                .get(key)
                .map(|relative| root.join(relative))
                .ok_or_else(|| {
                    RecordingError::Dataset(format!(
                        "sweep {} of volunteer {} has no `{key}` file (made with --gaze-recordings 0?)",
                        sweep.sweep, sweep.volunteer
                    ))
                })
        };
        let samples: Array3<f64> = read_npy(&file(SAMPLES_KEY)?)?;
        let intention: Array2<u8> = read_npy(&file(INTENTION_KEY)?)?;
        let target: Array2<u8> = read_npy(&file(TARGET_KEY)?)?;
        let heatmaps: Array4<u8> = read_npy(&file(HEATMAPS_KEY)?)?;
        let (r, m, fields) = samples.dim();
        let (_, n, s, s2) = heatmaps.dim();
        let consistent = fields == SAMPLE_FIELDS
            && n == sweep.frames
            && s == s2
            && intention.dim() == (r, n)
            && target.dim() == (r, n)
            && heatmaps.dim().0 == r;
        if !consistent {
            return Err(RecordingError::Dataset(format!(
                "sweep {} of volunteer {}: gaze arrays disagree: samples {:?}, intention {:?}, \
                 target {:?}, heatmaps {:?}, {} frames",
                sweep.sweep,
                sweep.volunteer,
                samples.dim(),
                intention.dim(),
                target.dim(),
                heatmaps.dim(),
                sweep.frames
            )));
        }
        Ok(Self {
            recordings: r,
            frames: n,
            samples: m,
            heatmap_px: s,
            gaze_samples: samples.into_iter().collect(),
            intention: intention.into_iter().collect(),
            target: target.into_iter().collect(),
            heatmaps: heatmaps.into_iter().collect(),
        })
    }

    fn write(&self, sweep: &RenderedSweep<'_>) -> Result<BTreeMap<String, String>, RecordingError> {
        let (r, n, m, s) = (self.recordings, self.frames, self.samples, self.heatmap_px);
        let mut files = BTreeMap::new();
        let mut add = |key: &str| {
            let relative = format!("{}/{key}.npy", sweep.relative_dir);
            files.insert(key.to_string(), relative);
            sweep.dir.join(format!("{key}.npy"))
        };
        let path = add(SAMPLES_KEY);
        write_npy(
            &path,
            ArrayView3::from_shape((r, m, SAMPLE_FIELDS), &self.gaze_samples[..]),
        )?;
        let path = add(INTENTION_KEY);
        write_npy(&path, ArrayView2::from_shape((r, n), &self.intention[..]))?;
        let path = add(TARGET_KEY);
        write_npy(&path, ArrayView2::from_shape((r, n), &self.target[..]))?;
        let path = add(HEATMAPS_KEY);
        write_npy(
            &path,
            ArrayView4::from_shape((r, n, s, s), &self.heatmaps[..]),
        )?;
        Ok(files)
    }
}

fn write_npy<A: ndarray_npy::WritableElement, D: ndarray::Dimension>(
    path: &Path,
    view: Result<ndarray::ArrayView<'_, A, D>, ndarray::ShapeError>,
) -> Result<(), RecordingError> {
    let npy_error = |reason: String| RecordingError::Npy {
        path: path.to_path_buf(),
        reason,
    };
    let view = view.map_err(|e| npy_error(e.to_string()))?;
    ndarray_npy::write_npy(path, &view).map_err(|e| npy_error(e.to_string()))
}

/// Reads an NPY array of a known element type and rank.
pub fn read_npy<A: ndarray_npy::ReadableElement, D: ndarray::Dimension>(
    path: &Path,
) -> Result<ndarray::Array<A, D>, RecordingError> {
    ndarray_npy::read_npy(path).map_err(|e| RecordingError::Npy {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Makes the gaze recordings of each sweep and collects their schedules for the index.
#[derive(Debug)]
pub struct GazeRecorder {
    params: RecordingParams,
    dataset_seed: u64,
    heatmapper: GazeHeatmapper,
    schedules: Vec<RecordingSchedule>,
    samples: Vec<SimulatedGaze>,
    points: Vec<[f32; 2]>,
    visible: Vec<VisibleVessel>,
    heatmap: Vec<f32>,
}

impl GazeRecorder {
    /// A recorder for `params` (validated here) in a dataset of seed `dataset_seed`.
    pub fn new(params: &RecordingParams, dataset_seed: u64) -> Result<Self, RecordingError> {
        crate::ingest::check_params(&params.operator, "operator")?;
        if !(1..=MAX_HEATMAP_PX).contains(&params.heatmap_size_px) {
            return Err(RecordingError::Dataset(format!(
                "gaze heatmap size {} px is outside [1, {MAX_HEATMAP_PX}]",
                params.heatmap_size_px
            )));
        }
        let side = params.heatmap_size_px;
        let heatmapper = GazeHeatmapper::new(&HeatmapParams {
            height_px: side,
            width_px: side,
            reference_kernel_px: params.reference_kernel_px,
        })?;
        Ok(Self {
            params: params.clone(),
            dataset_seed,
            heatmapper,
            schedules: Vec::new(),
            samples: Vec::new(),
            points: Vec::new(),
            visible: Vec::new(),
            heatmap: vec![0.0; side * side],
        })
    }

    /// The schedule of recording `r` of a sweep lasting `duration_s`, drawn from its stream.
    fn schedule(
        &self,
        volunteer: usize,
        sweep: usize,
        r: usize,
        duration_s: f64,
    ) -> RecordingSchedule {
        let key = GAZE_STREAM | (volunteer as u64) << 32 | (sweep as u64) << 16 | r as u64;
        let mut rng = ChaCha8Rng::seed_from_u64(self.dataset_seed);
        rng.set_stream(key);
        let start_vessel = if r < self.params.recordings_per_sweep / 2 {
            1
        } else {
            2
        };
        let switch_time_s: f64 = rng.random_range(duration_s / 3.0..=duration_s * 2.0 / 3.0);
        let switches = r % 2 == 1 && switch_time_s > 0.0;
        let habits = self.params.population.as_ref().map(|population| {
            let mut rng = ChaCha8Rng::seed_from_u64(self.dataset_seed);
            rng.set_stream(key | HABITS_STREAM);
            population.draw(&mut rng)
        });
        RecordingSchedule {
            volunteer,
            sweep,
            recording: r,
            start_vessel,
            switch_time_s: switches.then_some(switch_time_s),
            switch_vessel: switches.then_some(3 - start_vessel),
            operator_seed: rng.random(),
            habits,
        }
    }

    /// Simulates the recordings of one rendered sweep.
    pub fn simulate(
        &mut self,
        sweep: &RenderedSweep<'_>,
    ) -> Result<SweepRecordings, RecordingError> {
        let (r_count, n, s) = (
            self.params.recordings_per_sweep,
            sweep.frames(),
            self.params.heatmap_size_px,
        );
        let (w, h) = (sweep.probe.width_px, sweep.probe.height_px);
        let period_ns = 1e9 / self.params.operator.tracker_rate_hz;
        let sample_ns = |i: usize| (i as f64 * period_ns).round() as i64;
        let frame_ns: Vec<i64> = sweep
            .times_s
            .iter()
            .map(|t| (t * 1e9).round() as i64)
            .collect();
        let last_ns = frame_ns.last().copied().unwrap_or(0);
        let mut m = (last_ns as f64 / period_ns).floor() as usize + 1;
        while sample_ns(m) <= last_ns {
            m += 1;
        }
        while m > 1 && sample_ns(m - 1) > last_ns {
            m -= 1;
        }
        let mut out = SweepRecordings {
            recordings: r_count,
            frames: n,
            samples: m,
            heatmap_px: s,
            gaze_samples: Vec::with_capacity(r_count * m * SAMPLE_FIELDS),
            intention: Vec::with_capacity(r_count * n),
            target: Vec::with_capacity(r_count * n),
            heatmaps: Vec::with_capacity(r_count * n * s * s),
        };
        let geometry = FrameGeometry {
            size_px: [w as f32, h as f32],
            spacing_mm: [
                sweep.probe.lateral_pixel_mm() as f32,
                sweep.probe.axial_pixel_mm() as f32,
            ],
        };
        // Frame pixels -> heatmap pixels, as the gaze service scales them.
        let scale = [s as f32 / w as f32, s as f32 / h as f32];
        let duration_s = sweep.times_s.last().copied().unwrap_or(0.0);
        for r in 0..r_count {
            let schedule = self.schedule(sweep.volunteer, sweep.sweep, r, duration_s);
            let mut switches = vec![IntentionSwitch {
                from_time_s: 0.0,
                vessel_id: schedule.start_vessel,
            }];
            if let (Some(from_time_s), Some(vessel_id)) =
                (schedule.switch_time_s, schedule.switch_vessel)
            {
                switches.push(IntentionSwitch {
                    from_time_s,
                    vessel_id,
                });
            }
            let habits = match &schedule.habits {
                Some(habits) => habits.apply(&self.params.operator),
                None => self.params.operator.clone(),
            };
            let mut operator = OperatorModel::new(OperatorParams {
                schedule: switches,
                seed: schedule.operator_seed,
                ..habits
            })?;
            let first = out.gaze_samples.len();
            for i in 0..m {
                out.gaze_samples.extend_from_slice(&[
                    sample_ns(i) as f64 * 1e-9,
                    f64::NAN,
                    f64::NAN,
                    0.0,
                ]);
            }
            for k in 0..n {
                self.visible.clear();
                self.visible.extend(
                    sweep.vessels[k]
                        .iter()
                        .filter(|v| v.area_px > 0 && v.centroid_px.iter().all(|c| c.is_finite()))
                        .map(|v| VisibleVessel {
                            id: v.id,
                            centroid_px: v.centroid_px.map(|c| c as f32),
                        }),
                );
                // Intervals (previous frame, this frame]; the model's are [start, end).
                let start_ns = if k == 0 { 0 } else { frame_ns[k - 1] + 1 };
                self.samples.clear();
                operator.step(
                    start_ns,
                    frame_ns[k] + 1,
                    &self.visible,
                    geometry,
                    &mut self.samples,
                );
                self.points.clear();
                let mut on_vessel = [0usize; 256];
                let mut valid = 0;
                for sample in &self.samples {
                    let i = (sample.timestamp_ns as f64 / period_ns).round() as usize;
                    let Some(p) = sample.pixel_xy else { continue };
                    if i >= m {
                        continue;
                    }
                    let at = first + i * SAMPLE_FIELDS;
                    out.gaze_samples[at + 1] = f64::from(p[0]);
                    out.gaze_samples[at + 2] = f64::from(p[1]);
                    out.gaze_samples[at + 3] = 1.0;
                    self.points.push([p[0] * scale[0], p[1] * scale[1]]);
                    on_vessel[usize::from(sample.target_vessel)] += 1;
                    valid += 1;
                }
                self.heatmapper.render(&self.points, &mut self.heatmap)?;
                out.heatmaps
                    .extend(self.heatmap.iter().map(|&v| (v * 255.0).round() as u8));
                out.intention.push(schedule.intended_at(sweep.times_s[k]));
                // The most frequent target among the valid samples; ties go to the lower id.
                let target = if valid == 0 {
                    0
                } else {
                    (0..=255u8)
                        .rev()
                        .max_by_key(|&id| on_vessel[usize::from(id)])
                        .unwrap_or(0)
                };
                out.target.push(target);
            }
            self.schedules.push(schedule);
        }
        Ok(out)
    }

    /// Simulates and writes the recordings of one sweep; returns its `extra_files` entries.
    pub fn record_sweep(
        &mut self,
        sweep: &RenderedSweep<'_>,
    ) -> Result<BTreeMap<String, String>, RecordingError> {
        if self.params.recordings_per_sweep == 0 {
            return Ok(BTreeMap::new());
        }
        let recordings = self.simulate(sweep)?;
        recordings.write(sweep)
    }

    /// The index's `gaze` object; `None` when no recordings were made.
    pub fn into_index(self) -> Option<GazeIndex> {
        (self.params.recordings_per_sweep > 0).then(|| GazeIndex {
            tracker_rate_hz: self.params.operator.tracker_rate_hz,
            recordings_per_sweep: self.params.recordings_per_sweep,
            heatmap_size_px: self.params.heatmap_size_px,
            reference_kernel_px: self.params.reference_kernel_px,
            kernel_px: [
                scaled_kernel_px(self.params.reference_kernel_px, self.params.heatmap_size_px),
                scaled_kernel_px(self.params.reference_kernel_px, self.params.heatmap_size_px),
            ],
            operator: self.params.operator,
            recordings: self.schedules,
        })
    }
}
