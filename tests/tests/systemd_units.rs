//! The systemd units in `config/systemd/`: systemd itself (`systemd-analyze verify`, against
//! units pointed at the built binaries) finds nothing to warn about, and each unit's restart
//! policy, limits, CPU and nice value are the supervisor's for that service in `config/lab.toml`.

use russ_config::RestartPolicy;
use russ_system::SystemConfig;
use russ_tests::bin;
use std::path::Path;
use std::process::Command;

fn units_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/systemd")
}

/// `key=value` of `section` in a unit file.
fn unit_value(text: &str, section: &str, key: &str) -> Option<String> {
    let mut current = "";
    for line in text.lines().map(str::trim) {
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name;
        } else if current == section
            && let Some(value) = line.strip_prefix(key).and_then(|l| l.strip_prefix('='))
        {
            return Some(value.to_string());
        }
    }
    None
}

#[test]
fn systemd_verifies_every_unit_without_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut units = Vec::new();
    for entry in std::fs::read_dir(units_dir()).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let mut text = std::fs::read_to_string(&path).unwrap();
        if let Some(service) = name.strip_suffix(".service") {
            // Where the units expect the binaries on a lab PC -> where this build put them.
            text = text.replace(
                &format!("/opt/gaze-russ/bin/{service}"),
                &bin(service).display().to_string(),
            );
        }
        let copy = dir.path().join(&name);
        std::fs::write(&copy, text).unwrap();
        units.push(copy);
    }
    assert!(units.len() >= 9, "{units:?}");
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(&units)
        .current_dir(dir.path())
        .output()
        .expect("systemd-analyze (scripts/test installs systemd)");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let ours: Vec<&str> = report
        .lines()
        .filter(|l| l.contains(&*dir.path().to_string_lossy()))
        .collect();
    assert!(
        ours.is_empty(),
        "systemd warns about our units:\n{}",
        ours.join("\n")
    );
    assert!(out.status.success(), "{report}");
}

#[test]
fn each_unit_restarts_as_the_supervisor_would() {
    let lab = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/lab.toml");
    let config = SystemConfig::load(&lab).unwrap();
    for (name, spec) in &config.services {
        if !spec.enabled {
            continue;
        }
        let path = units_dir().join(format!("russ-{name}.service"));
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let restart = match spec.restart {
            RestartPolicy::Never => "no",
            RestartPolicy::OnFailure => "on-failure",
            RestartPolicy::Always => "always",
        };
        let unit = |section, key| unit_value(&text, section, key);
        assert_eq!(
            unit("Service", "Restart").as_deref(),
            Some(restart),
            "{name}"
        );
        assert_eq!(
            unit("Unit", "StartLimitBurst"),
            Some(spec.max_restarts.to_string()),
            "{name}"
        );
        assert_eq!(
            unit("Unit", "StartLimitIntervalSec"),
            Some(spec.restart_window_s.to_string()),
            "{name}"
        );
        assert_eq!(
            unit("Service", "CPUAffinity"),
            spec.cpu.map(|c| c.to_string()),
            "{name}"
        );
        assert_eq!(
            unit("Service", "Nice"),
            spec.nice.map(|n| n.to_string()),
            "{name}"
        );
    }
}
