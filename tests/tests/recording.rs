//! The recorder in the whole simulated system (`config/sim.toml` under `russ up`, its own
//! domain and run folder, the scan autostarted), and `russ record` beside it: both files read
//! back with the `mcap` crate, every topic present with increasing log times, nothing lost.

use russ_tests::{Peer, RECORDED_TOPICS, bin, recorded_topics, sim_config, unique_domain};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// `config/sim.toml` with this run's domain, run folder and ports, and the scan autostarted.
fn config(dir: &Path, domain: &str) -> PathBuf {
    sim_config(dir, domain, &[("autostart_scan", "true")])
}

fn check(path: &Path, seconds: f64) {
    let topics = recorded_topics(path);
    for topic in RECORDED_TOPICS {
        let (n, monotonic) = topics
            .get(topic)
            .copied()
            .unwrap_or_else(|| panic!("{}: no {topic} in {topics:?}", path.display()));
        assert!(n > 0, "{topic}");
        assert!(monotonic, "{topic}: log times went back");
    }
    // 30 frames and 1000 robot states a second.
    let frames = topics["/frame"].0 as f64;
    let states = topics["/robot/state"].0 as f64;
    assert!(frames > 15.0 * seconds, "{frames} frames in {seconds} s");
    assert!(
        states > 500.0 * seconds,
        "{states} robot states in {seconds} s"
    );
}

fn counters_lost(line: &str) -> u64 {
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix("lost="))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no lost= in {line}"))
}

#[test]
fn the_recorder_and_russ_record_write_every_topic_of_a_scanning_system_losing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("record");
    let config = config(dir.path(), &domain);
    let mut cmd = Command::new(bin("russ"));
    cmd.args(["up", "--config"])
        .arg(&config)
        .env_remove("RUSS_DOMAIN");
    let mut up = Peer::spawn(cmd);
    up.expect_line(Duration::from_secs(60), "the recorder's file", |l| {
        l.contains("recording to ")
    });
    // The scan under way, `russ record` beside the service for 4 s.
    std::thread::sleep(Duration::from_secs(6));
    let own = dir.path().join("own.mcap");
    let record = Command::new(bin("russ"))
        .args(["record", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&own)
        .args(["--seconds", "4"])
        .env_remove("RUSS_DOMAIN")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&record.stdout);
    assert!(
        record.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&record.stderr)
    );
    assert_eq!(
        counters_lost(&stdout),
        0,
        "russ record lost samples: {stdout}"
    );
    check(&own, 4.0);

    up.signal(libc::SIGTERM);
    up.wait_exit(Duration::from_secs(20))
        .expect("russ up stops");
    let said = up.lines_so_far();
    let line = said
        .iter()
        .rfind(|l| l.starts_with("recorder counters:"))
        .unwrap_or_else(|| panic!("no recorder counters in:\n{}", said.join("\n")))
        .clone();
    eprintln!("the recorder service: {line}");
    let recordings: Vec<PathBuf> = std::fs::read_dir(dir.path().join(&domain))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(recordings.len(), 1, "{recordings:?}");
    check(&recordings[0], 8.0);
    assert_eq!(counters_lost(&line), 0, "the recorder lost samples: {line}");
}
