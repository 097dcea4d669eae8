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
    let out = Command::new(bin("russ"))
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
fn shipped_configs_pass() {
    for name in ["sim.toml", "lab.toml"] {
        let (ok, text) = check(&repo().join("config").join(name));
        assert!(ok, "{name}: {text}");
        assert!(text.contains(": ok"), "{text}");
    }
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
                "6 invalid values",
                "`system.budget_ms` = -1: allowed is a value in [1, 1000]",
                "`system.domain` = \"bad domain!\"",
                "`supervisor.heartbeat_timeout_ms` = 5",
                "`sizes.frame_width` = 10000",
                "`sizes.segmenter_size` = 100: allowed is a multiple of 16",
                "`services.grabber.restart_window_s` = 0",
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
