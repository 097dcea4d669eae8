//! `russ eval seg` and `russ eval estimator`: the paper's Table I (segmentation Dice per
//! guidance) on held-out simulated volunteers and the real validation split, and how the
//! estimated attention follows glances and deliberate switches of the operator's intention.
//!
//! Every model runs through the services' own code (see [`pipeline`]); the data rules are in
//! [`data`], the switch definitions in [`switches`], the files in [`report`].

pub mod data;
pub mod pipeline;
pub mod report;
pub mod switches;

use clap::{Args, Subcommand};
use data::{SimIndex, SimSweep, VesselClass, default_holdout, load_real_validation};
use pipeline::{
    DriftMode, Models, PseudoHeatmaps, Replay, recording_order, sample_seed, segment_real,
};
use report::{
    Column, DiceTable, FollowStats, FrameTrace, GlanceAt, RealInfo, RecordingFrames, Row, RunInfo,
    SimInfo, SimSampleAt, Source, SwitchAt,
};
use russ_infer::Variant;
use russ_perception::SegmenterMode;
use russ_perception::segmenter::Segmenter;
use russ_system::SystemConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// Why an evaluation could not run.
#[derive(Debug, Error)]
pub enum EvalError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Npy { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Dataset { path: PathBuf, reason: String },
    #[error("{0}")]
    Model(String),
    #[error("{0}")]
    Args(String),
    #[error("writing the report: {0}")]
    Report(String),
    #[error(transparent)]
    Config(#[from] russ_config::ConfigError),
    #[error(transparent)]
    Infer(#[from] russ_infer::InferError),
    #[error(transparent)]
    Segmenter(#[from] russ_perception::segmenter::SegmenterError),
    #[error(transparent)]
    Estimator(#[from] russ_perception::estimator::EstimatorError),
    #[error(transparent)]
    History(#[from] russ_perception::history::AssembleError),
    #[error(transparent)]
    Vision(#[from] russ_vision::VisionError),
    #[error(transparent)]
    Drift(#[from] russ_perception::drift::DriftError),
    #[error(transparent)]
    Sim(#[from] russ_sim::SimError),
}

/// `russ eval ...`
#[derive(Debug, Subcommand)]
pub enum EvalCmd {
    /// Table I: Dice of the U-Net baseline and of the gaze-guided segmenter with pseudo, raw
    /// gaze, estimated (learned and heuristic) and zero heatmaps, on held-out simulated
    /// volunteers (per vessel class) and the real validation split (per vessel instance).
    /// Writes OUT/dice.md and OUT/dice.json.
    Seg(SegArgs),
    /// How often the attention follows a glance (false switch) and how long it takes to follow
    /// a deliberate switch, for raw gaze, the heuristic and the learned estimator. Writes
    /// OUT/estimator.md and OUT/estimator.json.
    Estimator(EstimatorArgs),
}

/// Options shared by both evaluations.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// Folder the report files are written to (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Config for `[models]` (runtime, heuristic, target rule) and `[history]`; default: the
    /// built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Model manifest (default: the config's `models.runtime.manifest`, models/manifest.toml).
    #[arg(long)]
    pub manifest: Option<PathBuf>,
    /// Model size: `lite` or `paper` (the manifest's segmenter, unet_baseline and estimator of
    /// that variant).
    #[arg(long, default_value = "lite", value_parser = parse_variant)]
    pub variant: Variant,
    /// Simulated volunteers to evaluate, comma-separated. Default: the last quarter of the
    /// dataset's volunteers, at least one (of 8: 6,7), the ones the training code holds out.
    #[arg(long, value_delimiter = ',')]
    pub holdout_volunteers: Option<Vec<usize>>,
    /// Evaluate at most this many held-out sweeps (in index order).
    #[arg(long)]
    pub max_sweeps: Option<usize>,
    /// Gaze recordings replayed per sweep (default: all). Taken switching ones first,
    /// alternating the start vessel (r = 1, R/2+1, 3, R/2+3, ..., then the even ones).
    #[arg(long)]
    pub recordings_per_sweep: Option<usize>,
    /// Replay the gaze of this simulated operator instead of the dataset's recordings: the same
    /// schedules and seeds, simulated anew with the profile's habits (russ_gaze::profiles:
    /// training, long-glances, slow-switches, fast-switches, noisy-tracker, calibration-offset).
    #[arg(long)]
    pub operator_profile: Option<String>,
    /// Seconds of contact phase replayed, unscored, before each recording. Live, the scan
    /// starts only after the contact phase's force ramp (`(force_setpoint_n - contact_force_n)
    /// / force_ramp_n_per_s`, 2 s with the default controller), during which the operator
    /// already looks at the image, the history fills and its drift correction learns. The
    /// replay stands for it with the recording's own first frames and gaze (over 2 s the probe
    /// moves 10 mm along the vessel and its cross-section barely changes), then replays the
    /// recording from its start, scored. 0: a cold start.
    #[arg(long, default_value_t = 0.0)]
    pub contact_s: f64,
    /// How the replay takes the tracker's calibration offset off the gaze: `online` as the
    /// history does live (`[history.drift_correction]` of the config), `known` with each
    /// recording operator's true offset (a correction without error: what is left is the
    /// estimator's), `off` not at all.
    #[arg(long, value_enum, default_value_t = DriftMode::Online)]
    pub drift_correction: DriftMode,
}

impl CommonArgs {
    /// `--contact-s`, checked.
    fn contact_s(&self) -> Result<f64, EvalError> {
        if self.contact_s.is_finite() && (0.0..=60.0).contains(&self.contact_s) {
            Ok(self.contact_s)
        } else {
            Err(EvalError::Args(format!(
                "--contact-s {}: expected seconds in [0, 60]",
                self.contact_s
            )))
        }
    }

    /// The operator whose gaze is replayed: `None` for the dataset's own recordings.
    fn operator(&self) -> Result<Option<russ_gaze::OperatorParams>, EvalError> {
        self.operator_profile
            .as_deref()
            .map(|name| {
                russ_gaze::profiles::profile(name)
                    .map(|p| p.params())
                    .map_err(|e| EvalError::Args(format!("--operator-profile: {e}")))
            })
            .transpose()
    }
}

#[derive(Debug, Args)]
pub struct SegArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// A `russ dataset sim` folder (shared/sim/DATASET.md); gaze rows need format version 2.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The usgra-seg folder (images/, masks/); read only, never copied.
    #[arg(long)]
    pub real: Option<PathBuf>,
    /// Score every K-th frame (the estimator replay still runs every frame).
    #[arg(long, default_value_t = 1)]
    pub frame_stride: usize,
    /// Segment each frame with the estimated attention of this many frames earlier: 1 is the
    /// live segmenter with `models.attention_lag_frames = 1` (the default config's).
    #[arg(long, default_value_t = 0)]
    pub attention_lag_frames: usize,
    /// Base seed of the pseudo heatmaps (each sample's seed is derived from it and the sample).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct EstimatorArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// A `russ dataset sim` folder of format version 2 (with gaze recordings).
    #[arg(long)]
    pub data: PathBuf,
}

fn parse_variant(text: &str) -> Result<Variant, String> {
    match text {
        "lite" => Ok(Variant::Lite),
        "paper" => Ok(Variant::Paper),
        _ => Err(format!("`{text}`: expected `lite` or `paper`")),
    }
}

/// Runs `russ eval ...`.
pub fn run(cmd: EvalCmd) -> Result<(), crate::CliError> {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    match cmd {
        EvalCmd::Seg(args) => Ok(run_seg(&args, command)?),
        EvalCmd::Estimator(args) => Ok(run_estimator(&args, command)?),
    }
}

/// Config, models and output folder of either evaluation.
fn prepare(common: &CommonArgs, command: String) -> Result<(Models, RunInfo), EvalError> {
    let mut config = match &common.config {
        Some(path) => SystemConfig::load(path)?,
        None => SystemConfig::default(),
    };
    if let Some(manifest) = &common.manifest {
        config.models.runtime.manifest = manifest.clone();
    }
    let models = Models::open(&config, common.variant)?;
    std::fs::create_dir_all(&common.out).map_err(|source| EvalError::Io {
        path: common.out.clone(),
        source,
    })?;
    let run = RunInfo {
        models: models
            .info()
            .into_iter()
            .map(|(role, info)| (role.to_string(), info))
            .collect(),
        sim: None,
        real: None,
        command,
    };
    Ok((models, run))
}

/// The held-out volunteers and their sweeps (`(volunteer, sweep)`) to evaluate.
struct HeldOut {
    volunteers: Vec<usize>,
    sweeps: Vec<(usize, usize)>,
}

fn held_out_sweeps(index: &SimIndex, common: &CommonArgs) -> Result<HeldOut, EvalError> {
    let holdout = match &common.holdout_volunteers {
        Some(v) => v.clone(),
        None => default_holdout(index.volunteers),
    };
    if let Some(&bad) = holdout.iter().find(|&&v| v >= index.volunteers) {
        return Err(EvalError::Args(format!(
            "--holdout-volunteers: volunteer {bad} is not in the dataset (it has {})",
            index.volunteers
        )));
    }
    let mut sweeps = index.sweeps_of(&holdout);
    if let Some(max) = common.max_sweeps {
        sweeps.truncate(max);
    }
    if sweeps.is_empty() {
        return Err(EvalError::Args(format!(
            "no sweeps of volunteers {holdout:?} in the dataset"
        )));
    }
    Ok(HeldOut {
        volunteers: holdout,
        sweeps,
    })
}

/// The recordings of a sweep to replay.
fn chosen_recordings(sweep: &SimSweep, common: &CommonArgs) -> Vec<usize> {
    let total = sweep.gaze.as_ref().map_or(0, |g| g.intention.shape()[0]);
    let mut order = recording_order(total);
    order.truncate(common.recordings_per_sweep.unwrap_or(total));
    order
}

fn sweep_name(sweep: &SimSweep) -> String {
    format!("v{:03}/s{:02}", sweep.volunteer, sweep.sweep)
}

fn sim_info(
    models: &Models,
    data: &Path,
    holdout: Vec<usize>,
    frame_stride: usize,
    common: &CommonArgs,
) -> SimInfo {
    SimInfo {
        drift_correction: models.drift_description(common.drift_correction),
        contact_s: common.contact_s,
        operator_profile: common
            .operator_profile
            .clone()
            .unwrap_or_else(|| "the dataset's recordings".into()),
        dataset: data.display().to_string(),
        holdout_volunteers: holdout,
        holdout_rule: "default: the last quarter of the volunteers, at least one, as the \
                       training code holds out"
            .into(),
        sweeps: Vec::new(),
        frame_stride,
        recordings: Vec::new(),
        gaze_missing: None,
    }
}

/// The segmenters of one frame size, made once.
struct SegmenterPair {
    frame_hw: [usize; 2],
    guided: Segmenter,
    baseline: Segmenter,
}

impl SegmenterPair {
    fn new(models: &Models, frame_hw: [usize; 2]) -> Result<Self, EvalError> {
        Ok(SegmenterPair {
            frame_hw,
            guided: models.segmenter(SegmenterMode::Guided, frame_hw)?,
            baseline: models.segmenter(SegmenterMode::Baseline, frame_hw)?,
        })
    }

    /// The pair for `frame_hw`, rebuilt when the frame size changes.
    fn for_size<'a>(
        slot: &'a mut Option<SegmenterPair>,
        models: &Models,
        frame_hw: [usize; 2],
    ) -> Result<&'a mut SegmenterPair, EvalError> {
        if slot.as_ref().is_none_or(|p| p.frame_hw != frame_hw) {
            *slot = Some(SegmenterPair::new(models, frame_hw)?);
        }
        Ok(slot.as_mut().expect("just set"))
    }
}

fn frame_of(sweep: &SimSweep, t: usize) -> &[u8] {
    sweep
        .frames
        .slice(ndarray::s![t, .., ..])
        .to_slice()
        .expect("npy arrays are in standard layout")
}

fn class_column(vessel_id: u8) -> Option<Column> {
    VesselClass::of(vessel_id).map(|c| match c {
        VesselClass::Superficial => Column::SimSuperficial,
        VesselClass::Deep => Column::SimDeep,
    })
}

/// Adds a simulated sample's Dice on its target vessel to its class column and to "sim all".
fn add_sim(table: &mut DiceTable, row: Row, at: SimSampleAt, dice: f32) {
    if let Some(column) = at.vessel.and_then(class_column) {
        table.add_sim(row, column, at, dice);
    }
}

fn run_seg(args: &SegArgs, command: String) -> Result<(), EvalError> {
    if args.data.is_none() && args.real.is_none() {
        return Err(EvalError::Args(
            "give --data (simulated dataset), --real (usgra-seg) or both".into(),
        ));
    }
    if args.frame_stride == 0 {
        return Err(EvalError::Args("--frame-stride must be at least 1".into()));
    }
    let (models, mut run) = prepare(&args.common, command)?;
    let mut table = DiceTable::default();
    if let Some(data) = &args.data {
        run.sim = Some(eval_sim_seg(&models, data, args, &mut table)?);
    }
    if let Some(real) = &args.real {
        run.real = Some(eval_real_seg(&models, real, args.seed, &mut table)?);
    }
    let md = report::write_dice(&args.common.out, &run, &table)?;
    print!("{md}");
    Ok(())
}

fn eval_sim_seg(
    models: &Models,
    data: &Path,
    args: &SegArgs,
    table: &mut DiceTable,
) -> Result<SimInfo, EvalError> {
    let index = SimIndex::open(data)?;
    let held_out = held_out_sweeps(&index, &args.common)?;
    let mut info = sim_info(
        models,
        data,
        held_out.volunteers,
        args.frame_stride,
        &args.common,
    );
    let operator = args.common.operator()?;
    let contact_s = args.common.contact_s()?;
    let side = models.seg_side;
    let n = side * side;
    let mut pair: Option<SegmenterPair> = None;
    let mut pseudo = PseudoHeatmaps::new(side)?;
    let mut heatmap = vec![0.0f32; n];
    let mut scratch = Vec::new();
    let mut mask = vec![0u8; n];
    let mut union = vec![0u8; n];
    let mut learned = models.learned_estimator()?;
    let mut heuristic = models.heuristic_estimator()?;
    let mut replay = Replay::new(
        models,
        args.attention_lag_frames,
        contact_s,
        args.common.drift_correction,
    )?;
    let started = Instant::now();
    for (volunteer, sweep_index) in held_out.sweeps {
        let sweep = index.load(volunteer, sweep_index, side, operator.as_ref())?;
        let name = sweep_name(&sweep);
        let sweep_at = info.sweeps.len();
        info.sweeps.push(name.clone());
        let at = |recording: Option<usize>, frame: usize, vessel: Option<u8>| SimSampleAt {
            sweep: sweep_at,
            recording,
            frame,
            vessel,
        };
        let frame_hw = [sweep.frames.shape()[1], sweep.frames.shape()[2]];
        let spacing = index.spacing_mm(frame_hw);
        let segmenters = SegmenterPair::for_size(&mut pair, models, frame_hw)?;
        let scored: Vec<usize> = (0..sweep.len()).step_by(args.frame_stride).collect();
        for &t in &scored {
            let frame = frame_of(&sweep, t);
            segmenters
                .baseline
                .segment(frame, spacing, None, &mut mask)?;
            for &id in &sweep.vessel_ids {
                if let Some(target) = sweep.visible_mask(t, id) {
                    add_sim(
                        table,
                        Row::UnetBaseline,
                        at(None, t, Some(id)),
                        russ_vision::dice(&mask, target)?,
                    );
                }
            }
            for &id in &sweep.vessel_ids {
                if let Some(target) = sweep.visible_mask(t, id) {
                    let seed = sample_seed(&[
                        args.seed,
                        volunteer as u64,
                        sweep_index as u64,
                        t as u64,
                        u64::from(id),
                    ]);
                    pseudo.draw(target, seed, &mut heatmap)?;
                    segmenters
                        .guided
                        .segment(frame, spacing, Some(&heatmap), &mut mask)?;
                    add_sim(
                        table,
                        Row::Pseudo,
                        at(None, t, Some(id)),
                        russ_vision::dice(&mask, target)?,
                    );
                }
            }
            union.fill(0);
            let mut any = false;
            for &id in &sweep.vessel_ids {
                if let Some(target) = sweep.visible_mask(t, id) {
                    any = true;
                    union.iter_mut().zip(target).for_each(|(u, &m)| *u |= m);
                }
            }
            if any {
                segmenters.guided.segment(frame, spacing, None, &mut mask)?;
                table.add_sim(
                    Row::Zero,
                    Column::SimAll,
                    at(None, t, None),
                    russ_vision::dice(&mask, &union)?,
                );
            }
        }
        eprintln!(
            "eval seg: {name}: {} frames scored (baseline, pseudo, zero), {:.0} s elapsed",
            scored.len(),
            started.elapsed().as_secs_f64()
        );
        let Some(gaze) = &sweep.gaze else {
            info.gaze_missing = Some(format!(
                "sweep {name} has no gaze recordings (dataset version 1)"
            ));
            continue;
        };
        for r in chosen_recordings(&sweep, &args.common) {
            info.recordings.push(format!("{name}/r{r}"));
            let intention = gaze.intention.row(r);
            for &t in &scored {
                let id = intention[t];
                let Some(target) = sweep.visible_mask(t, id) else {
                    continue;
                };
                pipeline::gaze_heatmap(&sweep, r, t, side, &mut scratch, &mut heatmap)?;
                segmenters.guided.segment(
                    frame_of(&sweep, t),
                    spacing,
                    Some(&heatmap),
                    &mut mask,
                )?;
                add_sim(
                    table,
                    Row::RawGaze,
                    at(Some(r), t, Some(id)),
                    russ_vision::dice(&mask, target)?,
                );
            }
            for (row, estimator) in [
                (Row::EstimatedLearned, &mut learned),
                (Row::EstimatedHeuristic, &mut heuristic),
            ] {
                let mut result = Ok(());
                replay.run(
                    &sweep,
                    r,
                    spacing,
                    estimator,
                    &mut segmenters.guided,
                    |t, _, mask| {
                        if t % args.frame_stride != 0 || result.is_err() {
                            return;
                        }
                        let id = intention[t];
                        if let Some(target) = sweep.visible_mask(t, id) {
                            match russ_vision::dice(mask, target) {
                                Ok(d) => add_sim(table, row, at(Some(r), t, Some(id)), d),
                                Err(e) => result = Err(e),
                            }
                        }
                    },
                )?;
                result?;
            }
            eprintln!(
                "eval seg: {name} recording {r}: raw gaze, learned and heuristic replays of {} frames, {:.0} s elapsed",
                sweep.len(),
                started.elapsed().as_secs_f64()
            );
        }
    }
    Ok(info)
}

fn eval_real_seg(
    models: &Models,
    root: &Path,
    seed: u64,
    table: &mut DiceTable,
) -> Result<RealInfo, EvalError> {
    let side = models.seg_side;
    let frames = load_real_validation(root, side)?;
    // The frames are resized to the segmenter's size beforehand, so its own resize is the identity.
    let mut segmenters = SegmenterPair::new(models, [side, side])?;
    let mut pseudo = PseudoHeatmaps::new(side)?;
    let mut heatmap = vec![0.0f32; side * side];
    let mut mask = vec![0u8; side * side];
    let mut union = vec![0u8; side * side];
    let mut instances = 0;
    for (k, frame) in frames.iter().enumerate() {
        if frame.instances.is_empty() {
            continue;
        }
        segment_real(&mut segmenters.baseline, frame, None, &mut mask)?;
        for target in &frame.instances {
            table.add(
                Row::UnetBaseline,
                Column::Real,
                russ_vision::dice(&mask, target)?,
            );
        }
        union.fill(0);
        for (j, target) in frame.instances.iter().enumerate() {
            instances += 1;
            union.iter_mut().zip(target).for_each(|(u, &m)| *u |= m);
            pseudo.draw(
                target,
                sample_seed(&[seed, u64::MAX, k as u64, j as u64]),
                &mut heatmap,
            )?;
            segment_real(&mut segmenters.guided, frame, Some(&heatmap), &mut mask)?;
            table.add(Row::Pseudo, Column::Real, russ_vision::dice(&mask, target)?);
        }
        segment_real(&mut segmenters.guided, frame, None, &mut mask)?;
        table.add(Row::Zero, Column::Real, russ_vision::dice(&mask, &union)?);
    }
    eprintln!(
        "eval seg: real validation split: {} frames, {instances} instances",
        frames.len()
    );
    Ok(RealInfo {
        dataset: root.display().to_string(),
        split_rule: "frames sorted by id, index % 5 == 4 (russ_models/data.py)".into(),
        frames: frames.len(),
        instances,
        resize:
            "images resized like PIL bilinear (antialiased), labels nearest; label 2 = vessel, \
                 4-connected components >= 4 px are instances; frames without an instance are \
                 skipped"
                .into(),
    })
}

fn run_estimator(args: &EstimatorArgs, command: String) -> Result<(), EvalError> {
    let (models, mut run) = prepare(&args.common, command)?;
    let index = SimIndex::open(&args.data)?;
    let held_out = held_out_sweeps(&index, &args.common)?;
    let mut info = sim_info(&models, &args.data, held_out.volunteers, 1, &args.common);
    let operator = args.common.operator()?;
    let contact_s = args.common.contact_s()?;
    let side = models.seg_side;
    let mut pair: Option<SegmenterPair> = None;
    let mut learned = models.learned_estimator()?;
    let mut heuristic = models.heuristic_estimator()?;
    let mut replay = Replay::new(&models, 0, contact_s, args.common.drift_correction)?;
    let mut heatmap = vec![0.0f32; side * side];
    let mut scratch = Vec::new();
    let mut stats: BTreeMap<Source, FollowStats> = BTreeMap::new();
    let mut frames = FrameTrace::default();
    let started = Instant::now();
    for (volunteer, sweep_index) in held_out.sweeps {
        let sweep = index.load(volunteer, sweep_index, side, operator.as_ref())?;
        let name = sweep_name(&sweep);
        let Some(gaze) = &sweep.gaze else {
            return Err(EvalError::Dataset {
                path: args.data.join("index.json"),
                reason: format!(
                    "sweep {name} has no gaze recordings (extra_files gaze_intention, \
                     gaze_target, gaze_heatmaps: dataset version 2)"
                ),
            });
        };
        info.sweeps.push(name.clone());
        let frame_hw = [sweep.frames.shape()[1], sweep.frames.shape()[2]];
        let spacing = index.spacing_mm(frame_hw);
        let segmenters = SegmenterPair::for_size(&mut pair, &models, frame_hw)?;
        for r in chosen_recordings(&sweep, &args.common) {
            let recording = format!("{name}/r{r}");
            info.recordings.push(recording.clone());
            let mut attended: BTreeMap<Source, Vec<u8>> = BTreeMap::new();
            let raw = attended.entry(Source::RawGaze).or_default();
            for t in 0..sweep.len() {
                pipeline::gaze_heatmap(&sweep, r, t, side, &mut scratch, &mut heatmap)?;
                raw.push(attended_in(&sweep, t, &heatmap));
            }
            let mut drift_px = Vec::new();
            for (source, estimator) in [
                (Source::Learned, &mut learned),
                (Source::Heuristic, &mut heuristic),
            ] {
                let seq = attended.entry(source).or_default();
                replay.run(
                    &sweep,
                    r,
                    spacing,
                    estimator,
                    &mut segmenters.guided,
                    |t, attention, _| {
                        seq.push(attended_in(&sweep, t, attention));
                    },
                )?;
                if source == Source::Learned {
                    drift_px = replay.offsets_px().to_vec();
                }
            }
            let intention: Vec<u8> = gaze.intention.row(r).to_vec();
            let looked_at: Vec<u8> = gaze.target.row(r).to_vec();
            for (source, seq) in &attended {
                accumulate(
                    stats.entry(*source).or_default(),
                    &recording,
                    &sweep,
                    &intention,
                    &looked_at,
                    seq,
                );
            }
            let intended_visible: Vec<bool> = intention
                .iter()
                .enumerate()
                .map(|(t, &i)| sweep.visible_mask(t, i).is_some())
                .collect();
            frames.add_recording(&RecordingFrames {
                recording: &recording,
                intention: &intention,
                intended_visible: &intended_visible,
                looked_at: &looked_at,
                attended: &attended,
                drift_px: &drift_px,
                true_px: pipeline::known_offset_px(
                    &sweep,
                    r,
                    spacing,
                    models.estimator_sizes.side,
                )?,
            });
            eprintln!(
                "eval estimator: {name} recording {r}: {} frames, {:.0} s elapsed",
                sweep.len(),
                started.elapsed().as_secs_f64()
            );
        }
    }
    run.sim = Some(info);
    let md = report::write_estimator(&args.common.out, &run, &stats, &frames)?;
    print!("{md}");
    Ok(())
}

/// The attended vessel of frame `t` under `attention` (see [`switches::attended_vessel`]).
fn attended_in(sweep: &SimSweep, t: usize, attention: &[f32]) -> u8 {
    switches::attended_vessel(
        attention,
        sweep
            .vessel_ids
            .iter()
            .map(|&id| (id, sweep.visible_mask(t, id))),
    )
}

/// Adds one recording's (named `recording`) glances, switches and per-frame agreement to `stats`.
fn accumulate(
    stats: &mut FollowStats,
    recording: &str,
    sweep: &SimSweep,
    intention: &[u8],
    looked_at: &[u8],
    attended: &[u8],
) {
    let visible = |t: usize, id: u8| sweep.visible_mask(t, id).is_some();
    for glance in switches::glances(intention, looked_at, visible) {
        stats.glances += 1;
        if switches::is_false_switch(attended, &glance) {
            stats.false_switches += 1;
            stats.false_switch_glances.push(GlanceAt {
                recording: recording.to_string(),
                frame: glance.start,
                frames: glance.end - glance.start,
                glanced: glance.glanced,
            });
        }
    }
    for switch in switches::switches(intention) {
        stats.switches += 1;
        let latency_ms = switches::followed_at(attended, &switch)
            .map(|t| (sweep.times_s[t] - sweep.times_s[switch.frame]) * 1000.0);
        if let Some(ms) = latency_ms {
            stats.followed += 1;
            stats.latencies_ms.push(ms);
        }
        stats.switch_latencies.push(SwitchAt {
            recording: recording.to_string(),
            frame: switch.frame,
            to: switch.to,
            latency_ms,
        });
    }
    for (t, (&i, &a)) in intention.iter().zip(attended).enumerate() {
        if visible(t, i) {
            stats.frames_with_intention += 1;
            stats.frames_on_intention += usize::from(a == i);
        }
    }
}
