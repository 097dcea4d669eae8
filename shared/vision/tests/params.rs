//! Config structs: defaults are valid, unknown keys are refused, bad values are named.

use russ_core::validate::{Problems, Validate};
use russ_vision::{ConfidenceParams, HeatmapParams, HistoryParams, PseudoHeatmapParams};

fn problems(p: &impl Validate, at: &str) -> Vec<String> {
    let mut problems = Problems::default();
    p.validate(at, &mut problems);
    problems.0.iter().map(|p| p.key.clone()).collect()
}

#[test]
fn defaults_are_valid() {
    assert!(problems(&HeatmapParams::default(), "h").is_empty());
    assert!(problems(&PseudoHeatmapParams::default(), "p").is_empty());
    assert!(problems(&ConfidenceParams::default(), "c").is_empty());
    assert!(problems(&HistoryParams::default(), "t").is_empty());
}

#[test]
fn partial_config_keeps_defaults_and_unknown_keys_are_refused() {
    let p: HeatmapParams = serde_json::from_str(r#"{"width_px": 128}"#).unwrap();
    assert_eq!(
        (p.width_px, p.height_px, p.reference_kernel_px),
        (128, 64, 30)
    );
    let err = serde_json::from_str::<HistoryParams>(r#"{"frame": 64}"#).unwrap_err();
    assert!(err.to_string().contains("unknown field `frame`"), "{err}");
}

#[test]
fn bad_values_name_their_keys() {
    let pseudo = PseudoHeatmapParams {
        points: 0,
        point_variance_px2: f64::NAN,
        ..PseudoHeatmapParams::default()
    };
    assert_eq!(
        problems(&pseudo, "vision.pseudo"),
        ["vision.pseudo.points", "vision.pseudo.point_variance_px2"]
    );
    assert_eq!(
        problems(&HistoryParams { frames: 0 }, "history"),
        ["history.frames"]
    );
}
