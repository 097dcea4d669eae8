//! `russ demo` end to end on a shortened scan (10 mm instead of the sweep of 129 mm): real
//! processes, real models, the recorder; the demo starts the system, starts the scan, waits
//! for it to finish, stops everything and prints a summary naming the recording.

use russ_tests::{bin, sim_config, unique_domain};
use std::process::Command;

#[test]
fn russ_demo_scans_to_the_end_stops_the_system_and_names_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("demo");
    let config = sim_config(dir.path(), &domain, &[]);
    // A 10 mm sweep, and vision counted fresh up to 300 ms: this checks what the demo does,
    // not real time, and a debug build of the whole system on two shared cores is slow.
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str("\n[robot.control]\nscan_length_m = 0.01\nvision_budget_ms = 300.0\n");
    std::fs::write(&config, text).unwrap();
    let out = dir.path().join("demo");
    let run = Command::new(bin("russ"))
        .args(["demo", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--max-seconds", "150"])
        .env_remove("RUSS_DOMAIN")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let log = std::fs::read_to_string(out.join("system.log")).unwrap_or_default();
    assert!(
        run.status.success(),
        "{stdout}\n{}\nsystem log:\n{log}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("russ demo: scan completed"), "{stdout}");
    let recording = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("recording: "))
        .unwrap_or_else(|| panic!("no recording named: {stdout}"));
    let bytes = std::fs::read(recording).unwrap();
    let frames = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter(|m| m.as_ref().is_ok_and(|m| m.channel.topic == "/frame"))
        .count();
    assert!(frames > 30, "{frames} frames in {recording}");
    assert_eq!(
        std::fs::read_to_string(out.join("summary.txt")).unwrap(),
        stdout[stdout.find("russ demo: scan").unwrap()..]
    );
    // Everything stopped: the supervisor removed the domain's files.
    let left = russ_ipc::Domain::new(&domain).unwrap().leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
}
