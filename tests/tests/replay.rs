//! `russ replay` end to end: a short demo's recording played back twice through the real
//! grabber, gaze, history, estimator and segmenter processes, once as fast as the pipeline
//! goes and once at the recorded pace, and the two replays' masks compared bit for bit. Their
//! frames and masks are read back from the replays' own recordings with the `mcap` crate.

use russ_recorder::playback::Playback;
use russ_tests::{bin, run_demo, short_scan_config, unique_domain};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn run(args: &[&str], paths: &[&Path]) -> String {
    let mut command = Command::new(bin("russ"));
    command.args(args).args(paths).env_remove("RUSS_DOMAIN");
    let out = command.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "russ {args:?} {paths:?}: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn named_recording(stdout: &str) -> PathBuf {
    stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("recording: "))
        .map(PathBuf::from)
        .unwrap_or_else(|| panic!("no recording named: {stdout}"))
}

fn masks_by_frame(recording: &Path) -> BTreeMap<u64, Vec<u8>> {
    Playback::read(recording)
        .unwrap()
        .0
        .masks
        .into_iter()
        .map(|m| (m.result.seq, m.pixels))
        .collect()
}

#[test]
fn two_replays_of_a_recording_make_the_same_masks_bit_for_bit_at_any_speed() {
    let dir = tempfile::tempdir().unwrap();
    let config = short_scan_config(dir.path(), &unique_domain("replay"), 0.005);
    // The short scan holds up to about 30 voting fixations, and as few as 3 were seen (the live
    // run's gaze decides): let the drift correction start after 2, so that the replays' masks
    // depend on it.
    let text = std::fs::read_to_string(&config).unwrap();
    let sooner = text.replacen("min_fixations = 30 ", "min_fixations = 2 ", 1);
    assert_ne!(sooner, text, "the test config sets min_fixations = 30");
    std::fs::write(&config, sooner).unwrap();
    let stdout = run_demo(&config, &dir.path().join("demo"), &[]);
    let original = named_recording(&stdout);
    let frames: Vec<u64> = Playback::read(&original)
        .unwrap()
        .0
        .frames
        .iter()
        .map(|f| f.info.seq)
        .collect();
    assert!(frames.len() > 30, "{} frames recorded", frames.len());

    let (fast, paced) = (dir.path().join("fast"), dir.path().join("paced"));
    let fast_out = run(&["replay", "--speed", "max", "--out"], &[&fast, &original]);
    let paced_out = run(&["replay", "--speed", "1", "--out"], &[&paced, &original]);
    // Each replay compares itself with the live run; that run may have been behind.
    for out in [&fast_out, &paced_out] {
        assert!(out.contains("masks identical to the recording's"), "{out}");
    }
    let (a, b) = (
        masks_by_frame(&named_recording(&fast_out)),
        masks_by_frame(&named_recording(&paced_out)),
    );
    // Every recorded frame made a mask in each replay (none skipped), under its own number.
    assert_eq!(a.keys().copied().collect::<Vec<_>>(), frames);
    assert_eq!(b.keys().copied().collect::<Vec<_>>(), frames);
    let differing: Vec<u64> = a
        .iter()
        .filter(|(seq, mask)| b[seq] != **mask)
        .map(|(seq, _)| *seq)
        .collect();
    assert!(
        differing.is_empty(),
        "{} of {} masks differ between the replays, the first at frame {:?}",
        differing.len(),
        a.len(),
        differing.first()
    );
    assert!(
        a.values().any(|m| m.iter().any(|&v| v != 0)),
        "no mask found a vessel"
    );
    // The masks depend on the gaze drift correction (which waits for the low-priority
    // vessel-map service's maps); it must have moved the gaze for this to test that.
    for out in [&fast, &paced] {
        let log = std::fs::read_to_string(out.join("system.log")).unwrap();
        let counters = log
            .lines()
            .rfind(|l| l.contains("history counters:"))
            .unwrap_or_else(|| panic!("no history counters in {}", out.display()));
        let offset = counters
            .split_whitespace()
            .find_map(|w| w.strip_prefix("drift_offset_px="))
            .unwrap_or_else(|| panic!("no drift offset in {counters}"));
        assert_ne!(
            offset, "0.00,0.00",
            "the correction never acted: {counters}"
        );
    }
}
