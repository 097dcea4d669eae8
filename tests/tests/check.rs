//! `russ check` on broken configs names each problem; on the shipped configs it passes.

use russ_tests::bin;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn check(path: &Path) -> (bool, String) {
    // Model paths in a config are relative to the working directory, the repository's here.
    let out = Command::new(bin("russ"))
        .current_dir(repo())
        .arg("check")
        .arg("--config")
        .arg(path)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr),
    )
}

#[test]
fn shipped_configs_pass_and_their_models_open() {
    for name in ["sim.toml", "lab.toml"] {
        let (ok, text) = check(&repo().join("config").join(name));
        assert!(ok, "{name}: {text}");
        assert!(text.contains(": ok"), "{text}");
        assert!(
            text.contains("model segmenter-lite (segmenter): ok"),
            "{name}: {text}"
        );
    }
}

/// A copy of the shipped manifest in a folder of its own, with `segmenter-lite.onnx` as
/// `damage` leaves it, and the simulated config pointed at it.
fn config_with_damaged_model(dir: &Path, damage: impl Fn(&[u8]) -> Option<Vec<u8>>) -> PathBuf {
    std::fs::copy(
        repo().join("models/manifest.toml"),
        dir.join("manifest.toml"),
    )
    .unwrap();
    let model = std::fs::read(repo().join("models/segmenter-lite.onnx")).unwrap();
    if let Some(bytes) = damage(&model) {
        std::fs::write(dir.join("segmenter-lite.onnx"), bytes).unwrap();
    }
    let text = std::fs::read_to_string(repo().join("config/sim.toml"))
        .unwrap()
        .replace(
            "manifest = \"models/manifest.toml\"",
            &format!("manifest = \"{}\"", dir.join("manifest.toml").display()),
        );
    let config = dir.join("system.toml");
    std::fs::write(&config, text).unwrap();
    config
}

#[test]
fn a_truncated_or_missing_model_file_fails_the_check_naming_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let truncated = config_with_damaged_model(dir.path(), |b| Some(b[..b.len() / 2].to_vec()));
    let (ok, text) = check(&truncated);
    assert!(!ok, "{text}");
    assert!(text.contains("segmenter-lite"), "{text}");
    assert!(text.to_lowercase().contains("sha256"), "{text}");

    let dir = tempfile::tempdir().unwrap();
    let missing = config_with_damaged_model(dir.path(), |_| None);
    let (ok, text) = check(&missing);
    assert!(!ok, "{text}");
    assert!(
        text.contains("segmenter-lite") && text.contains("segmenter-lite.onnx"),
        "{text}"
    );
}

#[test]
fn broken_configs_name_their_problems() {
    let cases: &[(&str, &[&str])] = &[
        (
            "unknown_key.toml",
            &["unknown field `budgett_ms`", "budget_ms"],
        ),
        (
            "out_of_range.toml",
            &[
                "8 invalid values",
                "`system.budget_ms` = -1: allowed is a value in [1, 1000]",
                "`system.domain` = \"bad domain!\"",
                "`supervisor.heartbeat_timeout_ms` = 5",
                "`sizes.frame_width` = 10000",
                "`sizes.segmenter_size` = 100: allowed is a multiple of 16",
                "`services.grabber.restart_window_s` = 0",
                "`services.grabber.heartbeat_timeout_ms` = 50: allowed is a value in [100, 600000]",
                "`services.grabber.startup_grace_ms` = 50: allowed is a value in [100, 600000]",
            ],
        ),
        (
            "bad_policy.toml",
            &["sometimes", "never", "on-failure", "always"],
        ),
        (
            "unknown_service.toml",
            &["`services.frobnicator`", "or any name with a `command`"],
        ),
        (
            "broken_graph.toml",
            &[
                "channel graph: russ/frame has one publisher by design, but grabber and frame-bridge would publish it",
                "channel graph: estimator subscribes to russ/history-window, which no enabled service publishes",
                "channel graph: service frame-bridge declares channel \"russ/robot-stat\", which does not exist",
            ],
        ),
        ("not_toml.toml", &["not_toml.toml", "line 1"]),
        ("wrong_type.toml", &["frame_width", "invalid type"]),
    ];
    for (file, expected) in cases {
        let path = repo().join("tests/configs").join(file);
        let (ok, text) = check(&path);
        assert!(!ok, "{file} passed but is broken");
        assert!(
            text.contains(file),
            "{file}: the message does not name the file:\n{text}"
        );
        for e in *expected {
            assert!(text.contains(e), "{file}: expected {e:?} in:\n{text}");
        }
    }
}

#[test]
fn a_missing_config_file_is_named() {
    let (ok, text) = check(Path::new("/nonexistent/system.toml"));
    assert!(!ok);
    assert!(
        text.contains("/nonexistent/system.toml") && text.contains("cannot read"),
        "{text}"
    );
}

#[test]
fn russ_graph_prints_the_graph_the_docs_show_and_writes_dot() {
    let dir = tempfile::tempdir().unwrap();
    let dot = dir.path().join("graph.dot");
    let out = Command::new(bin("russ"))
        .current_dir(repo())
        .args(["graph", "--config", "config/sim.toml", "--dot"])
        .arg(&dot)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    assert!(
        text.contains("grabber -> russ/frame (B-mode frame) -> gaze, segmenter, vessel-map"),
        "{text}"
    );
    assert!(
        out.stderr.is_empty(),
        "the shipped config's graph has problems: {out:?}"
    );
    // The diagrams in the docs are this output, not a drawing that can drift from the code.
    for doc in ["README.md", "docs/ARCHITECTURE.md"] {
        let body = std::fs::read_to_string(repo().join(doc)).unwrap();
        assert!(
            body.contains(&format!("```\n{text}```")),
            "{doc} does not show the current `russ graph --config config/sim.toml` output:\n{text}"
        );
    }
    let dot = std::fs::read_to_string(dot).unwrap();
    assert!(dot.starts_with("digraph gaze_russ {"), "{dot}");
    assert!(
        dot.contains("\"segmenter\" -> \"controller\" [label=\"russ/mask\"];"),
        "{dot}"
    );
}
