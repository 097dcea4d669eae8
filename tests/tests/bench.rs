//! A short smoke run of `russ bench pipeline`: the whole simulated system for 20 s under the
//! heuristic estimator. It checks that the benchmark measures the running system (replies
//! graded by robot-sim, the controller's loop and end-to-end tables, every service's memory,
//! the frame account) and writes both files; it asserts no time.

use russ_tests::{Peer, bin};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn bench_pipeline_measures_the_running_system_and_writes_its_tables() {
    let out = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut cmd = Command::new(bin("russ"));
    cmd.current_dir(&root)
        .args([
            "bench",
            "pipeline",
            "--seconds",
            "20",
            "--estimator",
            "heuristic",
        ])
        .arg("--config")
        .arg(root.join("config/sim.toml"))
        .arg("--out")
        .arg(out.path())
        .env_remove("RUSS_DOMAIN");
    let mut bench = Peer::spawn(cmd);
    let status = bench
        .wait_exit(Duration::from_secs(180))
        .expect("the benchmark ends");
    assert!(status.success(), "russ bench pipeline failed: {status}");

    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("pipeline.json")).unwrap()).unwrap();
    let run = &json["runs"][0];
    assert_eq!(run["estimator"], "heuristic");
    assert!(run["failure"].is_null(), "{}", run["failure"]);
    assert!(
        run["replies_on_time"].as_u64().unwrap() > 1000,
        "robot-sim graded {} replies on time in 20 s",
        run["replies_on_time"]
    );
    let rows = run["latency"].as_array().unwrap();
    let has = |process: &str, row: &str| {
        rows.iter()
            .any(|r| r["process"] == process && r["row"] == row && r["count"].as_u64() > Some(0))
    };
    assert!(has("controller-loop", "fri recv->send"), "{rows:?}");
    assert!(has("controller-loop", "fri period"), "{rows:?}");
    assert!(has("grabber", "grabber"), "{rows:?}");
    let memory = run["resident_mib"].as_object().unwrap();
    for service in ["controller", "robot-sim", "segmenter", "grabber"] {
        assert!(
            memory.get(service).and_then(|m| m.as_f64()) > Some(1.0),
            "{service}: {memory:?}"
        );
    }
    // Every captured frame is commanded, late or dropped by a named stage. What is left is
    // the frames between stages when the tables were taken: each process publishes its table
    // once a second, so the grabber's count can be up to a second (30 frames) behind or ahead
    // of the others', plus the frames in the pipeline. A frame lost without a count makes the
    // remainder grow with the run (600 frames in 20 s if none were counted).
    let frames = &run["frames"];
    let count = |key: &str| {
        frames[key]
            .as_u64()
            .unwrap_or_else(|| panic!("{key}: {frames}"))
    };
    let captured = count("captured");
    assert!(captured > 100, "{frames}");
    // In a debug build most frames miss the budget: late, but commanded from all the same.
    assert!(count("commanded") + count("late") > 0, "{frames}");
    let by_reason: u64 = frames["dropped_by"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(by_reason, count("dropped"), "{frames}");
    let in_flight = frames["in_flight"].as_i64().unwrap();
    assert!(
        (-40..=90).contains(&in_flight),
        "{in_flight} frames unaccounted for: {frames}"
    );
    assert!(json["machine"]["cores"].as_u64() > Some(0));
    let markdown = std::fs::read_to_string(out.path().join("pipeline.md")).unwrap();
    assert!(markdown.contains("| heuristic |"), "{markdown}");
    assert!(markdown.contains("Machine: "), "{markdown}");
}

/// A short run of `russ bench transport`: two sizes, every transport that can carry them, both
/// waits and both rates; the stream socket delivers every message, no case reports more than
/// was sent (iceoryx2's frame channel drops the oldest of its 4 queued samples when the reader
/// is held up, by design), and the table names each case. No time is asserted.
#[test]
fn bench_transport_measures_every_transport_between_two_processes() {
    let out = tempfile::tempdir().unwrap();
    let mut cmd = Command::new(bin("russ"));
    cmd.args([
        "bench",
        "transport",
        "--samples",
        "40",
        "--sizes",
        "64,1048576",
    ])
    .arg("--out")
    .arg(out.path());
    let mut bench = Peer::spawn(cmd);
    let status = bench
        .wait_exit(Duration::from_secs(180))
        .expect("the benchmark ends");
    assert!(status.success(), "russ bench transport failed: {status}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("transport.json")).unwrap()).unwrap();
    let cases = json["cases"].as_array().unwrap();
    // 64 B: three transports; 1 MiB: no UDP; each at 2 rates and 2 waits.
    assert_eq!(cases.len(), (3 + 2) * 2 * 2, "{cases:?}");
    for case in cases {
        let (sent, received) = (
            case["sent"].as_u64().unwrap(),
            case["received"].as_u64().unwrap(),
        );
        assert!(sent > 0 && received <= sent, "{case}");
        if case["transport"] == "uds" {
            assert_eq!(received, sent, "a stream socket loses nothing: {case}");
        }
        if received > 0 {
            assert!(case["p50_us"].as_f64().unwrap() > 0.0, "{case}");
        }
    }
    let markdown = std::fs::read_to_string(out.path().join("transport.md")).unwrap();
    for row in [
        "| 64 B | 1000 Hz | Event | Iceoryx2 |",
        "| 1 MiB | 30 Hz | Poll | Uds |",
    ] {
        assert!(markdown.contains(row), "{row} missing:\n{markdown}");
    }
    assert!(markdown.contains("Machine: "), "{markdown}");
}

/// A short run of `russ bench all`: every benchmark with small bounds (lite models only), into
/// one BENCHMARKS.md that holds each benchmark's section and the machine; the host measurement
/// woke its thread on schedule about once a millisecond. No time is asserted.
#[test]
fn bench_all_runs_every_benchmark_into_one_report() {
    let out = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let report = out.path().join("BENCHMARKS.md");
    let mut cmd = Command::new(bin("russ"));
    cmd.current_dir(&root)
        .args([
            "bench",
            "all",
            "--pipeline-seconds",
            "10",
            "--host-seconds",
            "2",
            "--transport-samples",
            "10",
            "--inference-variants",
            "lite",
            "--inference-max-seconds",
            "2",
        ])
        .arg("--config")
        .arg(root.join("config/sim.toml"))
        .arg("--out")
        .arg(out.path().join("results"))
        .arg("--benchmarks")
        .arg(&report)
        .env_remove("RUSS_DOMAIN");
    let mut bench = Peer::spawn(cmd);
    let status = bench
        .wait_exit(Duration::from_secs(600))
        .expect("the benchmarks end");
    assert!(status.success(), "russ bench all failed: {status}");
    let markdown = std::fs::read_to_string(&report).unwrap();
    for section in [
        "## Host: real-time wake-up lateness",
        "## Pipeline benchmark",
        "| heuristic |",
        "| model |",
        "segmenter-lite",
        "Machine: ",
    ] {
        assert!(markdown.contains(section), "no {section:?} in\n{markdown}");
    }
    let host: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("results/host.json")).unwrap())
            .unwrap();
    let host = &host["host"];
    let wakeups = host["wakeups"].as_u64().unwrap();
    assert!((1000..=2000).contains(&wakeups), "{host}");
    let (p50, p99, max) = (
        host["p50_us"].as_f64().unwrap(),
        host["p99_us"].as_f64().unwrap(),
        host["max_us"].as_f64().unwrap(),
    );
    assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{host}");
}
