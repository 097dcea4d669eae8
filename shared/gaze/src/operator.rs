//! A simulated sonographer's gaze, for the embedded simulation and for making gaze datasets.
//!
//! The operator fixates the vessel they intend to follow, with fixation durations of
//! 290 +/- 155 ms (the paper's figure from Henderson et al.), truncated below at 100 ms, and
//! small saccades between landing points on that vessel. Now and then (a Poisson process of
//! `glance_rate_hz`) the next fixation is a glance: at another visible vessel, or at a random
//! point of the image, for a shorter time, after which the gaze returns. Blinks (a Poisson
//! process) make the tracker report invalid samples; dropouts lose samples altogether. Every
//! sample carries white tracker noise, and every point a constant calibration offset. The
//! intended vessel follows a schedule, for example vessel 1 and then vessel 2 from the
//! bifurcation on. Everything is drawn from one ChaCha8 stream seeded by `seed`, so a given
//! parameter set and frame sequence always give the same gaze.

use crate::mapping::ScreenMapping;
use crate::sample::TrackerSample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp, StandardNormal};
use russ_core::validate::{Problems, Validate, key};

/// A vessel visible in the current frame (from the simulator's ground truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisibleVessel {
    /// Vessel id, as in the intention schedule.
    pub id: u8,
    /// Centroid of the vessel's cross-section, `[x, y]` px of the frame.
    pub centroid_px: [f32; 2],
}

/// From `from_time_s` on the operator intends `vessel_id`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct IntentionSwitch {
    /// Time since the first simulated frame, s.
    pub from_time_s: f64,
    /// The vessel intended from then on.
    pub vessel_id: u8,
}

/// Habits of one simulated operator (config section `gaze.operator`).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorParams {
    /// Tracker sample rate, Hz. Default 120 (trackers in this use run at 60-133 Hz).
    pub tracker_rate_hz: f64,
    /// Mean fixation duration, ms. Default 290.
    pub fixation_mean_ms: f64,
    /// Standard deviation of the fixation duration, ms. Default 155.
    pub fixation_sd_ms: f64,
    /// Shortest fixation, ms (the normal is truncated here). Default 100.
    pub fixation_min_ms: f64,
    /// Duration of a saccade between fixations, ms. Default 40.
    pub saccade_ms: f64,
    /// Standard deviation of a fixation's landing point around the target's centroid, per axis,
    /// mm (the amplitude of the small saccades over the vessel). Default 0.8.
    pub saccade_amplitude_mm: f64,
    /// Constant calibration offset of this operator, `[x, y]`, mm. Default [1.2, -0.8].
    pub calibration_offset_mm: [f64; 2],
    /// Tracker noise, standard deviation per axis and sample, px. Default 1.5.
    pub sample_noise_px: f64,
    /// Glances per second (Poisson rate). Default 0.3.
    pub glance_rate_hz: f64,
    /// Mean glance duration, ms. Default 250.
    pub glance_mean_ms: f64,
    /// Standard deviation of the glance duration, ms (truncated at 80 ms). Default 80.
    pub glance_sd_ms: f64,
    /// Fraction of glances that go to a random image point instead of another vessel (always
    /// the case when no other vessel is visible). Default 0.3.
    pub glance_elsewhere_fraction: f64,
    /// Blinks per second (Poisson rate). Default 0.25 (15 per minute).
    pub blink_rate_hz: f64,
    /// Blink duration: samples are invalid for this long, ms. Default 150.
    pub blink_ms: f64,
    /// Probability that a sample is lost altogether. Default 0.01.
    pub dropout_probability: f64,
    /// Intention schedule, by increasing `from_time_s`; before the first entry the first
    /// entry's vessel is intended. Default: vessel 1 throughout.
    pub schedule: Vec<IntentionSwitch>,
    /// Seed of the operator's random stream. Default 1.
    pub seed: u64,
}

impl Default for OperatorParams {
    fn default() -> Self {
        Self {
            tracker_rate_hz: 120.0,
            fixation_mean_ms: 290.0,
            fixation_sd_ms: 155.0,
            fixation_min_ms: 100.0,
            saccade_ms: 40.0,
            saccade_amplitude_mm: 0.8,
            calibration_offset_mm: [1.2, -0.8],
            sample_noise_px: 1.5,
            glance_rate_hz: 0.3,
            glance_mean_ms: 250.0,
            glance_sd_ms: 80.0,
            glance_elsewhere_fraction: 0.3,
            blink_rate_hz: 0.25,
            blink_ms: 150.0,
            dropout_probability: 0.01,
            schedule: vec![IntentionSwitch {
                from_time_s: 0.0,
                vessel_id: 1,
            }],
            seed: 1,
        }
    }
}

impl Validate for OperatorParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(
            key(at, "tracker_rate_hz"),
            self.tracker_rate_hz,
            10.0,
            2000.0,
        );
        problems.range(
            key(at, "fixation_mean_ms"),
            self.fixation_mean_ms,
            10.0,
            10_000.0,
        );
        problems.range(
            key(at, "fixation_sd_ms"),
            self.fixation_sd_ms,
            0.0,
            10_000.0,
        );
        problems.range(
            key(at, "fixation_min_ms"),
            self.fixation_min_ms,
            1.0,
            10_000.0,
        );
        problems.range(key(at, "saccade_ms"), self.saccade_ms, 0.0, 1000.0);
        problems.range(
            key(at, "saccade_amplitude_mm"),
            self.saccade_amplitude_mm,
            0.0,
            100.0,
        );
        for (axis, v) in ["x", "y"].iter().zip(self.calibration_offset_mm) {
            problems.range(
                key(at, &format!("calibration_offset_mm.{axis}")),
                v,
                -100.0,
                100.0,
            );
        }
        problems.range(
            key(at, "sample_noise_px"),
            self.sample_noise_px,
            0.0,
            1000.0,
        );
        problems.range(key(at, "glance_rate_hz"), self.glance_rate_hz, 0.0, 10.0);
        problems.range(
            key(at, "glance_mean_ms"),
            self.glance_mean_ms,
            10.0,
            10_000.0,
        );
        problems.range(key(at, "glance_sd_ms"), self.glance_sd_ms, 0.0, 10_000.0);
        problems.range(
            key(at, "glance_elsewhere_fraction"),
            self.glance_elsewhere_fraction,
            0.0,
            1.0,
        );
        problems.range(key(at, "blink_rate_hz"), self.blink_rate_hz, 0.0, 5.0);
        problems.range(key(at, "blink_ms"), self.blink_ms, 0.0, 5000.0);
        problems.range(
            key(at, "dropout_probability"),
            self.dropout_probability,
            0.0,
            1.0,
        );
        if self.schedule.is_empty() {
            problems.push(key(at, "schedule"), "[]", "at least one intention switch");
        }
        for (i, switch) in self.schedule.iter().enumerate() {
            problems.range(
                key(at, &format!("schedule[{i}].from_time_s")),
                switch.from_time_s,
                0.0,
                1e7,
            );
        }
        for (i, pair) in self.schedule.windows(2).enumerate() {
            let increasing = pair[1].from_time_s.partial_cmp(&pair[0].from_time_s)
                == Some(std::cmp::Ordering::Greater);
            if !increasing {
                problems.push(
                    key(at, &format!("schedule[{}].from_time_s", i + 1)),
                    pair[1].from_time_s,
                    format!(
                        "a time after schedule[{i}].from_time_s = {}",
                        pair[0].from_time_s
                    ),
                );
            }
        }
    }
}

/// One simulated tracker sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimulatedGaze {
    /// Sample time, ns (the frame clock of the simulation).
    pub timestamp_ns: i64,
    /// Gaze point `[x, y]`, px of the frame; `None` during a blink.
    pub pixel_xy: Option<[f32; 2]>,
    /// The vessel the current fixation (or the saccade towards it) is on; 0 when it is on an
    /// image point (a glance elsewhere, or the intended vessel out of view). Ground truth of
    /// where the operator looks, whatever the calibration offset and noise.
    pub target_vessel: u8,
}

impl SimulatedGaze {
    /// The sample as a tracker would send it for a screen layout `mapping` (whose pixel grid
    /// must be the frame's), so simulated gaze can go through the datagram path.
    pub fn to_tracker_sample(&self, mapping: &ScreenMapping) -> TrackerSample {
        match self.pixel_xy {
            Some(p) => TrackerSample::gaze(self.timestamp_ns, mapping.to_screen(p)),
            None => TrackerSample::invalid(self.timestamp_ns),
        }
    }
}

/// What the operator meant during one frame interval (ground truth for training and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OperatorTruth {
    /// Vessel intended at the start of the interval.
    pub intended_vessel: u8,
    /// Whether that vessel is among the visible ones.
    pub intended_visible: bool,
    /// Whether any sample of the interval belonged to a glance.
    pub glancing: bool,
}

/// What a fixation is on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    /// A vessel, followed as it moves; `offset_px` is the landing point relative to it.
    Vessel { id: u8, offset_px: [f32; 2] },
    /// A fixed image point (a glance elsewhere, or the intended vessel not visible).
    Point([f32; 2]),
}

/// The simulated operator; call [`step`](Self::step) once per frame interval, in time order.
#[derive(Debug, Clone)]
pub struct OperatorModel {
    params: OperatorParams,
    rng: ChaCha8Rng,
    sample_period_ns: f64,
    /// Time of the first frame: the schedule's zero.
    start_ns: Option<i64>,
    /// Index of the next tracker sample since `start_ns`.
    next_sample: u64,
    target: Target,
    glancing: bool,
    fixation_end_ns: i64,
    saccade_from_px: [f32; 2],
    saccade_end_ns: i64,
    /// Last target point (vessel centroid plus landing offset), px.
    last_target_px: [f32; 2],
    /// Last eye position without tracker noise, px: where the next saccade starts.
    last_eye_px: [f32; 2],
    next_glance_ns: i64,
    blink_start_ns: i64,
    blink_end_ns: i64,
    glances: u64,
    blinks: u64,
}

/// Size and spacing of the frame the vessels are given in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameGeometry {
    /// `[width, height]`, px.
    pub size_px: [f32; 2],
    /// `[x, y]` pixel spacing, mm per px.
    pub spacing_mm: [f32; 2],
}

impl OperatorModel {
    /// An operator with `params` (validated here).
    pub fn new(params: OperatorParams) -> Result<Self, crate::GazeParamsError> {
        crate::ingest::check_params(&params, "operator")?;
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            sample_period_ns: 1e9 / params.tracker_rate_hz,
            params,
            start_ns: None,
            next_sample: 0,
            target: Target::Point([0.0, 0.0]),
            glancing: false,
            fixation_end_ns: i64::MIN,
            saccade_from_px: [0.0, 0.0],
            saccade_end_ns: i64::MIN,
            last_target_px: [0.0, 0.0],
            last_eye_px: [0.0, 0.0],
            next_glance_ns: 0,
            blink_start_ns: i64::MAX,
            blink_end_ns: i64::MIN,
            glances: 0,
            blinks: 0,
        })
    }

    /// Glances started so far.
    pub fn glances(&self) -> u64 {
        self.glances
    }

    /// Blinks started so far.
    pub fn blinks(&self) -> u64 {
        self.blinks
    }

    /// The vessel intended `t_s` seconds after the first frame.
    pub fn intended_at(&self, t_s: f64) -> u8 {
        let schedule = &self.params.schedule;
        schedule
            .iter()
            .rev()
            .find(|s| s.from_time_s <= t_s)
            .unwrap_or(&schedule[0])
            .vessel_id
    }

    /// Emits into `out` (appending) the samples whose times fall in `[t_start_ns, t_end_ns)`,
    /// given the vessels visible in that frame, and returns what the operator meant.
    pub fn step(
        &mut self,
        t_start_ns: i64,
        t_end_ns: i64,
        vessels: &[VisibleVessel],
        frame: FrameGeometry,
        out: &mut Vec<SimulatedGaze>,
    ) -> OperatorTruth {
        let start = match self.start_ns {
            Some(start) => start,
            None => {
                self.start_ns = Some(t_start_ns);
                self.next_glance_ns = t_start_ns + self.exp_delay_ns(self.params.glance_rate_hz);
                self.blink_start_ns = t_start_ns + self.exp_delay_ns(self.params.blink_rate_hz);
                t_start_ns
            }
        };
        let intended = self.intended_at((t_start_ns - start) as f64 * 1e-9);
        let mut glancing = false;
        loop {
            let t = start + (self.next_sample as f64 * self.sample_period_ns).round() as i64;
            if t >= t_end_ns {
                break;
            }
            self.next_sample += 1;
            if t < t_start_ns {
                continue;
            }
            while t >= self.fixation_end_ns {
                self.next_fixation(t, vessels, frame);
            }
            glancing |= self.glancing;
            let position = self.position_at(t, vessels, frame);
            let blinking = self.advance_blink(t);
            if self.rng.random::<f64>() < self.params.dropout_probability {
                continue;
            }
            out.push(SimulatedGaze {
                timestamp_ns: t,
                pixel_xy: (!blinking).then_some(position),
                target_vessel: match self.target {
                    // A vessel that left the view holds the gaze at its last point.
                    Target::Vessel { id, .. } if vessels.iter().any(|v| v.id == id) => id,
                    _ => 0,
                },
            });
        }
        OperatorTruth {
            intended_vessel: intended,
            intended_visible: vessels.iter().any(|v| v.id == intended),
            glancing,
        }
    }

    /// Exponential waiting time of a Poisson process of `rate_hz`, ns (never for rate 0).
    fn exp_delay_ns(&mut self, rate_hz: f64) -> i64 {
        match Exp::new(rate_hz) {
            Ok(exp) if rate_hz > 0.0 => (exp.sample(&mut self.rng) * 1e9) as i64,
            _ => i64::MAX / 2,
        }
    }

    /// A normal duration truncated below at `min_ms` (by redrawing), ns.
    fn duration_ns(&mut self, mean_ms: f64, sd_ms: f64, min_ms: f64) -> i64 {
        let mut ms = min_ms;
        for _ in 0..16 {
            let z: f64 = self.rng.sample(StandardNormal);
            let candidate = mean_ms + sd_ms * z;
            if candidate >= min_ms {
                ms = candidate;
                break;
            }
        }
        (ms * 1e6) as i64
    }

    /// Chooses the next fixation starting at `t`: a glance when one is due, else the intended
    /// vessel, with a saccade from the current position.
    fn next_fixation(&mut self, t: i64, vessels: &[VisibleVessel], frame: FrameGeometry) {
        let start = self.start_ns.unwrap_or(t);
        let intended = self.intended_at((t - start) as f64 * 1e-9);
        let was_glancing = self.glancing;
        let first_fixation = self.fixation_end_ns == i64::MIN;
        if first_fixation {
            // Before anything is seen the operator looks at the middle of the image.
            self.last_target_px = [frame.size_px[0] / 2.0, frame.size_px[1] / 2.0];
            self.last_eye_px = self.last_target_px;
        }
        let glance_due = !was_glancing && t >= self.next_glance_ns;
        let duration = if glance_due {
            self.glancing = true;
            self.glances += 1;
            let others: usize = vessels.iter().filter(|v| v.id != intended).count();
            let elsewhere =
                others == 0 || self.rng.random::<f64>() < self.params.glance_elsewhere_fraction;
            self.target = if elsewhere {
                Target::Point([
                    self.rng.random::<f32>() * frame.size_px[0],
                    self.rng.random::<f32>() * frame.size_px[1],
                ])
            } else {
                let pick = self.rng.random_range(0..others);
                let id = vessels
                    .iter()
                    .filter(|v| v.id != intended)
                    .nth(pick)
                    .map_or(intended, |v| v.id);
                Target::Vessel {
                    id,
                    offset_px: self.landing_offset_px(frame),
                }
            };
            self.duration_ns(self.params.glance_mean_ms, self.params.glance_sd_ms, 80.0)
        } else {
            if was_glancing {
                self.glancing = false;
                self.next_glance_ns = t + self.exp_delay_ns(self.params.glance_rate_hz);
            }
            self.target = match vessels.iter().find(|v| v.id == intended) {
                Some(_) => Target::Vessel {
                    id: intended,
                    offset_px: self.landing_offset_px(frame),
                },
                // Not in view: the operator keeps looking where the vessel was last seen.
                None => Target::Point(self.last_target_px),
            };
            let (mean, sd, min) = (
                self.params.fixation_mean_ms,
                self.params.fixation_sd_ms,
                self.params.fixation_min_ms,
            );
            self.duration_ns(mean, sd, min)
        };
        self.saccade_from_px = self.last_eye_px;
        // The first fixation starts where the eye already is; later ones after a saccade.
        self.saccade_end_ns = if first_fixation {
            t
        } else {
            t + (self.params.saccade_ms * 1e6) as i64
        };
        self.fixation_end_ns = self.saccade_end_ns + duration;
    }

    /// Landing point of a fixation relative to its vessel's centroid, px.
    fn landing_offset_px(&mut self, frame: FrameGeometry) -> [f32; 2] {
        let amplitude = self.params.saccade_amplitude_mm;
        let mut axis = |spacing_mm: f32| {
            let z: f64 = self.rng.sample(StandardNormal);
            (amplitude * z / f64::from(spacing_mm)) as f32
        };
        [axis(frame.spacing_mm[0]), axis(frame.spacing_mm[1])]
    }

    /// Gaze position at `t`: the fixation target (or the saccade towards it), plus the
    /// calibration offset and tracker noise.
    fn position_at(&mut self, t: i64, vessels: &[VisibleVessel], frame: FrameGeometry) -> [f32; 2] {
        let target = match self.target {
            Target::Vessel { id, offset_px } => match vessels.iter().find(|v| v.id == id) {
                Some(v) => [
                    v.centroid_px[0] + offset_px[0],
                    v.centroid_px[1] + offset_px[1],
                ],
                None => self.last_target_px,
            },
            Target::Point(p) => p,
        };
        self.last_target_px = target;
        let calibrated = [
            target[0]
                + (self.params.calibration_offset_mm[0] / f64::from(frame.spacing_mm[0])) as f32,
            target[1]
                + (self.params.calibration_offset_mm[1] / f64::from(frame.spacing_mm[1])) as f32,
        ];
        let eye = if t < self.saccade_end_ns {
            let saccade_ns = (self.params.saccade_ms * 1e6).max(1.0);
            let progress = 1.0 - (self.saccade_end_ns - t) as f64 / saccade_ns;
            let s = progress.clamp(0.0, 1.0) as f32;
            [
                self.saccade_from_px[0] + s * (calibrated[0] - self.saccade_from_px[0]),
                self.saccade_from_px[1] + s * (calibrated[1] - self.saccade_from_px[1]),
            ]
        } else {
            calibrated
        };
        self.last_eye_px = eye;
        let noise = self.params.sample_noise_px;
        let zx: f64 = self.rng.sample(StandardNormal);
        let zy: f64 = self.rng.sample(StandardNormal);
        [eye[0] + (noise * zx) as f32, eye[1] + (noise * zy) as f32]
    }

    /// Whether `t` is inside a blink; schedules the next blink when one ends.
    fn advance_blink(&mut self, t: i64) -> bool {
        if t >= self.blink_start_ns {
            self.blinks += 1;
            self.blink_end_ns = self.blink_start_ns + (self.params.blink_ms * 1e6) as i64;
            self.blink_start_ns = self.blink_end_ns + self.exp_delay_ns(self.params.blink_rate_hz);
        }
        t < self.blink_end_ns
    }
}
