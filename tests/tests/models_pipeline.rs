//! `russ-segmenter`, `russ-vessel-map` and `russ-estimator` as real processes, each test in its
//! own domain, fed by the `model_peer` helper (simulated frames and attention maps, synthetic
//! history windows).
//! Needs ONNX Runtime: `export RUSS_ORT_LIB=$(bash scripts/onnxruntime.sh)`.

use russ_tests::{Peer, bin, unique_domain};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// Model loading and warm-up under a loaded CI machine take a few seconds.
const WAIT: Duration = Duration::from_secs(25);

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// A config in a temp dir: default sizes, the given `[models]` lines, the manifest at `manifest`.
fn config(dir: &Path, manifest: &Path, models: &str) -> PathBuf {
    let path = dir.join("system.toml");
    let text = format!(
        "[models]\n{models}\n[models.runtime]\nmanifest = \"{}\"\nintra_threads = 1\n",
        manifest.display()
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn service(name: &str, config: &Path, domain: &str) -> Peer {
    let mut cmd = Command::new(bin(name));
    cmd.env("RUSS_CONFIG", config).env("RUSS_DOMAIN", domain);
    Peer::spawn(cmd)
}

fn peer(args: &[&str], domain: &str) -> Peer {
    let mut cmd = Command::new(bin("model_peer"));
    cmd.arg(args[0]).arg(domain).args(&args[1..]);
    Peer::spawn(cmd)
}

/// The value of `key=` in a peer's line.
fn field(line: &str, key: &str) -> f64 {
    let prefix = format!("{key}=");
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&prefix))
        .unwrap_or_else(|| panic!("no {key} in {line}"))
        .parse()
        .unwrap_or_else(|e| panic!("{key} in {line}: {e}"))
}

fn stop(mut svc: Peer, name: &str) {
    svc.signal(libc::SIGTERM);
    let exit = svc.wait_exit(WAIT).expect("service stops on SIGTERM");
    assert!(exit.success(), "{name} exit on SIGTERM: {exit:?}");
}

#[test]
fn segmenter_masks_follow_the_attended_vessel_with_matching_seq() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "attention_wait_ms = 80");
    let domain = unique_domain("seg");
    let svc = service("russ-segmenter", &cfg, &domain);
    let feeder = peer(&["frames", "attention"], &domain);
    let mut checked = 0;
    while checked < 3 {
        let line = feeder.expect_line(WAIT, "a mask with a target", |l| {
            l.starts_with("mask ") && field(l, "found") == 1.0 && field(l, "stale") == 0.0
        });
        let (cx, cy) = (field(&line, "cx"), field(&line, "cy"));
        let (tx, ty) = (field(&line, "truth_cx"), field(&line, "truth_cy"));
        let distance = ((cx - tx).powi(2) + (cy - ty).powi(2)).sqrt();
        // Lumens are 4-8 px across at 128 px; the attended vessel's centroid lies inside it.
        assert!(
            distance < 6.0,
            "target far from the attended vessel: {line}"
        );
        assert!(field(&line, "area") >= 4.0, "{line}");
        let confidence = field(&line, "conf");
        assert!(confidence > 0.05 && confidence <= 1.0, "{line}");
        checked += 1;
    }
    stop(svc, "russ-segmenter");
}

#[test]
fn segmenter_without_attention_still_publishes_marked_stale() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "attention_wait_ms = 5");
    let domain = unique_domain("stale");
    let svc = service("russ-segmenter", &cfg, &domain);
    let feeder = peer(&["frames"], &domain);
    for _ in 0..3 {
        let line = feeder.expect_line(WAIT, "a mask", |l| l.starts_with("mask "));
        assert_eq!(field(&line, "stale"), 1.0, "{line}");
        assert!(field(&line, "conf") > 0.0, "{line}");
    }
    svc.expect_line(WAIT, "the stale count in the report", |l| {
        l.contains("with stale attention")
    });
    stop(svc, "russ-segmenter");
}

#[test]
fn frames_whose_header_says_another_size_are_refused_by_name_and_the_rest_segmented() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "attention_wait_ms = 0");
    let domain = unique_domain("badsize");
    let svc = service("russ-segmenter", &cfg, &domain);
    let feeder = peer(&["frames", "bad-size"], &domain);
    svc.expect_line(WAIT, "the refusal", |l| {
        l.contains("says 128x256 px, the config 256x256 px")
    });
    for _ in 0..6 {
        let line = feeder.expect_line(WAIT, "a mask", |l| l.starts_with("mask "));
        assert_ne!(
            field(&line, "seq") as u64 % 3,
            0,
            "a mask of a refused frame: {line}"
        );
    }
    stop(svc, "russ-segmenter");
}

#[test]
fn the_vessel_map_service_maps_every_visible_vessel_of_every_third_frame() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "vessel_map_every_frames = 3");
    let domain = unique_domain("vmap");
    let mut svc = service("russ-vessel-map", &cfg, &domain);
    let feeder = peer(&["frames"], &domain);
    let mut previous: Option<f64> = None;
    let mut mapped = 0;
    while mapped < 4 {
        let line = feeder.expect_line(WAIT, "a vessel map", |l| l.starts_with("vessel-map "));
        let seq = field(&line, "seq");
        assert_eq!(seq % 3.0, 0.0, "a map of a frame not due: {line}");
        if let Some(previous) = previous {
            assert_eq!(seq, previous + 3.0, "a due frame without a map: {line}");
        }
        previous = Some(seq);
        let vessels = field(&line, "vessels");
        if vessels == 0.0 {
            continue;
        }
        // An all-zero attention segments every vessel, the one a gaze would pick and the rest.
        assert_eq!(field(&line, "covered"), vessels, "a vessel missing: {line}");
        mapped += 1;
    }
    svc.signal(libc::SIGTERM);
    let counters = svc.expect_line(WAIT, "the final counters", |l| {
        l.starts_with("vessel-map counters:")
    });
    assert!(field(&counters, "maps") >= 4.0, "{counters}");
    assert_eq!(field(&counters, "failed"), 0.0, "{counters}");
    assert_eq!(field(&counters, "missed"), 0.0, "{counters}");
    let exit = svc.wait_exit(WAIT).expect("the service stops on SIGTERM");
    assert!(exit.success(), "exit on SIGTERM: {exit:?}");
}

#[test]
fn the_vessel_map_service_refuses_a_config_that_asks_for_no_maps() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "vessel_map_every_frames = 0");
    let mut svc = service("russ-vessel-map", &cfg, &unique_domain("vmap0"));
    svc.expect_line(WAIT, "an error naming the key", |l| {
        l.contains("models.vessel_map_every_frames is 0")
    });
    let exit = svc.wait_exit(WAIT).expect("the service exits");
    assert!(!exit.success(), "{exit:?}");
}

#[test]
fn segmenter_baseline_runs_without_attention_input() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(
        dir.path(),
        &manifest,
        "segmenter = \"baseline\"\nattention_wait_ms = 5",
    );
    let domain = unique_domain("unet");
    let svc = service("russ-segmenter", &cfg, &domain);
    svc.expect_line(WAIT, "the baseline model at start-up", |l| {
        l.contains("unet-lite")
    });
    let feeder = peer(&["frames"], &domain);
    feeder.expect_line(WAIT, "a mask", |l| l.starts_with("mask "));
    stop(svc, "russ-segmenter");
}

/// Waits for attention maps from the estimator and checks their shape and range.
fn expect_attention(feeder: &Peer, source: f64) -> String {
    let line = feeder.expect_line(WAIT, "an attention map", |l| l.starts_with("attention "));
    assert_eq!(field(&line, "w"), 128.0, "{line}");
    assert_eq!(field(&line, "h"), 128.0, "{line}");
    assert_eq!(field(&line, "source"), source, "{line}");
    assert!(
        field(&line, "min") >= 0.0 && field(&line, "max") <= 1.0,
        "{line}"
    );
    line
}

#[test]
fn heuristic_estimator_attends_to_the_fixated_vessel() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "estimator = \"heuristic\"");
    let domain = unique_domain("heur");
    let svc = service("russ-estimator", &cfg, &domain);
    let feeder = peer(&["windows"], &domain);
    for _ in 0..2 {
        let line = expect_attention(&feeder, 1.0);
        // Gaze rests on the right vessel (x = 44 of 64 px): the peak lies over it at 128 px.
        assert!((field(&line, "peak_x") - 88.0).abs() < 8.0, "{line}");
        assert!((field(&line, "peak_y") - 64.0).abs() < 8.0, "{line}");
        assert!(field(&line, "max") > 0.9, "{line}");
    }
    stop(svc, "russ-estimator");
}

#[test]
fn model_estimator_turns_windows_into_attention_maps() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = models_dir().join("manifest.toml");
    let cfg = config(dir.path(), &manifest, "estimator = \"model\"");
    let domain = unique_domain("est");
    let svc = service("russ-estimator", &cfg, &domain);
    svc.expect_line(WAIT, "the trained model named at start-up", |l| {
        l.contains("estimator: running model `estimator-lite` (trained) on [2, 64, 64, 64] windows")
    });
    let feeder = peer(&["windows"], &domain);
    expect_attention(&feeder, 0.0);
    stop(svc, "russ-estimator");
}

/// A copy of the manifest with `model`'s file replaced by `contents` (`None`: left out).
fn broken_models(dir: &Path, model: &str, contents: Option<&[u8]>) -> PathBuf {
    let manifest = dir.join("manifest.toml");
    std::fs::copy(models_dir().join("manifest.toml"), &manifest).unwrap();
    if let Some(bytes) = contents {
        std::fs::write(dir.join(format!("{model}.onnx")), bytes).unwrap();
    }
    manifest
}

#[test]
fn a_corrupt_or_missing_segmenter_model_stops_the_service_naming_it() {
    for (case, contents) in [
        ("corrupt", Some(b"not an onnx model".as_slice())),
        ("missing", None),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let manifest = broken_models(dir.path(), "segmenter-lite", contents);
        let cfg = config(dir.path(), &manifest, "");
        let mut svc = service("russ-segmenter", &cfg, &unique_domain("bad"));
        let line = svc.expect_line(WAIT, "an error naming the model", |l| {
            l.contains("segmenter-lite")
        });
        let expected = if contents.is_some() {
            "sha256"
        } else {
            "cannot read file"
        };
        assert!(line.contains(expected), "{case}: {line}");
        let exit = svc.wait_exit(WAIT).expect("segmenter exits");
        assert!(!exit.success(), "{case}: {exit:?}");
    }
}

#[test]
fn a_corrupt_estimator_model_falls_back_to_the_heuristic_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = broken_models(dir.path(), "estimator-lite", Some(b"garbage"));
    let cfg = config(dir.path(), &manifest, "estimator = \"model\"");
    let domain = unique_domain("fall");
    let svc = service("russ-estimator", &cfg, &domain);
    let warning = svc.expect_line(WAIT, "a warning naming the model", |l| {
        l.contains("warning") && l.contains("estimator-lite")
    });
    assert!(warning.contains("heuristic"), "{warning}");
    let feeder = peer(&["windows"], &domain);
    expect_attention(&feeder, 1.0);
    stop(svc, "russ-estimator");
}
