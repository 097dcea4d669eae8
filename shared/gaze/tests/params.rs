//! Config structs: defaults are valid, unknown keys are refused, bad values are named.

use russ_core::validate::{Problems, Validate};
use russ_gaze::{ClockParams, GazeIngestParams, OperatorParams};

fn problems(p: &impl Validate, at: &str) -> Vec<String> {
    let mut problems = Problems::default();
    p.validate(at, &mut problems);
    problems.0.iter().map(|p| p.key.clone()).collect()
}

#[test]
fn defaults_are_valid() {
    assert!(problems(&GazeIngestParams::default(), "gaze").is_empty());
    assert!(problems(&OperatorParams::default(), "operator").is_empty());
}

#[test]
fn nested_config_parses_and_unknown_keys_are_refused() {
    let p: GazeIngestParams =
        serde_json::from_str(r#"{"clock": {"max_age_ms": 150}, "screen": {"image_left": 0.1}}"#)
            .unwrap();
    assert_eq!(p.clock.max_age_ms, 150.0);
    assert_eq!(p.clock.blocks, 8);
    assert_eq!(p.screen.image_left, 0.1);
    let err = serde_json::from_str::<ClockParams>(r#"{"max_age": 1}"#).unwrap_err();
    assert!(err.to_string().contains("unknown field `max_age`"), "{err}");
    let op: OperatorParams = serde_json::from_str(
        r#"{"schedule": [{"from_time_s": 0, "vessel_id": 1}, {"from_time_s": 12.5, "vessel_id": 2}]}"#,
    )
    .unwrap();
    assert_eq!(op.schedule[1].vessel_id, 2);
}

#[test]
fn bad_values_name_their_keys() {
    let mut p = GazeIngestParams::default();
    p.clock.blocks = 0;
    p.checks.screen_margin = -1.0;
    assert_eq!(
        problems(&p, "gaze"),
        ["gaze.checks.screen_margin", "gaze.clock.blocks"]
    );
    let op = OperatorParams {
        tracker_rate_hz: 0.0,
        schedule: Vec::new(),
        ..OperatorParams::default()
    };
    assert_eq!(
        problems(&op, "sim.operator"),
        ["sim.operator.tracker_rate_hz", "sim.operator.schedule"]
    );
}
