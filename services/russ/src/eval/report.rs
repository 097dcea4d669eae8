//! The tables of the evaluation and the files they are written to: `dice.md`/`dice.json`
//! (Table I), `dice_samples.csv` (every simulated sample behind it) and
//! `estimator.md`/`estimator.json` (false switches and switch latency).

use super::EvalError;
use super::pipeline::ModelInfo;
use crate::report::analysis::percentile;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Mean, standard deviation (population, ddof 0) and count of a set of scores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

impl Summary {
    /// `None` for no values.
    pub fn of(values: &[f64]) -> Option<Summary> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        Some(Summary {
            mean,
            std: var.sqrt(),
            n: values.len(),
        })
    }

    fn cell(summary: Option<Summary>, digits: usize) -> String {
        summary.map_or_else(
            || "n/a".into(),
            |s| format!("{:.d$} ± {:.d$} (n={})", s.mean, s.std, s.n, d = digits),
        )
    }
}

/// A row of Table I: what guided the segmenter. Serialised as its [`Row::key`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Row {
    UnetBaseline,
    Pseudo,
    RawGaze,
    EstimatedLearned,
    EstimatedHeuristic,
    Zero,
}

impl Row {
    pub const ALL: [Row; 6] = [
        Row::UnetBaseline,
        Row::Pseudo,
        Row::RawGaze,
        Row::EstimatedLearned,
        Row::EstimatedHeuristic,
        Row::Zero,
    ];

    /// The row's name in `dice.json` and `dice_samples.csv`.
    fn key(self) -> &'static str {
        match self {
            Row::UnetBaseline => "unet_baseline",
            Row::Pseudo => "pseudo",
            Row::RawGaze => "raw_gaze",
            Row::EstimatedLearned => "estimated_learned",
            Row::EstimatedHeuristic => "estimated_heuristic",
            Row::Zero => "zero",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Row::UnetBaseline => "U-Net baseline (image only, cannot choose)",
            Row::Pseudo => "gaze-guided + pseudo heatmap",
            Row::RawGaze => "gaze-guided + raw gaze heatmap",
            Row::EstimatedLearned => "gaze-guided + estimated attention (learned estimator)",
            Row::EstimatedHeuristic => "gaze-guided + estimated attention (dwell-time heuristic)",
            Row::Zero => "gaze-guided + zero heatmap (scored against all vessels)",
        }
    }

    /// Whether the row needs gaze recordings (so it is n/a on the real images).
    pub fn needs_gaze(self) -> bool {
        matches!(
            self,
            Row::RawGaze | Row::EstimatedLearned | Row::EstimatedHeuristic
        )
    }
}

impl Serialize for Row {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.key())
    }
}

/// A column of Table I: which samples a row is scored on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Column {
    SimSuperficial,
    SimDeep,
    /// Both classes pooled; for the zero row: every visible vessel of a frame (union), per frame.
    SimAll,
    /// Per vessel instance; for the zero row: every instance of a frame (union), per frame.
    Real,
}

impl Column {
    const ALL: [Column; 4] = [
        Column::SimSuperficial,
        Column::SimDeep,
        Column::SimAll,
        Column::Real,
    ];

    fn label(self) -> &'static str {
        match self {
            Column::SimSuperficial => "sim superficial",
            Column::SimDeep => "sim deep",
            Column::SimAll => "sim all",
            Column::Real => "real (per instance)",
        }
    }
}

/// Where a simulated sample was scored, for `dice_samples.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimSampleAt {
    /// Index into [`SimInfo::sweeps`].
    pub sweep: usize,
    /// The gaze recording replayed; `None` for the rows that use no gaze.
    pub recording: Option<usize>,
    pub frame: usize,
    /// The target vessel; `None` for the zero row's union of every vessel.
    pub vessel: Option<u8>,
}

/// One simulated sample of Table I: which row scored it, where, in which column and how.
#[derive(Debug, Clone, Copy)]
struct SimSample {
    row: Row,
    at: SimSampleAt,
    column: Column,
    dice: f32,
}

/// Dice scores collected per row and column, and every simulated sample with where it was
/// scored (a table's mean alone cannot say which recording or which frames pulled it down).
#[derive(Debug, Default)]
pub struct DiceTable {
    scores: BTreeMap<(Row, Column), Vec<f64>>,
    sim_samples: Vec<SimSample>,
}

impl DiceTable {
    pub fn add(&mut self, row: Row, column: Column, dice: f32) {
        self.scores
            .entry((row, column))
            .or_default()
            .push(f64::from(dice));
    }

    /// Adds a simulated sample to `column` (its class column, or "sim all" for the zero row)
    /// and, for a class column, to "sim all" too.
    pub fn add_sim(&mut self, row: Row, column: Column, at: SimSampleAt, dice: f32) {
        self.add(row, column, dice);
        if column != Column::SimAll {
            self.add(row, Column::SimAll, dice);
        }
        self.sim_samples.push(SimSample {
            row,
            at,
            column,
            dice,
        });
    }

    pub fn summary(&self, row: Row, column: Column) -> Option<Summary> {
        self.scores.get(&(row, column)).and_then(|v| Summary::of(v))
    }
}

/// What was evaluated, for the reports' headers.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunInfo {
    pub models: BTreeMap<String, ModelInfo>,
    pub sim: Option<SimInfo>,
    pub real: Option<RealInfo>,
    pub command: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimInfo {
    pub dataset: String,
    /// Whose gaze is replayed: a profile name (russ_gaze::profiles) or the dataset's recordings.
    pub operator_profile: String,
    pub holdout_volunteers: Vec<usize>,
    pub holdout_rule: String,
    pub sweeps: Vec<String>,
    pub frame_stride: usize,
    pub recordings: Vec<String>,
    /// The history's gaze drift correction as replayed (`[history.drift_correction]`).
    pub drift_correction: String,
    /// Seconds of contact phase replayed, unscored, before each recording (`--contact-s`).
    pub contact_s: f64,
    /// Why the gaze rows are empty, when they are.
    pub gaze_missing: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RealInfo {
    pub dataset: String,
    pub split_rule: String,
    pub frames: usize,
    pub instances: usize,
    pub resize: String,
}

#[derive(Serialize)]
struct DiceJson<'a> {
    format: &'static str,
    version: u32,
    threshold: f32,
    empty_empty_dice: f32,
    std: &'static str,
    run: &'a RunInfo,
    rows: Vec<DiceRowJson>,
}

#[derive(Serialize)]
struct DiceRowJson {
    row: Row,
    label: &'static str,
    cells: BTreeMap<Column, Option<Summary>>,
}

fn write_file(path: &Path, text: &str) -> Result<(), EvalError> {
    std::fs::write(path, text).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn models_md(run: &RunInfo) -> String {
    let mut md =
        String::from("| role | model | trained | manifest validation Dice |\n|---|---|---|---|\n");
    for (role, m) in &run.models {
        let _ = writeln!(
            md,
            "| {role} | `{}` | {} | {} |",
            m.name,
            if m.trained {
                "yes"
            } else {
                "**no: its numbers mean nothing**"
            },
            m.validation_dice
                .map_or_else(|| "-".into(), |d| format!("{d:.3}"))
        );
    }
    md
}

fn sim_md(run: &RunInfo) -> String {
    let mut md = String::new();
    if let Some(sim) = &run.sim {
        let _ = writeln!(
            md,
            "- simulated: `{}`, held-out volunteers {:?} ({}); sweeps {}; every {} frame(s) \
             scored; operator: {}; gaze drift correction: {}; {}; recordings {}{}",
            sim.dataset,
            sim.holdout_volunteers,
            sim.holdout_rule,
            sim.sweeps.join(", "),
            sim.frame_stride,
            sim.operator_profile,
            sim.drift_correction,
            if sim.contact_s > 0.0 {
                format!(
                    "each recording scored after a contact phase of {} s (its first frames \
                     and gaze replayed unscored)",
                    sim.contact_s
                )
            } else {
                "each recording scored from a cold start (no contact phase)".into()
            },
            if sim.recordings.is_empty() {
                "none".into()
            } else {
                sim.recordings.join(", ")
            },
            sim.gaze_missing
                .as_ref()
                .map_or_else(String::new, |m| format!(" (gaze rows n/a: {m})"))
        );
    }
    if let Some(real) = &run.real {
        let _ = writeln!(
            md,
            "- real: `{}`, {}: {} frames, {} vessel instances; {}",
            real.dataset, real.split_rule, real.frames, real.instances, real.resize
        );
    }
    md
}

/// `dice_samples.csv`: one line per simulated sample, `row,sweep,recording,frame,vessel,
/// column,dice` (recording and vessel empty where the row has none).
fn samples_csv(run: &RunInfo, table: &DiceTable) -> String {
    let sweeps = run.sim.as_ref().map_or(&[][..], |s| &s.sweeps[..]);
    let mut csv = String::from("row,sweep,recording,frame,vessel,column,dice\n");
    for s in &table.sim_samples {
        let column = match s.column {
            Column::SimSuperficial => "superficial",
            Column::SimDeep => "deep",
            Column::SimAll => "all",
            Column::Real => "real",
        };
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{column},{:.6}",
            s.row.key(),
            sweeps.get(s.at.sweep).map_or("?", String::as_str),
            s.at.recording.map_or_else(String::new, |r| r.to_string()),
            s.at.frame,
            s.at.vessel.map_or_else(String::new, |v| v.to_string()),
            s.dice
        );
    }
    csv
}

/// Writes `dice.json`, `dice.md` and `dice_samples.csv` into `out`; returns the markdown.
pub fn write_dice(out: &Path, run: &RunInfo, table: &DiceTable) -> Result<String, EvalError> {
    let rows: Vec<DiceRowJson> = Row::ALL
        .iter()
        .map(|&row| DiceRowJson {
            row,
            label: row.label(),
            cells: Column::ALL
                .iter()
                .map(|&c| (c, table.summary(row, c)))
                .collect(),
        })
        .collect();
    let json = DiceJson {
        format: "russ-eval-dice",
        version: 1,
        threshold: 0.5,
        empty_empty_dice: 1.0,
        std: "population (ddof 0)",
        run,
        rows,
    };
    let text = serde_json::to_string_pretty(&json).map_err(|e| EvalError::Report(e.to_string()))?;
    write_file(&out.join("dice.json"), &(text + "\n"))?;

    let mut md = String::from("# Segmentation Dice (Table I)\n\n");
    md += &models_md(run);
    md += "\n";
    md += &sim_md(run);
    md += "\nDice of the mask thresholded at 0.5, mean ± std (population) (n samples). A sample \
           is one target vessel in one frame: in simulation every visible vessel (>= 4 px at the \
           segmenter's size) of every scored frame for the baseline and pseudo rows, and the \
           *intended* vessel of every scored frame of every evaluated gaze recording for the \
           gaze rows; on the real split every vessel instance. Superficial = vessels 1 and 3 \
           (its branch), deep = vessel 2. The U-Net cannot choose a vessel: its whole mask is \
           scored against the target. The zero-heatmap row is scored per frame against the \
           union of all vessels (its \"sim all\" and \"real\" cells). Two empty masks would \
           score 1; no sample has an empty target.\n\n";
    md += "| row |";
    for c in Column::ALL {
        let _ = write!(md, " {} |", c.label());
    }
    md += "\n|---|---|---|---|---|\n";
    for row in Row::ALL {
        let _ = write!(md, "| {} |", row.label());
        for c in Column::ALL {
            let cell = match (row, c) {
                (Row::Zero, Column::SimSuperficial | Column::SimDeep) => {
                    "(all vessels only)".into()
                }
                (r, Column::Real) if r.needs_gaze() => "n/a (no gaze on real images)".into(),
                _ => Summary::cell(table.summary(row, c), 3),
            };
            let _ = write!(md, " {cell} |");
        }
        md += "\n";
    }
    md += "\nEvery simulated sample, with its sweep, recording, frame and vessel: \
           `dice_samples.csv`.\n";
    let _ = writeln!(md, "\nCommand: `{}`", run.command);
    write_file(&out.join("dice.md"), &md)?;
    write_file(&out.join("dice_samples.csv"), &samples_csv(run, table))?;
    Ok(md)
}

/// Glance and switch statistics of one attention source.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FollowStats {
    pub glances: usize,
    pub false_switches: usize,
    pub switches: usize,
    pub followed: usize,
    pub latencies_ms: Vec<f64>,
    /// Every glance the attention followed, and every deliberate switch with its latency, named
    /// by recording and frame, so that a table's worst case can be replayed.
    pub false_switch_glances: Vec<GlanceAt>,
    pub switch_latencies: Vec<SwitchAt>,
    /// Frames whose intended vessel was visible, and of those, the frames attending it.
    pub frames_with_intention: usize,
    pub frames_on_intention: usize,
}

/// A glance the attention followed: recording (`sweep/rN`), its first frame and the glanced vessel.
#[derive(Debug, Clone, Serialize)]
pub struct GlanceAt {
    pub recording: String,
    pub frame: usize,
    pub frames: usize,
    pub glanced: u8,
}

/// A deliberate switch: recording, frame, new vessel and latency (`None`: missed).
#[derive(Debug, Clone, Serialize)]
pub struct SwitchAt {
    pub recording: String,
    pub frame: usize,
    pub to: u8,
    pub latency_ms: Option<f64>,
}

/// `estimator_frames.csv`: every replayed frame with the vessels that the statistics were
/// counted from, one line per recording and frame: `recording,frame,intended,intended_visible,
/// looked_at,raw_gaze,heuristic,learned,drift_x_px,drift_y_px,true_x_px,true_y_px` (vessel ids,
/// 0 for none; `intended_visible` 1 where the frame counts towards the frames on the intended
/// vessel; the drift correction in force and the operator's true calibration offset, px of the
/// history's heatmaps). Also gathers how far the correction was from the truth.
pub struct FrameTrace {
    csv: String,
    /// `|correction - truth|` of every frame with a correction in force, px.
    errors_px: Vec<f64>,
    /// `|truth|` of every frame, px: the error without a correction.
    true_px: Vec<f64>,
}

/// One recording's frames for [`FrameTrace::add_recording`], each slice one entry per frame.
pub struct RecordingFrames<'a> {
    pub recording: &'a str,
    pub intention: &'a [u8],
    pub intended_visible: &'a [bool],
    pub looked_at: &'a [u8],
    /// Each source's attended vessel per frame.
    pub attended: &'a BTreeMap<Source, Vec<u8>>,
    /// The drift correction in force, `[x, y]` px.
    pub drift_px: &'a [[f32; 2]],
    /// The recording's true calibration offset, `[x, y]` px.
    pub true_px: [f32; 2],
}

/// The header alone.
impl Default for FrameTrace {
    fn default() -> Self {
        let mut csv = String::from("recording,frame,intended,intended_visible,looked_at");
        for source in Source::ALL {
            csv += ",";
            csv += source.key();
        }
        csv += ",drift_x_px,drift_y_px,true_x_px,true_y_px\n";
        FrameTrace {
            csv,
            errors_px: Vec::new(),
            true_px: Vec::new(),
        }
    }
}

impl FrameTrace {
    /// Adds the frames of one recording (0 where `attended` has no such source or frame).
    pub fn add_recording(&mut self, r: &RecordingFrames) {
        let [tx, ty] = r.true_px;
        for (t, (&i, &l)) in r.intention.iter().zip(r.looked_at).enumerate() {
            let visible = r.intended_visible.get(t).copied().unwrap_or(false);
            let _ = write!(
                self.csv,
                "{},{t},{i},{},{l}",
                r.recording,
                u8::from(visible)
            );
            for source in Source::ALL {
                let a = r
                    .attended
                    .get(&source)
                    .and_then(|seq| seq.get(t))
                    .copied()
                    .unwrap_or(0);
                let _ = write!(self.csv, ",{a}");
            }
            let [dx, dy] = r.drift_px.get(t).copied().unwrap_or([0.0; 2]);
            let _ = writeln!(self.csv, ",{dx:.3},{dy:.3},{tx:.3},{ty:.3}");
            if [dx, dy] != [0.0; 2] {
                self.errors_px
                    .push(f64::from(dx - tx).hypot(f64::from(dy - ty)));
            }
            self.true_px.push(f64::from(tx).hypot(f64::from(ty)));
        }
    }

    fn drift_json(&self) -> serde_json::Value {
        serde_json::json!({
            "corrected_frames": self.errors_px.len(),
            "frames": self.true_px.len(),
            "error_median_px": median(&self.errors_px),
            "error_p90_px": quantile(&self.errors_px, 0.9),
            "true_offset_median_px": median(&self.true_px),
        })
    }

    fn drift_md(&self) -> String {
        let px = |v: Option<f64>| v.map_or_else(|| "n/a".into(), |v| format!("{v:.2} px"));
        format!(
            "Drift correction against the operators' true calibration offsets (`drift_*` and \
             `true_*` of `estimator_frames.csv`, the learned estimator's replay): a correction \
             in force in {} of {} frames, off the truth by {} at the median and {} at the 90th \
             percentile; uncorrected, the gaze is off by {} at the median.\n",
            self.errors_px.len(),
            self.true_px.len(),
            px(median(&self.errors_px)),
            px(quantile(&self.errors_px, 0.9)),
            px(median(&self.true_px)),
        )
    }
}

/// Which attention the statistics are of. Serialised as its [`Source::key`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Source {
    RawGaze,
    Heuristic,
    Learned,
}

impl Serialize for Source {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.key())
    }
}

impl Source {
    pub const ALL: [Source; 3] = [Source::RawGaze, Source::Heuristic, Source::Learned];

    /// The name in `estimator.json` and `estimator_frames.csv`.
    fn key(self) -> &'static str {
        match self {
            Source::RawGaze => "raw_gaze",
            Source::Heuristic => "heuristic",
            Source::Learned => "learned",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Source::RawGaze => "raw gaze heatmap",
            Source::Heuristic => "dwell-time heuristic",
            Source::Learned => "learned estimator",
        }
    }
}

#[derive(Serialize)]
struct SourceJson<'a> {
    source: Source,
    label: &'static str,
    false_switch_rate: Option<f64>,
    missed_switches: usize,
    latency_ms: Option<Summary>,
    latency_median_ms: Option<f64>,
    on_intention_fraction: Option<f64>,
    #[serde(flatten)]
    stats: &'a FollowStats,
}

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// The `q` quantile of `values` (the scan report's [`percentile`]), `None` when empty.
fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    (!sorted.is_empty()).then(|| percentile(&sorted, q))
}

fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let mid = sorted.len() / 2;
    Some(if sorted.len().is_multiple_of(2) {
        (sorted[mid - 1] + sorted[mid]) / 2.0
    } else {
        sorted[mid]
    })
}

/// Followed glances named in `estimator.md` per source (raw gaze follows nearly all of them).
const LISTED_GLANCES: usize = 6;

/// The slowest (or missed) switch and the glances followed, as one markdown line.
fn where_md(stats: &FollowStats) -> String {
    let slowest = stats
        .switch_latencies
        .iter()
        .max_by(|a, b| {
            let key = |s: &SwitchAt| s.latency_ms.unwrap_or(f64::INFINITY);
            key(a).total_cmp(&key(b))
        })
        .map_or_else(
            || "no switches".to_string(),
            |s| match s.latency_ms {
                Some(ms) => format!(
                    "slowest switch {} frame {} to vessel {} ({ms:.0} ms)",
                    s.recording, s.frame, s.to
                ),
                None => format!(
                    "switch {} frame {} to vessel {} missed",
                    s.recording, s.frame, s.to
                ),
            },
        );
    let mut glances: Vec<String> = stats
        .false_switch_glances
        .iter()
        .take(LISTED_GLANCES)
        .map(|g| {
            format!(
                "{} frame {} (vessel {}, {} frames)",
                g.recording, g.frame, g.glanced, g.frames
            )
        })
        .collect();
    if stats.false_switch_glances.len() > LISTED_GLANCES {
        glances.push(format!(
            "{} more",
            stats.false_switch_glances.len() - LISTED_GLANCES
        ));
    }
    if glances.is_empty() {
        format!("{slowest}; no glance followed")
    } else {
        format!("{slowest}; glances followed: {}", glances.join(", "))
    }
}

/// Writes `estimator.json` and `estimator.md`; returns the markdown.
pub fn write_estimator(
    out: &Path,
    run: &RunInfo,
    stats: &BTreeMap<Source, FollowStats>,
    frames: &FrameTrace,
) -> Result<String, EvalError> {
    write_file(&out.join("estimator_frames.csv"), &frames.csv)?;
    let empty = FollowStats::default();
    let sources: Vec<SourceJson> = Source::ALL
        .iter()
        .map(|&source| {
            let s = stats.get(&source).unwrap_or(&empty);
            SourceJson {
                source,
                label: source.label(),
                false_switch_rate: ratio(s.false_switches, s.glances),
                missed_switches: s.switches - s.followed,
                latency_ms: Summary::of(&s.latencies_ms),
                latency_median_ms: median(&s.latencies_ms),
                on_intention_fraction: ratio(s.frames_on_intention, s.frames_with_intention),
                stats: s,
            }
        })
        .collect();
    let json = serde_json::json!({
        "format": "russ-eval-estimator",
        "version": 1,
        "definitions": {
            "attended_vessel": "vessel whose ground-truth mask holds the largest share of the attention mass; none if the attention maximum < 0.1",
            "glance": "maximal run of frames where gaze_target is a visible vessel other than the (constant) intention, except the gaze still on the previously intended vessel after a deliberate switch, until it first reaches the new one (reaction time, not a glance)",
            "false_switch": "the attended vessel equals the glanced one for >= 3 consecutive frames within the glance",
            "switch_latency": "time from a deliberate switch of the intention to the first of >= 10 consecutive frames attending the new intention (before the next switch); missed if none",
        },
        "run": run,
        "sources": sources,
        "drift_correction_error": frames.drift_json(),
    });
    let text = serde_json::to_string_pretty(&json).map_err(|e| EvalError::Report(e.to_string()))?;
    write_file(&out.join("estimator.json"), &(text + "\n"))?;

    let mut md = String::from("# Attention over time: glances and deliberate switches\n\n");
    md += &models_md(run);
    md += "\n";
    md += &sim_md(run);
    md += "\nPer frame, the attended vessel is the vessel whose ground-truth mask holds the \
           largest share of the attention mass (none if the attention maximum < 0.1). A glance \
           is a run of frames in which the operator looks at a visible vessel other than the \
           intended one (intention constant), except that after a deliberate switch the gaze \
           still on the old vessel until it first reaches the new one is the reaction time, no \
           glance; it is a false switch when the attended vessel is the glanced one for >= 3 consecutive frames within it. Switch latency: from a \
           deliberate switch of intention to the first of >= 10 consecutive frames attending \
           the new vessel (missed if that never happens before the next switch or the end). \
           Raw gaze: the raw gaze heatmap of the frame, upsampled. Every frame of a recording \
           is replayed (history window of the last 64 gaze heatmaps and fed-back masks).\n\n\
           | attention | false switches / glances | rate | switches followed / switches | \
           latency ms mean ± std (n) | median ms | frames on the intended vessel |\n\
           |---|---|---|---|---|---|---|\n";
    for s in &sources {
        let pct =
            |v: Option<f64>| v.map_or_else(|| "n/a".into(), |v| format!("{:.1} %", v * 100.0));
        let _ = writeln!(
            md,
            "| {} | {} / {} | {} | {} / {} | {} | {} | {} |",
            s.label,
            s.stats.false_switches,
            s.stats.glances,
            pct(s.false_switch_rate),
            s.stats.followed,
            s.stats.switches,
            Summary::cell(s.latency_ms, 0),
            s.latency_median_ms
                .map_or_else(|| "n/a".into(), |m| format!("{m:.0}")),
            pct(s.on_intention_fraction),
        );
    }
    md += "\nWhere (recording and first frame; every switch and every followed glance are in \
           `estimator.json`, every frame's attended vessels in `estimator_frames.csv`):\n\n";
    for s in &sources {
        let _ = writeln!(md, "- {}: {}", s.label, where_md(s.stats));
    }
    md += "\n";
    md += &frames.drift_md();
    let _ = writeln!(md, "\nCommand: `{}`", run.command);
    write_file(&out.join("estimator.md"), &md)?;
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_is_mean_and_population_std() {
        let s = Summary::of(&[1.0, 0.0, 1.0, 0.0]).unwrap();
        assert_eq!((s.mean, s.std, s.n), (0.5, 0.5, 4));
        assert!(Summary::of(&[]).is_none());
    }

    /// The Dice the evaluation scores with (russ-vision's, at threshold 0.5 for f32).
    #[test]
    fn dice_perfect_disjoint_and_empty_empty_convention() {
        use russ_vision::dice;
        let a = [1u8, 1, 0, 0];
        assert_eq!(dice(&a, &a).unwrap(), 1.0);
        assert_eq!(dice(&a, &[0u8, 0, 1, 1]).unwrap(), 0.0);
        // Two empty masks agree perfectly: 1 (never reached here: every target is non-empty).
        assert_eq!(dice(&[0u8; 4], &[0u8; 4]).unwrap(), 1.0);
        // An empty prediction of a non-empty target scores 0.
        assert_eq!(dice(&[0u8; 4], &a).unwrap(), 0.0);
        // Half overlap: 2 * 1 / (2 + 2).
        assert_eq!(dice(&a, &[0u8, 1, 1, 0]).unwrap(), 0.5);
    }

    #[test]
    fn median_of_even_and_odd_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
    }
}
