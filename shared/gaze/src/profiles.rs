//! Named simulated operators for evaluating intention estimators beyond the operator they were
//! trained on (`russ eval estimator --operator-profile NAME`, `russ dataset sim
//! --operator-profile NAME`).
//!
//! `training` is [`OperatorParams::default`], the operator of the single-operator datasets.
//! Every other profile changes habits the estimator must not depend on, to values inside the
//! ranges that eye-tracking studies report (docs/ARCHITECTURE.md, "The simulated operator",
//! cites them). No training recording uses one of their parameter sets; each is one operator
//! inside the ranges of the training population ([`crate::population`]) but for the glance
//! durations of `long-glances` and the calibration error of `calibration-offset`, which are
//! beyond them.

use crate::operator::OperatorParams;

/// One named operator model.
#[derive(Debug, Clone, Copy)]
pub struct OperatorProfile {
    /// Name on the command line.
    pub name: &'static str,
    /// What differs from the training operator, in one line.
    pub summary: &'static str,
    params: fn() -> OperatorParams,
}

impl OperatorProfile {
    /// The profile's operator habits (the schedule and seed are set per recording).
    pub fn params(&self) -> OperatorParams {
        (self.params)()
    }
}

/// Viewing distance of the operator's screen the calibration profile assumes, mm.
pub const VIEWING_DISTANCE_MM: f64 = 650.0;
/// How much larger than life the default display shows the image: the 38 x 40 mm image fills
/// 676 x 712 px of the 1024 x 800 px window (above the status strip), 183 mm wide on a 0.27 mm/px
/// monitor (24 inches, 1920 px).
pub const DISPLAY_MAGNIFICATION: f64 = 4.8;
/// Systematic calibration error of the `calibration-offset` profile, degrees of visual angle.
pub const CALIBRATION_ERROR_DEG: f64 = 1.5;

/// An offset of `degrees` of visual angle on the screen, in mm of the image, along `[x, y]`
/// `direction` (normalised here).
pub fn offset_in_image_mm(degrees: f64, direction: [f64; 2]) -> [f64; 2] {
    let on_screen_mm = VIEWING_DISTANCE_MM * degrees.to_radians().tan();
    let in_image_mm = on_screen_mm / DISPLAY_MAGNIFICATION;
    let norm = direction[0].hypot(direction[1]);
    [
        in_image_mm * direction[0] / norm,
        in_image_mm * direction[1] / norm,
    ]
}

/// The visual angle, degrees, of an offset of `offset_mm` in the image (the inverse of
/// [`offset_in_image_mm`]).
pub fn visual_angle_deg(offset_mm: [f64; 2]) -> f64 {
    let on_screen_mm = offset_mm[0].hypot(offset_mm[1]) * DISPLAY_MAGNIFICATION;
    (on_screen_mm / VIEWING_DISTANCE_MM).atan().to_degrees()
}

/// Every profile, `training` first.
pub const PROFILES: [OperatorProfile; 6] = [
    OperatorProfile {
        name: "training",
        summary: "the operator of the training data (OperatorParams::default)",
        params: OperatorParams::default,
    },
    OperatorProfile {
        name: "long-glances",
        summary: "glances twice as frequent (0.6 Hz) and half again as long (380 +/- 110 ms)",
        params: || OperatorParams {
            glance_rate_hz: 0.6,
            glance_mean_ms: 380.0,
            glance_sd_ms: 110.0,
            ..OperatorParams::default()
        },
    },
    OperatorProfile {
        name: "slow-switches",
        summary: "long fixations (420 +/- 200 ms) and slow saccades (60 ms): the gaze leaves \
                  for a new vessel later after the decision",
        params: || OperatorParams {
            fixation_mean_ms: 420.0,
            fixation_sd_ms: 200.0,
            saccade_ms: 60.0,
            ..OperatorParams::default()
        },
    },
    OperatorProfile {
        name: "fast-switches",
        summary: "short fixations (200 +/- 70 ms, min 80 ms) and quick saccades (30 ms)",
        params: || OperatorParams {
            fixation_mean_ms: 200.0,
            fixation_sd_ms: 70.0,
            fixation_min_ms: 80.0,
            saccade_ms: 30.0,
            ..OperatorParams::default()
        },
    },
    OperatorProfile {
        name: "noisy-tracker",
        summary: "twice the fixation jitter (1.6 mm) and tracker noise (3 px), blinks at 0.4 Hz \
                  of 300 ms, 5 % of samples lost",
        params: || OperatorParams {
            saccade_amplitude_mm: 1.6,
            sample_noise_px: 3.0,
            blink_rate_hz: 0.4,
            blink_ms: 300.0,
            dropout_probability: 0.05,
            ..OperatorParams::default()
        },
    },
    OperatorProfile {
        name: "calibration-offset",
        summary: "a systematic calibration error of 1.5 degrees (2.8, 2.1 mm in the image)",
        params: || OperatorParams {
            calibration_offset_mm: offset_in_image_mm(CALIBRATION_ERROR_DEG, [0.8, 0.6]),
            ..OperatorParams::default()
        },
    },
];

/// The profile called `name`.
pub fn profile(name: &str) -> Result<&'static OperatorProfile, UnknownProfile> {
    PROFILES
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| UnknownProfile(name.to_string()))
}

/// No profile has this name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("no operator profile `{0}`; the profiles are: {names}", names = names())]
pub struct UnknownProfile(pub String);

fn names() -> String {
    PROFILES
        .iter()
        .map(|p| p.name)
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use russ_core::validate::{Problems, Validate};

    #[test]
    fn every_profile_is_valid_and_all_but_training_differ_from_it() {
        let training = OperatorParams::default();
        for (i, p) in PROFILES.iter().enumerate() {
            let mut problems = Problems::default();
            p.params().validate(p.name, &mut problems);
            assert!(problems.is_empty(), "{}: {problems:?}", p.name);
            assert_eq!(i == 0, p.params() == training, "{}", p.name);
        }
        assert_eq!(PROFILES[0].name, "training");
    }

    #[test]
    fn an_unknown_name_is_refused_with_the_list() {
        let e = profile("sleepy").unwrap_err();
        assert!(e.to_string().contains("`sleepy`"), "{e}");
        assert!(e.to_string().contains("long-glances"), "{e}");
        assert_eq!(profile("noisy-tracker").unwrap().name, "noisy-tracker");
    }

    #[test]
    fn one_and_a_half_degrees_is_about_three_millimetres_of_the_image_and_back() {
        let [x, y] = offset_in_image_mm(1.5, [0.8, 0.6]);
        let magnitude = x.hypot(y);
        // 650 mm * tan(1.5 deg) = 17.0 mm on the screen, / 4.8.
        assert!((magnitude - 3.546).abs() < 0.01, "{magnitude}");
        assert!((y / x - 0.75).abs() < 1e-9);
        assert!((visual_angle_deg([x, y]) - 1.5).abs() < 1e-9);
    }
}
