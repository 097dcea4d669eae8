//! The scan's figures from a [`Recording`]: what `summary.json` holds and the series the
//! report plots (`docs/ARCHITECTURE.md`, scan report).
//!
//! Ground truth comes from the recording's simulator topics: which vessel a mask followed is
//! the simulated vessel whose true centroid lies nearest the mask's target (within
//! [`FOLLOW_TOLERANCE_MM`]); the intention is the simulated operator's. Without them (a lab
//! recording) the tracking and reconstruction figures are absent, not zero.

use super::recording::Recording;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use russ_core::Stage;
use russ_recorder::{MaskRecord, RobotStateRecord};
use russ_robot::control::ScanPhase;
use russ_sim::Phantom;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A mask follows the simulated vessel whose true centroid is nearest its target, if that is
/// closer than this; otherwise it follows none.
pub const FOLLOW_TOLERANCE_MM: f64 = 4.0;
/// After an intention switch the lateral error is not judged for this long (the acceptance's
/// window for the switch itself).
pub const SWITCH_GRACE_S: f64 = 3.0;
/// A switch is complete once this many consecutive masks follow the new vessel.
pub const SWITCH_SETTLED_MASKS: usize = 5;
/// A stretch of the sweep counts as covered when a reconstructed point of the intended
/// vessel, at most this far from its true centre line, lies in it.
pub const COVERAGE_ERROR_MM: f64 = 1.0;
/// The length of one stretch of the sweep for the coverage, mm.
pub const COVERAGE_BIN_MM: f64 = 1.0;

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EndToEnd {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: u64,
    pub budget_misses: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScanFigures {
    pub completed: bool,
    pub length_mm: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyFigures {
    /// Capture to the first command computed from the frame, the controller's own table.
    pub e2e: EndToEnd,
    /// Each stage's processing time, from the table of the service of that stage (the
    /// estimator's chain is off the critical path, so the masks' own traces seldom carry it).
    pub stages: BTreeMap<String, Spread>,
    pub budget_ms: f64,
    /// Capture to the operator display's present, from the display's table; `null` when the
    /// system ran without one.
    pub capture_to_display: Option<Spread>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ControlFigures {
    pub period_us: Spread,
    pub rx_to_tx_us: Spread,
    /// Robot states recorded (one per FRI cycle the controller answered or missed).
    pub cycles: u64,
    pub lost_cycles: u64,
    pub session_drops: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanP95 {
    pub mean: f64,
    pub p95: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
}

impl MeanStd {
    /// `mean <plus_minus> std`, to 0.01.
    pub fn show(&self, plus_minus: &str) -> String {
        format!("{:.2} {plus_minus} {:.2}", self.mean, self.std)
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingFigures {
    /// `|lateral position|` of the followed vessel's true centroid in the image, during the
    /// sweep, outside [`SWITCH_GRACE_S`] after each intention switch.
    pub lateral_error_mm: Option<MeanP95>,
    /// The longest time from an intention switch to the masks settling on the new vessel;
    /// `None` when the recording has no switch during the sweep, or one never settled.
    pub switch_delay_s: Option<f64>,
    /// Intention switches during the sweep, and how many of them settled.
    pub intention_switches: u64,
    pub switches_settled: u64,
    /// Changes of the followed vessel during the sweep to one the operator did not intend,
    /// outside [`SWITCH_GRACE_S`] after an intention switch.
    pub false_switches: u64,
    /// Of those, the ones while the operator glanced.
    pub false_switches_in_glances: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceFigures {
    /// `|d_c|` during the sweep: how far the confidence map's centre line is off the image
    /// centre (the orientation law drives it to 0).
    pub dc_mm: MeanStd,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ReconstructionFigures {
    /// Mean distance of the reconstructed centroids from their vessel's true centre line.
    pub mean_error_mm: Option<f64>,
    /// Fraction of the sweep's length with a reconstructed point of the intended vessel.
    pub coverage: Option<f64>,
    pub points: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordingFigures {
    /// Frame and simulator-truth sequence numbers missing from the file.
    pub dropped: u64,
    pub frames: u64,
    pub masks: u64,
}

/// The paper's Table II: `|d_c|` of each scan without and with the orientation correction
/// (`russ demo --compare-no-correction`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TableII {
    pub sweeps: Vec<TableIIRow>,
}

/// One sweep of [`TableII`]: the operator's seed, and `|d_c|` of the scan without and with the
/// correction, mm.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TableIIRow {
    pub seed: u64,
    pub without_correction_mm: MeanStd,
    pub with_correction_mm: MeanStd,
}

impl TableII {
    /// The table as text, one sweep a line, as the paper prints it (mean +- std).
    pub fn text(&self) -> String {
        let mut text =
            String::from("Table II, |d_c| during the sweep: without correction | with correction");
        for (i, row) in self.sweeps.iter().enumerate() {
            text += &format!(
                "\n  sweep {} (seed {}): {} mm | {} mm",
                i + 1,
                row.seed,
                row.without_correction_mm.show("+-"),
                row.with_correction_mm.show("+-")
            );
        }
        text
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub recording_file: String,
    pub scan: ScanFigures,
    pub latency_ms: LatencyFigures,
    pub control: ControlFigures,
    pub tracking: TrackingFigures,
    pub confidence: ConfidenceFigures,
    pub reconstruction: ReconstructionFigures,
    pub recording: RecordingFigures,
    /// Service restarts the supervisor made during the recording.
    pub restarts: u64,
    /// With `russ demo --compare-no-correction` only.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub table_ii: Option<TableII>,
}

/// The vessel a mask's target is: the one of `vessels` (each with its true centroid, `[lateral,
/// depth]` mm in the image) nearest the target's centroid, if within [`FOLLOW_TOLERANCE_MM`].
pub fn followed_vessel<V>(
    target_centroid_mm: [f32; 2],
    vessels: impl Iterator<Item = (V, [f32; 2])>,
) -> Option<V> {
    vessels
        .map(|(v, c)| {
            let dx = f64::from(c[0] - target_centroid_mm[0]);
            let dz = f64::from(c[1] - target_centroid_mm[1]);
            (v, dx.hypot(dz))
        })
        .filter(|(_, d)| *d <= FOLLOW_TOLERANCE_MM)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(v, _)| v)
}

/// One mask of the sweep, placed in time and judged against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaskPoint {
    /// Since the scan started, s.
    pub t_s: f64,
    pub scanned_mm: f64,
    pub phase: Option<ScanPhase>,
    pub intended: u8,
    pub glancing: bool,
    /// 0: none.
    pub followed: u8,
    /// The followed vessel's true lateral position in the image.
    pub lateral_mm: Option<f64>,
    pub d_c_mm: f64,
    /// Per stage (grabber .. segmenter) processing, and capture to segmenter done, ms.
    pub stage_ms: [Option<f64>; Stage::COUNT],
    pub capture_to_mask_ms: Option<f64>,
}

/// A reconstructed vessel point in the phantom frame, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VesselPoint {
    /// The vessel the mask followed, and the one the operator intended.
    pub vessel: u8,
    pub intended: u8,
    pub p_mm: [f64; 3],
    pub error_mm: f64,
}

/// What the plots draw.
pub struct Series {
    pub masks: Vec<MaskPoint>,
    /// `(t_s, force_z_n, setpoint_n)` at 100 Hz.
    pub force: Vec<(f64, f64, f64)>,
    pub intention_switches_s: Vec<f64>,
    pub false_switches_s: Vec<f64>,
    pub points: Vec<VesselPoint>,
    /// True centre lines over the sweep, per vessel id, mm (phantom frame).
    pub centre_lines: BTreeMap<u8, Vec<[f64; 3]>>,
    /// Scan phases as `(from_s, to_s, phase)`.
    pub phases: Vec<(f64, f64, ScanPhase)>,
}

pub struct Analysis {
    pub summary: Summary,
    pub series: Series,
}

/// The `q` quantile of the ascending `sorted` (the nearest of `(n - 1) q`), 0 when empty.
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

fn mean_std(v: &[f64]) -> MeanStd {
    if v.is_empty() {
        return MeanStd::default();
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
    MeanStd {
        mean,
        std: var.sqrt(),
    }
}

fn phase_of(state: &RobotStateRecord) -> Option<ScanPhase> {
    ScanPhase::from_code(state.scan_state)
}

/// The robot state at or just before `t_ns`.
fn state_at(states: &[RobotStateRecord], t_ns: u64) -> Option<&RobotStateRecord> {
    let i = states.partition_point(|s| s.t_ns <= t_ns);
    states.get(i.checked_sub(1)?)
}

fn stage_ms(mask: &MaskRecord, stage: Stage) -> Option<f64> {
    let i = 2 * stage as usize;
    let (received, done) = (mask.stamps_ns[i], mask.stamps_ns[i + 1]);
    (received != 0 && done >= received).then(|| (done - received) as f64 * 1e-6)
}

fn pose(position: [f64; 3], xyzw: [f64; 4]) -> Isometry3<f64> {
    let [x, y, z, w] = xyzw;
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    )
}

/// The newest row `row` of `process`'s latency tables.
fn newest_row<'a>(
    recording: &'a Recording,
    process: &str,
    row: &str,
) -> Option<&'a russ_recorder::LatencyRecord> {
    recording
        .latency
        .iter()
        .filter(|r| r.process == process && r.row == row)
        .max_by_key(|r| r.t_ns)
}

fn spread_ms(r: Option<&russ_recorder::LatencyRecord>, scale: f64) -> Spread {
    r.map_or(Spread::default(), |r| Spread {
        p50: r.p50_ns as f64 * scale,
        p99: r.p99_ns as f64 * scale,
        max: r.max_ns as f64 * scale,
    })
}

/// Sequence numbers missing between the first and the last of `seqs` (ascending).
fn missing(seqs: impl Iterator<Item = u64>) -> u64 {
    let mut previous: Option<u64> = None;
    let mut gaps = 0;
    for seq in seqs {
        if let Some(p) = previous {
            gaps += seq.saturating_sub(p + 1);
        }
        previous = Some(seq);
    }
    gaps
}

pub fn analyse(recording: &Recording) -> Analysis {
    let states = &recording.states;
    let code = |p: ScanPhase| p.code();
    let start = states
        .iter()
        .find(|s| s.scan_state == code(ScanPhase::Approach))
        .or(states.first());
    let t0_ns = start.map_or(0, |s| s.t_ns);
    let secs = |t_ns: u64| (t_ns as f64 - t0_ns as f64) * 1e-9;

    let mut phases: Vec<(f64, f64, ScanPhase)> = Vec::new();
    for s in states {
        let (Some(phase), t) = (phase_of(s), secs(s.t_ns)) else {
            continue;
        };
        match phases.last_mut() {
            Some(last) if last.2 == phase => last.1 = t,
            _ => phases.push((t, t, phase)),
        }
    }
    let sweep = |p: Option<ScanPhase>| p == Some(ScanPhase::Scan);
    let completed = states.iter().any(|s| s.scan_state == code(ScanPhase::Done));
    let swept: Vec<&RobotStateRecord> = states.iter().filter(|s| sweep(phase_of(s))).collect();
    let scan = ScanFigures {
        completed,
        length_mm: swept.iter().map(|s| s.scanned_m * 1e3).fold(0.0, f64::max),
        duration_s: match (
            start,
            states
                .iter()
                .find(|s| s.scan_state == code(ScanPhase::Done)),
        ) {
            (Some(a), Some(b)) => secs(b.t_ns) - secs(a.t_ns),
            (Some(_), None) => states.last().map_or(0.0, |s| secs(s.t_ns)),
            _ => 0.0,
        },
    };

    let mut force = Vec::new();
    let mut next_t = f64::MIN;
    for s in states {
        let t = secs(s.t_ns);
        if t >= next_t {
            force.push((t, s.force_z_n, s.force_setpoint_n));
            next_t = t + 0.01;
        }
    }

    // Masks against the truth.
    let mut masks = Vec::with_capacity(recording.masks.len());
    for m in &recording.masks {
        let done_ns = m.stamps_ns[2 * Stage::Segmenter as usize + 1].max(m.capture_ns);
        let state = state_at(states, done_ns);
        let operator = recording.operator.get(&m.seq);
        let truth = recording.truth.get(&m.seq);
        let followed = match (m.target_found, truth) {
            (true, Some(truth)) => followed_vessel(
                m.target_centroid_mm,
                truth.vessels.iter().map(|v| (v, v.centroid_mm)),
            ),
            _ => None,
        };
        masks.push(MaskPoint {
            t_s: secs(m.capture_ns),
            scanned_mm: state.map_or(0.0, |s| s.scanned_m * 1e3),
            phase: state.and_then(phase_of),
            intended: operator.map_or(0, |o| o.intended_vessel),
            glancing: operator.is_some_and(|o| o.glancing),
            followed: followed.map_or(0, |v| v.id),
            lateral_mm: followed.map(|v| f64::from(v.centroid_mm[0])),
            d_c_mm: f64::from(m.confidence_d_c_mm),
            stage_ms: std::array::from_fn(|i| stage_ms(m, Stage::ALL[i])),
            capture_to_mask_ms: (done_ns > m.capture_ns)
                .then(|| (done_ns - m.capture_ns) as f64 * 1e-6),
        });
    }
    let in_sweep: Vec<&MaskPoint> = masks.iter().filter(|m| sweep(m.phase)).collect();
    let has_truth = !recording.truth.is_empty() && !recording.operator.is_empty();

    // Intention switches during the sweep, and how long the masks took to follow.
    let mut switches = Vec::new();
    for pair in in_sweep.windows(2) {
        if pair[0].intended != 0 && pair[1].intended != pair[0].intended {
            switches.push((pair[1].t_s, pair[1].intended));
        }
    }
    let mut delays = Vec::new();
    for &(t_switch, vessel) in &switches {
        let after: Vec<&&MaskPoint> = in_sweep.iter().filter(|m| m.t_s >= t_switch).collect();
        let settled = after
            .windows(SWITCH_SETTLED_MASKS)
            .find(|w| w.iter().all(|m| m.followed == vessel))
            .map(|w| w[0].t_s - t_switch);
        delays.extend(settled);
    }
    let mut false_switches_s = Vec::new();
    let mut in_glances = 0;
    let mut followed_before = 0u8;
    let switching = |t: f64| {
        switches
            .iter()
            .any(|&(at, _)| t >= at && t < at + SWITCH_GRACE_S)
    };
    for m in &in_sweep {
        if m.followed == 0 {
            continue;
        }
        // Within the grace after an intention switch a change back is part of the switch.
        if followed_before != 0
            && m.followed != followed_before
            && m.followed != m.intended
            && !switching(m.t_s)
        {
            false_switches_s.push(m.t_s);
            in_glances += u64::from(m.glancing);
        }
        followed_before = m.followed;
    }
    let judged: Vec<f64> = in_sweep
        .iter()
        .filter(|m| !switching(m.t_s))
        .filter_map(|m| m.lateral_mm.map(f64::abs))
        .collect();
    let tracking = TrackingFigures {
        lateral_error_mm: (has_truth && !judged.is_empty()).then(|| {
            let s = sorted(judged.clone());
            MeanP95 {
                mean: mean_std(&s).mean,
                p95: percentile(&s, 0.95),
            }
        }),
        switch_delay_s: (!switches.is_empty() && delays.len() == switches.len())
            .then(|| delays.iter().copied().fold(0.0, f64::max)),
        intention_switches: switches.len() as u64,
        switches_settled: delays.len() as u64,
        false_switches: false_switches_s.len() as u64,
        false_switches_in_glances: in_glances,
    };

    let dc: Vec<f64> = in_sweep.iter().map(|m| m.d_c_mm.abs()).collect();
    let (points, centre_lines, reconstruction) = reconstruct(recording, &masks);

    let e2e = newest_row(recording, "controller", "end-to-end");
    let stages = Stage::ALL
        .iter()
        .filter_map(|s| {
            newest_row(recording, s.name(), s.name())
                .map(|r| (s.name().to_string(), spread_ms(Some(r), 1e-6)))
        })
        .collect();
    let budget_ms = e2e.map_or(recording.config.system.budget_ms, |r| {
        r.budget_ns as f64 * 1e-6
    });
    let capture_to_display =
        newest_row(recording, "display", "capture->display").map(|r| spread_ms(Some(r), 1e-6));
    let latency = LatencyFigures {
        capture_to_display,
        e2e: e2e.map_or(EndToEnd::default(), |r| EndToEnd {
            p50: r.p50_ns as f64 * 1e-6,
            p99: r.p99_ns as f64 * 1e-6,
            p999: r.p999_ns as f64 * 1e-6,
            max: r.max_ns as f64 * 1e-6,
            count: r.count,
            budget_misses: r.misses,
        }),
        stages,
        budget_ms,
    };

    // Counters restart with a restarted controller: add up each run's increase.
    let mut lost_cycles = 0;
    for pair in states.windows(2) {
        lost_cycles += pair[1].lost_packets.saturating_sub(pair[0].lost_packets);
    }
    let mut drops_by_pid: BTreeMap<u32, u64> = BTreeMap::new();
    for h in recording.link_health.iter().filter(|h| h.side == 1) {
        let d = drops_by_pid.entry(h.pid).or_default();
        *d = (*d).max(h.session_drops);
    }
    let control = ControlFigures {
        period_us: spread_ms(newest_row(recording, "controller-loop", "fri period"), 1e-3),
        rx_to_tx_us: spread_ms(
            newest_row(recording, "controller-loop", "fri recv->send"),
            1e-3,
        ),
        cycles: states.len() as u64,
        lost_cycles,
        session_drops: drops_by_pid.values().sum(),
    };
    let restarts = recording
        .events
        .iter()
        .filter(|e| e.message.contains(" restarted (pid "))
        .count() as u64;
    let summary = Summary {
        recording_file: recording.path.display().to_string(),
        scan,
        latency_ms: latency,
        control,
        tracking,
        confidence: ConfidenceFigures {
            dc_mm: mean_std(&dc),
        },
        reconstruction,
        recording: RecordingFigures {
            dropped: missing(recording.frames.keys().copied())
                + missing(recording.truth.keys().copied()),
            frames: recording.frames.len() as u64,
            masks: recording.masks.len() as u64,
        },
        restarts,
        table_ii: None,
    };
    Analysis {
        summary,
        series: Series {
            masks,
            force,
            intention_switches_s: switches.iter().map(|s| s.0).collect(),
            false_switches_s,
            points,
            centre_lines,
            phases,
        },
    }
}

type Reconstructed = (
    Vec<VesselPoint>,
    BTreeMap<u8, Vec<[f64; 3]>>,
    ReconstructionFigures,
);

/// Each sweep mask's target centroid placed in the phantom frame by its frame's probe pose
/// (the controller's measured pose, as in a lab) and the config's phantom placement, and its
/// distance from the followed vessel's true centre line.
fn reconstruct(recording: &Recording, masks: &[MaskPoint]) -> Reconstructed {
    let none = (
        Vec::new(),
        BTreeMap::new(),
        ReconstructionFigures::default(),
    );
    if recording.truth.is_empty() {
        return none;
    }
    let Ok(phantom) = Phantom::new(&recording.config.sim.phantom) else {
        return none;
    };
    let base_to_phantom = recording.config.robot.sim.phantom_in_base().inverse();
    let mut points = Vec::new();
    for (m, record) in masks.iter().zip(&recording.masks) {
        if m.phase != Some(ScanPhase::Scan) || m.followed == 0 {
            continue;
        }
        let Some(frame) = recording.frames.get(&record.seq).filter(|f| f.pose_valid) else {
            continue;
        };
        let probe = pose(frame.probe_position_m, frame.probe_orientation_xyzw);
        let [x_mm, z_mm] = record.target_centroid_mm;
        let in_probe = Point3::new(f64::from(x_mm) * 1e-3, 0.0, f64::from(z_mm) * 1e-3);
        let p = base_to_phantom * (probe * in_probe);
        let Some(error_m) = phantom
            .vessel(m.followed)
            .and_then(|v| v.distance_m(phantom.skin(), &p))
        else {
            continue;
        };
        points.push(VesselPoint {
            vessel: m.followed,
            intended: m.intended,
            p_mm: [p.x * 1e3, p.y * 1e3, p.z * 1e3],
            error_mm: error_m * 1e3,
        });
    }
    if points.is_empty() {
        return none;
    }
    let (y_min, y_max) = points.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.p_mm[1]), b.max(p.p_mm[1]))
    });
    let mut centre_lines = BTreeMap::new();
    for v in phantom.vessels() {
        let line: Vec<[f64; 3]> = (0..=200)
            .filter_map(|i| {
                let y = (y_min + (y_max - y_min) * f64::from(i) / 200.0) * 1e-3;
                phantom
                    .vessel_centre_m(v.id, y)
                    .map(|c| [c.x * 1e3, c.y * 1e3, c.z * 1e3])
            })
            .collect();
        if !line.is_empty() {
            centre_lines.insert(v.id, line);
        }
    }
    // Coverage along the sweep: the intended vessel's points near its centre line.
    let bins = (((y_max - y_min) / COVERAGE_BIN_MM).ceil() as usize).max(1);
    let mut covered = vec![false; bins];
    for p in &points {
        if p.vessel == p.intended && p.error_mm <= COVERAGE_ERROR_MM {
            let bin = (((p.p_mm[1] - y_min) / COVERAGE_BIN_MM) as usize).min(bins - 1);
            covered[bin] = true;
        }
    }
    let mean = points.iter().map(|p| p.error_mm).sum::<f64>() / points.len() as f64;
    let figures = ReconstructionFigures {
        mean_error_mm: Some(mean),
        coverage: Some(covered.iter().filter(|&&c| c).count() as f64 / bins as f64),
        points: points.len() as u64,
    };
    (points, centre_lines, figures)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_counts_the_numbers_skipped_between_neighbours() {
        assert_eq!(missing([3, 4, 7, 8, 10].into_iter()), 3);
        assert_eq!(missing(std::iter::empty()), 0);
    }

    #[test]
    fn percentile_picks_the_nearest_rank() {
        let v = sorted((1..=100).map(f64::from).collect());
        assert_eq!(percentile(&v, 0.5), 51.0);
        assert_eq!(percentile(&v, 0.95), 95.0);
        assert_eq!(percentile(&v, 1.0), 100.0);
    }
}
