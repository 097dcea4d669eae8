//! `russ demo` end to end on a shortened scan (10 mm instead of the sweep of 129 mm): real
//! processes, real models, the recorder; the demo starts the system, starts the scan, waits
//! for it to finish, stops everything and writes the scan report of the recording, which is
//! read back here: the MCAP with the `mcap` crate, `summary.json` as plain JSON by the keys the
//! report promises, and every plot the report names.

use russ_tests::{RECORDED_TOPICS, bin, recorded_topics, sim_config, unique_domain};
use std::path::Path;
use std::process::Command;

/// The keys of `summary.json` (dotted paths) that must hold a number, and those that must
/// hold a boolean.
const NUMBER_KEYS: [&str; 31] = [
    "scan.length_mm",
    "scan.duration_s",
    "latency_ms.e2e.p50",
    "latency_ms.e2e.p99",
    "latency_ms.e2e.p999",
    "latency_ms.e2e.max",
    "latency_ms.e2e.count",
    "latency_ms.e2e.budget_misses",
    "latency_ms.stages.segmenter.p50",
    "latency_ms.stages.segmenter.p99",
    "latency_ms.stages.segmenter.max",
    "latency_ms.stages.estimator.p99",
    "latency_ms.stages.grabber.p99",
    "control.period_us.p50",
    "control.period_us.p99",
    "control.period_us.max",
    "control.rx_to_tx_us.p50",
    "control.rx_to_tx_us.p99",
    "control.rx_to_tx_us.max",
    "control.cycles",
    "control.lost_cycles",
    "control.session_drops",
    "tracking.lateral_error_mm.mean",
    "tracking.lateral_error_mm.p95",
    "tracking.false_switches",
    "confidence.dc_mm.mean",
    "confidence.dc_mm.std",
    "reconstruction.mean_error_mm",
    "reconstruction.coverage",
    "recording.dropped",
    "restarts",
];

fn at<'a>(json: &'a serde_json::Value, dotted: &str) -> &'a serde_json::Value {
    dotted.split('.').fold(json, |v, k| &v[k])
}

#[test]
fn russ_demo_scans_to_the_end_records_every_topic_and_writes_the_scan_report() {
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("demo");
    let config = sim_config(dir.path(), &domain, &[]);
    // A 10 mm sweep, and vision counted fresh up to 300 ms: this checks what the demo does,
    // not real time, and a debug build of the whole system on two shared cores is slow.
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str("\n[robot.control]\nscan_length_m = 0.01\nvision_max_age_ms = 300.0\n");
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
    let topics = recorded_topics(Path::new(recording));
    for topic in RECORDED_TOPICS {
        let (n, monotonic) = topics
            .get(topic)
            .unwrap_or_else(|| panic!("no {topic} in {recording}: {topics:?}"));
        assert!(
            *n > 0 && *monotonic,
            "{topic}: {n} messages, monotonic {monotonic}"
        );
    }
    assert!(topics["/frame"].0 > 30, "{topics:?}");

    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    for key in NUMBER_KEYS {
        assert!(
            at(&summary, key).is_number(),
            "summary.json {key}: {summary:#}"
        );
    }
    assert_eq!(
        at(&summary, "scan.completed"),
        &serde_json::Value::Bool(true)
    );
    let length = at(&summary, "scan.length_mm").as_f64().unwrap();
    assert!((9.0..=11.0).contains(&length), "scanned {length} mm of 10");
    let system_log = std::fs::read_to_string(out.join("system.log")).unwrap();
    let recorder = system_log
        .lines()
        .rfind(|l| l.starts_with("recorder counters:"))
        .unwrap_or("no recorder counters in the system log");
    assert_eq!(
        at(&summary, "recording.dropped"),
        0,
        "{recorder}\n{summary:#}\nsystem log:\n{system_log}"
    );
    assert!(at(&summary, "latency_ms.e2e.count").as_u64().unwrap() > 0);
    assert!(at(&summary, "control.cycles").as_u64().unwrap() > 10_000);

    // The report names each plot; each is drawn into the page and into its own file.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    for plot in [
        "latency",
        "tracking",
        "centring",
        "confidence",
        "reconstruction",
        "control",
    ] {
        assert!(
            html.contains(&format!("<figure id=\"{plot}\">")),
            "{plot} not in the report"
        );
        let svg = std::fs::read_to_string(out.join(format!("{plot}.svg"))).unwrap();
        // Data are polylines, circles and bars (rects); one rect is the white background.
        let drawn: usize = ["<polyline", "<circle", "<rect"]
            .iter()
            .map(|e| svg.matches(e).count())
            .sum();
        assert!(
            svg.starts_with("<svg") && drawn > 4,
            "{plot}.svg has no data drawn: {}",
            &svg[..svg.len().min(300)]
        );
        assert!(
            html.contains(&svg),
            "{plot}: the page embeds another drawing"
        );
    }
    // Everything stopped: the supervisor removed the domain's files.
    let left = russ_ipc::Domain::new(&domain).unwrap().leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
}
