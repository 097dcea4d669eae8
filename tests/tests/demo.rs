//! `russ demo` end to end on a shortened scan (10 mm instead of the sweep of 129 mm): real
//! processes, real models, the recorder; the demo starts the system, starts the scan, waits
//! for it to finish, stops everything and writes the scan report of the recording, which is
//! read back here: the MCAP with the `mcap` crate, `summary.json` as plain JSON by the keys the
//! report promises, and every plot the report names.

use russ_tests::{RECORDED_TOPICS, recorded_topics, run_demo, short_scan_config, unique_domain};
use std::path::Path;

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
    let config = short_scan_config(dir.path(), &domain, 0.01);
    let out = dir.path().join("demo");
    let stdout = run_demo(&config, &out, &[]);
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
    // The recording holds the 1 kHz loop's states over at least the scan (half of them, for
    // a host that stalls the loop now and then).
    let cycles = at(&summary, "control.cycles").as_u64().unwrap() as f64;
    let scan_s = at(&summary, "scan.duration_s").as_f64().unwrap();
    assert!(
        cycles > 500.0 * scan_s,
        "{cycles} cycles in a {scan_s} s scan"
    );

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

#[test]
fn russ_demo_compare_no_correction_scans_both_ways_and_puts_table_ii_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let config = short_scan_config(dir.path(), &unique_domain("table2"), 0.005);
    let out = dir.path().join("demo");
    let stdout = run_demo(&config, &out, &["--compare-no-correction", "--seed", "7"]);
    // One scan each way, each with its own report, the correction off in the first.
    for (folder, correction) in [("sweep-1-without", "off"), ("sweep-1-with", "on")] {
        assert!(out.join(folder).join("report.html").is_file(), "{folder}");
        let config = std::fs::read_to_string(out.join(folder).join("config.toml")).unwrap();
        assert_eq!(
            config.contains("k_theta_per_s = 0.0"),
            correction == "off",
            "{folder}: {config}"
        );
        assert!(
            stdout.contains(&format!("orientation correction {correction}")),
            "{stdout}"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let sweeps = at(&summary, "table_ii.sweeps").as_array().unwrap();
    assert_eq!(sweeps.len(), 1, "{summary:#}");
    assert_eq!(sweeps[0]["seed"], 7);
    for key in ["without_correction_mm", "with_correction_mm"] {
        let mean = sweeps[0][key]["mean"].as_f64().unwrap();
        assert!(mean > 0.0, "{key}: {summary:#}");
    }
    // Each column is the |d_c| of that scan's own report.
    let own: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("sweep-1-without/summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        sweeps[0]["without_correction_mm"],
        own["confidence"]["dc_mm"]
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<h2 id=\"table-ii\">"),
        "no Table II in the report"
    );
    assert!(stdout.contains("Table II"), "{stdout}");
}
