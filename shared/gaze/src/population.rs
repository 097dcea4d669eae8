//! A population of simulated operators: each gaze recording of a training dataset drawn with
//! its own habits (`russ dataset sim --operator-population`), so that an estimator trained on
//! it meets many operators and trackers rather than one.
//!
//! Every habit is drawn uniformly from a range that spans what eye-tracking studies report for
//! people and remote trackers (docs/ARCHITECTURE.md, "The simulated operator", cites them); the
//! calibration error is drawn as an angle of visual angle in a uniform direction, because that
//! is how trackers' accuracy is reported. The named evaluation profiles
//! ([`crate::profiles`]) are single operators inside these ranges, no recording using one of
//! their parameter sets, except in two habits, which measure how an estimator copes with an
//! operator beyond any it was trained on: `calibration-offset`'s 1.5 degrees lie beyond the 1.2
//! degrees the population draws (the accuracy of a fair calibration; 0.5-1 degree for a good
//! one), and `long-glances`' glances (380 ms on average) beyond its longest (320 ms).

use crate::operator::OperatorParams;
use crate::profiles::offset_in_image_mm;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::ops::RangeInclusive;

/// The habits one recording's operator was drawn with (`index.json`
/// `gaze.recordings[].habits`); the rest of [`OperatorParams`] is the dataset's operator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorHabits {
    pub fixation_mean_ms: f64,
    pub fixation_sd_ms: f64,
    pub saccade_ms: f64,
    pub saccade_amplitude_mm: f64,
    pub calibration_offset_mm: [f64; 2],
    pub sample_noise_px: f64,
    pub glance_rate_hz: f64,
    pub glance_mean_ms: f64,
    pub glance_sd_ms: f64,
    pub glance_elsewhere_fraction: f64,
    pub blink_rate_hz: f64,
    pub blink_ms: f64,
    pub dropout_probability: f64,
}

impl OperatorHabits {
    /// `base` with these habits (its schedule, seed and tracker rate kept).
    pub fn apply(&self, base: &OperatorParams) -> OperatorParams {
        OperatorParams {
            fixation_mean_ms: self.fixation_mean_ms,
            fixation_sd_ms: self.fixation_sd_ms,
            // A short fixation is at most this fraction of the mean (the default's 100 of 290).
            fixation_min_ms: base.fixation_min_ms.min(0.4 * self.fixation_mean_ms),
            saccade_ms: self.saccade_ms,
            saccade_amplitude_mm: self.saccade_amplitude_mm,
            calibration_offset_mm: self.calibration_offset_mm,
            sample_noise_px: self.sample_noise_px,
            glance_rate_hz: self.glance_rate_hz,
            glance_mean_ms: self.glance_mean_ms,
            glance_sd_ms: self.glance_sd_ms,
            glance_elsewhere_fraction: self.glance_elsewhere_fraction,
            blink_rate_hz: self.blink_rate_hz,
            blink_ms: self.blink_ms,
            dropout_probability: self.dropout_probability,
            ..base.clone()
        }
    }
}

/// The ranges the habits are drawn from.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorPopulation {
    /// Mean fixation duration, ms: reading 225-250, search 275, scene viewing 330 (Rayner 1998),
    /// widened to slow and hurried readers of an image.
    pub fixation_mean_ms: RangeInclusive<f64>,
    /// Standard deviation of the fixation duration as a fraction of its mean (the paper's
    /// 155 of 290 is 0.53).
    pub fixation_sd_fraction: RangeInclusive<f64>,
    /// Saccade duration, ms (20-35 for small saccades, longer for larger ones; Rayner 1998).
    pub saccade_ms: RangeInclusive<f64>,
    /// Fixation landing jitter per axis, mm.
    pub saccade_amplitude_mm: RangeInclusive<f64>,
    /// Magnitude of the systematic calibration error, degrees of visual angle (0.5-1 under good
    /// conditions, worse away from the calibration points; Holmqvist et al. 2012). A calibration
    /// error much beyond a vessel's radius defeats the segmenter itself, which needs attention
    /// on the vessel (raw gaze 1.5 degrees off scores Dice 0.18).
    pub calibration_error_deg: RangeInclusive<f64>,
    /// Tracker noise per axis and sample, px.
    pub sample_noise_px: RangeInclusive<f64>,
    /// Glances per second.
    pub glance_rate_hz: RangeInclusive<f64>,
    /// Mean glance duration, ms. Longer glances than these are hard to tell from a switch in
    /// the time a switch may take (models/training/RUNS.md, run 14).
    pub glance_mean_ms: RangeInclusive<f64>,
    /// Standard deviation of the glance duration as a fraction of its mean.
    pub glance_sd_fraction: RangeInclusive<f64>,
    /// Fraction of glances to a random image point.
    pub glance_elsewhere_fraction: RangeInclusive<f64>,
    /// Blinks per second (4.5-26 a minute; Bentivoglio et al. 1997).
    pub blink_rate_hz: RangeInclusive<f64>,
    /// Blink duration, ms (100-400).
    pub blink_ms: RangeInclusive<f64>,
    /// Fraction of samples lost.
    pub dropout_probability: RangeInclusive<f64>,
}

impl Default for OperatorPopulation {
    fn default() -> Self {
        Self {
            fixation_mean_ms: 180.0..=450.0,
            fixation_sd_fraction: 0.3..=0.55,
            saccade_ms: 25.0..=65.0,
            saccade_amplitude_mm: 0.4..=1.8,
            calibration_error_deg: 0.0..=1.2,
            sample_noise_px: 0.5..=3.5,
            glance_rate_hz: 0.1..=0.7,
            glance_mean_ms: 150.0..=320.0,
            glance_sd_fraction: 0.2..=0.35,
            glance_elsewhere_fraction: 0.1..=0.5,
            blink_rate_hz: 0.08..=0.45,
            blink_ms: 100.0..=350.0,
            dropout_probability: 0.0..=0.06,
        }
    }
}

impl OperatorPopulation {
    /// One operator's habits.
    pub fn draw(&self, rng: &mut impl Rng) -> OperatorHabits {
        let mut u = |r: &RangeInclusive<f64>| rng.random_range(r.clone());
        let fixation_mean_ms = u(&self.fixation_mean_ms);
        let fixation_sd_ms = fixation_mean_ms * u(&self.fixation_sd_fraction);
        let saccade_ms = u(&self.saccade_ms);
        let saccade_amplitude_mm = u(&self.saccade_amplitude_mm);
        let calibration_error_deg = u(&self.calibration_error_deg);
        let direction = u(&(0.0..=std::f64::consts::TAU));
        let sample_noise_px = u(&self.sample_noise_px);
        let glance_rate_hz = u(&self.glance_rate_hz);
        let glance_mean_ms = u(&self.glance_mean_ms);
        let glance_sd_ms = glance_mean_ms * u(&self.glance_sd_fraction);
        OperatorHabits {
            fixation_mean_ms,
            fixation_sd_ms,
            saccade_ms,
            saccade_amplitude_mm,
            calibration_offset_mm: offset_in_image_mm(
                calibration_error_deg,
                [direction.cos(), direction.sin()],
            ),
            sample_noise_px,
            glance_rate_hz,
            glance_mean_ms,
            glance_sd_ms,
            glance_elsewhere_fraction: u(&self.glance_elsewhere_fraction),
            blink_rate_hz: u(&self.blink_rate_hz),
            blink_ms: u(&self.blink_ms),
            dropout_probability: u(&self.dropout_probability),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profiles::{PROFILES, visual_angle_deg};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use russ_core::validate::{Problems, Validate};

    #[test]
    fn drawn_operators_are_valid_and_differ() {
        let population = OperatorPopulation::default();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let draws: Vec<_> = (0..200).map(|_| population.draw(&mut rng)).collect();
        for habits in &draws {
            let mut problems = Problems::default();
            habits
                .apply(&OperatorParams::default())
                .validate("drawn", &mut problems);
            assert!(problems.is_empty(), "{habits:?}: {problems:?}");
        }
        assert!(draws.windows(2).all(|w| w[0] != w[1]));
        let errors_deg: Vec<f64> = draws
            .iter()
            .map(|h| visual_angle_deg(h.calibration_offset_mm))
            .collect();
        let most_deg = *population.calibration_error_deg.end();
        for &e in &errors_deg {
            assert!(
                (0.0..=most_deg + 1e-9).contains(&e),
                "calibration error {e} degrees"
            );
        }
        assert!(errors_deg.iter().any(|&e| e > 0.8 * most_deg));
    }

    #[test]
    fn the_evaluation_profiles_lie_inside_the_population_but_the_longest_glances_and_the_calibration_error()
     {
        let p = OperatorPopulation::default();
        let within = |r: &RangeInclusive<f64>, v: f64| r.contains(&v);
        for profile in PROFILES {
            let o = profile.params();
            let error_deg = visual_angle_deg(o.calibration_offset_mm);
            let checks = [
                (
                    "fixation_mean_ms",
                    within(&p.fixation_mean_ms, o.fixation_mean_ms),
                ),
                ("saccade_ms", within(&p.saccade_ms, o.saccade_ms)),
                (
                    "saccade_amplitude_mm",
                    within(&p.saccade_amplitude_mm, o.saccade_amplitude_mm),
                ),
                (
                    "sample_noise_px",
                    within(&p.sample_noise_px, o.sample_noise_px),
                ),
                (
                    "glance_rate_hz",
                    within(&p.glance_rate_hz, o.glance_rate_hz),
                ),
                (
                    "glance_mean_ms",
                    (profile.name == "long-glances") != within(&p.glance_mean_ms, o.glance_mean_ms),
                ),
                ("blink_rate_hz", within(&p.blink_rate_hz, o.blink_rate_hz)),
                ("blink_ms", within(&p.blink_ms, o.blink_ms)),
                (
                    "dropout_probability",
                    within(&p.dropout_probability, o.dropout_probability),
                ),
                (
                    "calibration error",
                    (profile.name == "calibration-offset")
                        != within(&p.calibration_error_deg, error_deg),
                ),
            ];
            for (name, inside) in checks {
                assert!(
                    inside,
                    "profile {}: {name} outside the population",
                    profile.name
                );
            }
        }
    }
}
