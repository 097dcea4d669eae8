//! The simulated operator: gaze near the intended vessel, glances and blinks at their rates,
//! intention switching on schedule, determinism.

use russ_gaze::{
    FrameGeometry, IntentionSwitch, OperatorModel, OperatorParams, SimulatedGaze, VisibleVessel,
};

const FRAME_NS: i64 = 33_333_333;
const GEOMETRY: FrameGeometry = FrameGeometry {
    size_px: [256.0, 256.0],
    spacing_mm: [0.15, 0.15],
};
const VESSEL_1: [f32; 2] = [80.0, 100.0];
const VESSEL_2: [f32; 2] = [180.0, 150.0];

struct Run {
    samples: Vec<SimulatedGaze>,
    truth: Vec<(i64, u8, bool)>,
    model: OperatorModel,
}

/// Runs `seconds` of 30 fps frames with both vessels visible and fixed.
fn run(params: OperatorParams, seconds: f64) -> Run {
    let mut model = OperatorModel::new(params).unwrap();
    let vessels = [
        VisibleVessel {
            id: 1,
            centroid_px: VESSEL_1,
        },
        VisibleVessel {
            id: 2,
            centroid_px: VESSEL_2,
        },
    ];
    let mut samples = Vec::new();
    let mut truth = Vec::new();
    let frames = (seconds * 30.0) as i64;
    let t0 = 1_000_000_000;
    for f in 0..frames {
        let start = t0 + f * FRAME_NS;
        let t = model.step(start, start + FRAME_NS, &vessels, GEOMETRY, &mut samples);
        truth.push((start, t.intended_vessel, t.glancing));
    }
    Run {
        samples,
        truth,
        model,
    }
}

fn distance_mm(p: [f32; 2], q: [f32; 2]) -> f32 {
    let dx = (p[0] - q[0]) * GEOMETRY.spacing_mm[0];
    let dy = (p[1] - q[1]) * GEOMETRY.spacing_mm[1];
    (dx * dx + dy * dy).sqrt()
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[test]
fn gaze_stays_near_the_intended_vessel() {
    let r = run(OperatorParams::default(), 30.0);
    let d: Vec<f32> = r
        .samples
        .iter()
        .filter_map(|s| s.pixel_xy)
        .map(|p| distance_mm(p, VESSEL_1))
        .collect();
    // Calibration offset 1.44 mm, landing scatter 0.8 mm, noise 0.23 mm per axis.
    let m = median(d);
    assert!(m < 3.0, "median distance to the intended vessel {m} mm");
    // The vessels are 16.8 mm apart; most samples are on vessel 1.
    let near_other = r
        .samples
        .iter()
        .filter_map(|s| s.pixel_xy)
        .filter(|&p| distance_mm(p, VESSEL_2) < 4.0)
        .count();
    assert!(near_other > 0, "some glances go to the other vessel");
    assert!(
        near_other * 10 < r.samples.len(),
        "{near_other} of {}",
        r.samples.len()
    );
}

#[test]
fn samples_come_at_the_tracker_rate_minus_dropouts() {
    let params = OperatorParams {
        dropout_probability: 0.1,
        ..OperatorParams::default()
    };
    let r = run(params, 20.0);
    let expected = 20.0 * 120.0 * 0.9;
    let n = r.samples.len() as f64;
    assert!((n - expected).abs() < 0.05 * expected, "{n} samples");
    assert!(
        r.samples
            .windows(2)
            .all(|w| w[1].timestamp_ns > w[0].timestamp_ns)
    );
}

#[test]
fn glances_happen_at_the_configured_rate() {
    let params = OperatorParams {
        glance_rate_hz: 0.5,
        ..OperatorParams::default()
    };
    let seconds = 200.0;
    let r = run(params, seconds);
    // A glance waits for the current fixation (mean 0.33 s with its saccade) to end and lasts
    // about 0.29 s, during which no new one starts: about 0.5 / (1 + 0.5 * 0.45) per second.
    let rate = r.model.glances() as f64 / seconds;
    assert!((0.3..0.55).contains(&rate), "glance rate {rate} Hz");
    let glancing_frames = r.truth.iter().filter(|t| t.2).count();
    assert!(glancing_frames > 0);
    let none = run(
        OperatorParams {
            glance_rate_hz: 0.0,
            ..OperatorParams::default()
        },
        20.0,
    );
    assert_eq!(none.model.glances(), 0);
}

#[test]
fn blinks_produce_missing_samples() {
    let params = OperatorParams {
        blink_rate_hz: 0.5,
        blink_ms: 150.0,
        dropout_probability: 0.0,
        ..OperatorParams::default()
    };
    let seconds = 100.0;
    let r = run(params, seconds);
    let invalid = r.samples.iter().filter(|s| s.pixel_xy.is_none()).count();
    let fraction = invalid as f64 / r.samples.len() as f64;
    // 0.5 blinks/s of 0.15 s each, renewal after each blink: 0.075 / (1 + 0.075).
    assert!(
        (0.04..0.11).contains(&fraction),
        "invalid fraction {fraction}"
    );
    let blink_rate = r.model.blinks() as f64 / seconds;
    assert!(
        (0.35..0.65).contains(&blink_rate),
        "blink rate {blink_rate}"
    );
    // Missing samples come in runs of about 150 ms = 18 samples.
    let mut longest = 0;
    let mut run_len = 0;
    for s in &r.samples {
        run_len = if s.pixel_xy.is_none() { run_len + 1 } else { 0 };
        longest = longest.max(run_len);
    }
    assert!((15..=19).contains(&longest), "longest blink run {longest}");
    let no_blinks = run(
        OperatorParams {
            blink_rate_hz: 0.0,
            ..OperatorParams::default()
        },
        20.0,
    );
    assert!(no_blinks.samples.iter().all(|s| s.pixel_xy.is_some()));
}

#[test]
fn intention_switches_follow_the_schedule() {
    let params = OperatorParams {
        schedule: vec![
            IntentionSwitch {
                from_time_s: 0.0,
                vessel_id: 1,
            },
            IntentionSwitch {
                from_time_s: 10.0,
                vessel_id: 2,
            },
        ],
        glance_rate_hz: 0.0,
        ..OperatorParams::default()
    };
    let r = run(params, 20.0);
    let t0 = r.truth[0].0;
    for &(start, intended, _) in &r.truth {
        let t = (start - t0) as f64 * 1e-9;
        assert_eq!(intended, if t < 10.0 { 1 } else { 2 }, "at {t} s");
    }
    let distances = |from_s: f64, to_s: f64, vessel: [f32; 2]| {
        median(
            r.samples
                .iter()
                .filter(|s| {
                    let t = (s.timestamp_ns - t0) as f64 * 1e-9;
                    t >= from_s && t < to_s
                })
                .filter_map(|s| s.pixel_xy)
                .map(|p| distance_mm(p, vessel))
                .collect(),
        )
    };
    assert!(distances(1.0, 10.0, VESSEL_1) < 3.0);
    // The switch takes effect at the next fixation boundary (well under a second).
    assert!(distances(11.0, 20.0, VESSEL_2) < 3.0);
}

#[test]
fn same_seed_same_gaze_and_bad_schedules_are_refused() {
    let a = run(OperatorParams::default(), 3.0).samples;
    let b = run(OperatorParams::default(), 3.0).samples;
    assert_eq!(a, b);
    let c = run(
        OperatorParams {
            seed: 2,
            ..OperatorParams::default()
        },
        3.0,
    )
    .samples;
    assert_ne!(a, c);
    let bad = OperatorParams {
        schedule: vec![
            IntentionSwitch {
                from_time_s: 5.0,
                vessel_id: 1,
            },
            IntentionSwitch {
                from_time_s: 5.0,
                vessel_id: 2,
            },
        ],
        ..OperatorParams::default()
    };
    let err = OperatorModel::new(bad).unwrap_err().to_string();
    assert!(err.contains("operator.schedule[1].from_time_s"), "{err}");
}
