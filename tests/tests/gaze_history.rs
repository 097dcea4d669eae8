//! The gaze and history services as real processes: malformed gaze datagrams over real UDP,
//! history windows across restarts of their reader and of the history service itself, and
//! the history's drift correction moving an offset tracker's gaze back onto the vessel.
//!
//! Each test has its own iceoryx2 domain, config file and UDP port. Sizes are small (frames
//! 64 x 64, heatmaps and masks 16 x 16, 64-frame windows) to keep the tests fast.

use russ_core::monotonic_ns;
use russ_gaze::{TrackerSample, datagram};
use russ_ipc::Domain;
use russ_tests::{Peer, bin, free_udp_port, unique_domain};
use std::collections::HashMap;
use std::net::UdpSocket;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(15);
const SIDE: &str = "16";
const FRAMES: &str = "64";

/// A config with the test sizes and `gaze` settings.
fn write_config(dir: &Path, gaze: &str) -> std::path::PathBuf {
    let path = dir.join("system.toml");
    let text = format!(
        "[sizes]\nframe_width = 64\nframe_height = 64\nsegmenter_size = {SIDE}\n\
         history_size = {SIDE}\nhistory_frames = {FRAMES}\n\n[gaze]\n{gaze}\n"
    );
    std::fs::write(&path, text).expect("write config");
    path
}

fn service(name: &str, config: &Path, domain: &str) -> Peer {
    let mut cmd = Command::new(bin(name));
    cmd.env("RUSS_CONFIG", config).env("RUSS_DOMAIN", domain);
    Peer::spawn(cmd)
}

fn gaze_peer(args: &[&str]) -> Peer {
    let mut cmd = Command::new(bin("gaze_peer"));
    cmd.args(args);
    Peer::spawn(cmd)
}

/// `key=value` fields of a line.
fn fields(line: &str) -> HashMap<String, u64> {
    line.split_whitespace()
        .filter_map(|f| f.split_once('='))
        .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
        .collect()
}

fn field(line: &str, key: &str) -> u64 {
    fields(line)[key]
}

/// Peers are SIGKILLed when dropped; remove what they left so /dev/shm stays clean.
fn cleanup(domain: &str) {
    Domain::new(domain).unwrap().remove_leftover_files();
}

/// Datagram tools: every sample gets a fresh, increasing tracker time on the host clock.
struct Tracker {
    socket: UdpSocket,
    target: String,
    sequence: u32,
}

impl Tracker {
    fn now() -> i64 {
        monotonic_ns() as i64
    }

    fn datagram(&mut self, samples: &[TrackerSample]) -> Vec<u8> {
        let mut out = Vec::new();
        datagram::encode(self.sequence, samples, &mut out).expect("encode");
        self.sequence += 1;
        out
    }

    fn sample(xy: [f32; 2]) -> TrackerSample {
        TrackerSample::gaze(Self::now(), xy)
    }

    fn send(&self, bytes: &[u8]) {
        self.socket.send_to(bytes, &self.target).expect("send");
    }
}

#[test]
fn malformed_gaze_datagrams_are_dropped_and_counted_and_valid_gaze_still_makes_heatmaps() {
    let domain = unique_domain("gazeudp");
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let config = write_config(
        dir.path(),
        &format!("source = \"udp\"\nudp_bind = \"127.0.0.1:{port}\""),
    );
    let mut gaze = service("russ-gaze", &config, &domain);
    gaze.expect_line(WAIT, "listening", |l| l.contains("listening"));
    let heatmaps = gaze_peer(&["heatmaps", &domain, SIDE]);
    heatmaps.expect_line(WAIT, "ready", |l| l == "ready");
    let _frames = gaze_peer(&["frames", &domain, "64", "33"]);
    heatmaps.expect_line(WAIT, "an empty heatmap", |l| l.starts_with("heatmap "));

    let mut tracker = Tracker {
        socket: UdpSocket::bind("127.0.0.1:0").unwrap(),
        target: format!("127.0.0.1:{port}"),
        sequence: 0,
    };
    let centre = [0.5, 0.5];
    let valid = tracker.datagram(&[Tracker::sample(centre)]);
    let mut malformed: Vec<Vec<u8>> = Vec::new();
    malformed.push(valid[..10].to_vec()); // shorter than the header
    malformed.push([valid.clone(), vec![0; 3]].concat()); // trailing bytes
    malformed.push(valid[..valid.len() - 5].to_vec()); // truncated sample
    let mut oversized = valid.clone();
    oversized.resize(2000, 0); // more than the largest datagram
    malformed.push(oversized);
    let mut bad_magic = tracker.datagram(&[Tracker::sample(centre)]);
    bad_magic[0] = b'X';
    malformed.push(bad_magic);
    let mut bad_version = tracker.datagram(&[Tracker::sample(centre)]);
    bad_version[4] = 2;
    malformed.push(bad_version);
    let mut bad_flags = tracker.datagram(&[Tracker::sample(centre)]);
    bad_flags[6] = 1;
    malformed.push(bad_flags);
    for bad_sample in [
        [f32::NAN, 0.5],
        [0.5, f32::INFINITY],
        [1.5, 0.5],  // off the screen, beyond the margin
        [0.05, 0.5], // on the screen, left of the image
    ] {
        malformed.push(tracker.datagram(&[Tracker::sample(bad_sample)]));
    }
    let negative_time = TrackerSample::gaze(-5, centre);
    malformed.push(tracker.datagram(&[negative_time]));
    for bytes in &malformed {
        tracker.send(bytes);
    }

    // The service is still there and turns valid gaze into heatmaps.
    let deadline = Instant::now() + WAIT;
    let mut with_gaze = None;
    while Instant::now() < deadline && with_gaze.is_none() {
        let d = tracker.datagram(&[Tracker::sample(centre)]);
        tracker.send(&d);
        std::thread::sleep(Duration::from_millis(10));
        let line = heatmaps.expect_line(WAIT, "a heatmap", |l| l.starts_with("heatmap "));
        if field(&line, "n_valid") > 0 {
            with_gaze = Some(line);
        }
    }
    let line = with_gaze.expect("a heatmap with gaze");
    // The centre of the image is pixel (8, 8) of the 16 x 16 heatmap, at the peak.
    assert_eq!(field(&line, "peak"), 8 * 16 + 8, "{line}");
    assert!(line.ends_with("max=1"), "{line}");

    gaze.signal(libc::SIGTERM);
    let counters = gaze.expect_line(WAIT, "final counters", |l| l.starts_with("gaze counters:"));
    let c = fields(&counters);
    for (key, expected) in [
        ("datagrams_bad_length", 4),
        ("datagrams_bad_magic", 1),
        ("datagrams_bad_version", 1),
        ("datagrams_bad_flags", 1),
        ("samples_nan", 1),
        ("samples_infinite", 1),
        ("samples_out_of_range", 1),
        ("samples_off_image", 1),
        ("samples_negative_time", 1),
    ] {
        assert_eq!(c[key], expected, "{key} in {counters}");
    }
    assert!(c["samples_accepted"] >= 1, "{counters}");
    assert!(c["heatmaps_with_gaze"] >= 1, "{counters}");
    let status = gaze.wait_exit(WAIT).expect("gaze exits on SIGTERM");
    assert_eq!(status.code(), Some(0));
    drop(heatmaps);
    cleanup(&domain);
}

fn is_window(line: &str) -> bool {
    line.starts_with("window ")
}

fn good(line: &str) -> bool {
    let f = fields(line);
    f["gaze_ok"] == 1 && f["masks_ok"] == 1
}

#[test]
fn a_restarted_estimator_gets_a_full_contiguous_window_first() {
    let domain = unique_domain("histest");
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "");
    let _history = service("russ-history", &config, &domain);
    let _feed = gaze_peer(&["feed", &domain, SIDE, FRAMES]);
    let mut reader = gaze_peer(&["windows", &domain, SIDE, FRAMES]);
    let full = reader.expect_line(WAIT, "a full window", |l| {
        is_window(l) && field(l, "filled") == 64
    });
    assert!(good(&full), "{full}");
    reader.signal(libc::SIGKILL);
    reader.wait_exit(WAIT).expect("reader killed");
    std::thread::sleep(Duration::from_millis(300));
    let again = gaze_peer(&["windows", &domain, SIDE, FRAMES]);
    let first = again.expect_line(WAIT, "the first window back", is_window);
    assert_eq!(field(&first, "filled"), 64, "{first}");
    assert!(good(&first), "{first}");
    // Every mask of a full window of a running system is there (the first one scrolled out).
    assert_eq!(field(&first, "mask_zero"), 0, "{first}");
    assert!(
        field(&first, "seq") > field(&full, "seq"),
        "{first} after {full}"
    );
    drop(again);
    cleanup(&domain);
}

#[test]
fn a_restarted_history_service_fills_again_from_empty() {
    let domain = unique_domain("hisrst");
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "");
    let mut history = service("russ-history", &config, &domain);
    let _feed = gaze_peer(&["feed", &domain, SIDE, FRAMES]);
    let reader = gaze_peer(&["windows", &domain, SIDE, FRAMES]);
    reader.expect_line(WAIT, "a full window", |l| {
        is_window(l) && field(l, "filled") == 64
    });
    history.signal(libc::SIGKILL);
    history.wait_exit(WAIT).expect("history killed");
    let _history = service("russ-history", &config, &domain);
    let refill = reader.expect_line(WAIT, "a window of the new history", |l| {
        is_window(l) && field(l, "filled") < 8
    });
    assert!(good(&refill), "{refill}");
    let mut filled = field(&refill, "filled");
    let mut seq = field(&refill, "seq");
    while filled < 64 {
        let next = reader.expect_line(WAIT, "the next window", is_window);
        assert!(good(&next), "{next}");
        // The window grows by one frame per heatmap (the reader may skip windows).
        let (next_seq, next_filled) = (field(&next, "seq"), field(&next, "filled"));
        assert!(next_seq > seq, "{next}");
        assert_eq!(next_filled, (filled + next_seq - seq).min(64), "{next}");
        // Only the mask of the frame before the restart can be missing.
        assert!(field(&next, "mask_zero") <= 1, "{next}");
        (filled, seq) = (next_filled, next_seq);
    }
    drop(reader);
    cleanup(&domain);
}

#[test]
fn gaze_silence_is_stated_in_heatmaps_and_windows_and_ends_with_the_next_sample() {
    let domain = unique_domain("silence");
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let config = write_config(
        dir.path(),
        &format!("source = \"udp\"\nudp_bind = \"127.0.0.1:{port}\"\nsilence_ms = 300"),
    );
    let gaze = service("russ-gaze", &config, &domain);
    gaze.expect_line(WAIT, "listening", |l| l.contains("listening"));
    let _history = service("russ-history", &config, &domain);
    let heatmaps = gaze_peer(&["heatmaps", &domain, SIDE]);
    heatmaps.expect_line(WAIT, "ready", |l| l == "ready");
    let windows = gaze_peer(&["windows", &domain, SIDE, FRAMES]);
    windows.expect_line(WAIT, "ready", |l| l == "ready");
    let _frames = gaze_peer(&["frames", &domain, "64", "33"]);
    let silent = |l: &str| field(l, "silent") == 1;
    // No tracker yet: silent from the first heatmap on, and the history's windows say so.
    let first = heatmaps.expect_line(WAIT, "a heatmap", |l| l.starts_with("heatmap "));
    assert!(silent(&first), "{first}");
    windows.expect_line(WAIT, "a silent window", |l| is_window(l) && silent(l));

    let mut tracker = Tracker {
        socket: UdpSocket::bind("127.0.0.1:0").unwrap(),
        target: format!("127.0.0.1:{port}"),
        sequence: 0,
    };
    let until = Instant::now() + Duration::from_millis(800);
    while Instant::now() < until {
        let d = tracker.datagram(&[Tracker::sample([0.5, 0.5])]);
        tracker.send(&d);
        std::thread::sleep(Duration::from_millis(10));
    }
    heatmaps.expect_line(WAIT, "a heatmap with gaze present", |l| {
        l.starts_with("heatmap ") && !silent(l)
    });
    windows.expect_line(WAIT, "a window with gaze present", |l| {
        is_window(l) && !silent(l)
    });
    // The tracker stops: 300 ms later the heatmaps and windows are silent again.
    heatmaps.expect_line(WAIT, "silent again", |l| {
        l.starts_with("heatmap ") && silent(l)
    });
    windows.expect_line(WAIT, "a silent window again", |l| is_window(l) && silent(l));

    gaze.signal(libc::SIGTERM);
    let counters = gaze.expect_line(WAIT, "final counters", |l| l.starts_with("gaze counters:"));
    assert_eq!(fields(&counters)["silences"], 2, "{counters}");
    drop((heatmaps, windows));
    cleanup(&domain);
}

/// The `x,y` pair of `key=x,y` in a `drift` line.
fn point(line: &str, key: &str) -> [f32; 2] {
    let value = line
        .split_whitespace()
        .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("no {key} in {line}"));
    let mut xy = value.split(',').map(|v| v.parse::<f32>().expect("number"));
    [xy.next().unwrap(), xy.next().unwrap()]
}

#[test]
fn the_history_moves_an_offset_trackers_gaze_onto_the_vessel_its_vessel_maps_show() {
    let domain = unique_domain("drift");
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "");
    let history = service("russ-history", &config, &domain);
    let offset = [3.0f32, -2.0];
    let feed = gaze_peer(&["drift", &domain, SIDE, FRAMES, "3", "-2"]);
    let miss = |l: &str| {
        let (g, v) = (point(l, "gaze"), point(l, "vessel"));
        [g[0] - v[0], g[1] - v[1]]
    };
    let is_drift = |l: &str| l.starts_with("drift ");
    // Before enough fixations have voted the gaze goes into the window as the tracker saw it.
    let first = feed.expect_line(WAIT, "a window", is_drift);
    let m = miss(&first);
    assert!(
        (m[0] - offset[0]).abs() < 0.3 && (m[1] - offset[1]).abs() < 0.3,
        "{first}"
    );
    // Then on the vessel.
    let corrected = feed.expect_line(WAIT, "a window 150 frames on", |l| {
        is_drift(l) && field(l, "seq") >= 150
    });
    let m = miss(&corrected);
    assert!(m[0].abs() < 0.3 && m[1].abs() < 0.3, "{corrected}");
    history.signal(libc::SIGTERM);
    let counters = history.expect_line(WAIT, "final counters", |l| {
        l.starts_with("history counters:")
    });
    let found = point(&counters, "drift_offset_px");
    assert!(
        (found[0] - offset[0]).abs() < 0.3 && (found[1] - offset[1]).abs() < 0.3,
        "{counters}"
    );
    drop(feed);
    cleanup(&domain);
}

#[test]
fn when_the_vessel_maps_stop_the_history_waits_for_one_and_then_keeps_the_correction_it_found() {
    let domain = unique_domain("maps-stop");
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "");
    let history = service("russ-history", &config, &domain);
    let feed = gaze_peer(&["drift", &domain, SIDE, FRAMES, "3", "-2", "120"]);
    let is_drift = |l: &str| l.starts_with("drift ");
    // Long after the last map the windows still come, with the gaze still on the vessel.
    let last = feed.expect_line(WAIT, "a window 100 frames after the last map", |l| {
        is_drift(l) && field(l, "seq") >= 220
    });
    let (g, v) = (point(&last, "gaze"), point(&last, "vessel"));
    assert!(
        (g[0] - v[0]).abs() < 0.3 && (g[1] - v[1]).abs() < 0.3,
        "{last}"
    );
    history.signal(libc::SIGTERM);
    let counters = history.expect_line(WAIT, "final counters", |l| {
        l.starts_with("history counters:")
    });
    // One window waited for the map that never came; the windows after it did not.
    assert_eq!(field(&counters, "late_vessel_maps"), 1, "{counters}");
    drop(feed);
    cleanup(&domain);
}

#[test]
fn with_the_drift_correction_off_the_history_neither_moves_the_gaze_nor_waits_for_vessel_maps() {
    let domain = unique_domain("drift-off");
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "\n[history.drift_correction]\nenabled = false");
    let history = service("russ-history", &config, &domain);
    let feed = gaze_peer(&["drift", &domain, SIDE, FRAMES, "3", "-2", "120"]);
    let last = feed.expect_line(WAIT, "a window after the last map", |l| {
        l.starts_with("drift ") && field(l, "seq") >= 160
    });
    let (g, v) = (point(&last, "gaze"), point(&last, "vessel"));
    assert!(
        (g[0] - v[0] - 3.0).abs() < 0.3 && (g[1] - v[1] + 2.0).abs() < 0.3,
        "the gaze was moved: {last}"
    );
    history.signal(libc::SIGTERM);
    let counters = history.expect_line(WAIT, "final counters", |l| {
        l.starts_with("history counters:")
    });
    assert_eq!(field(&counters, "late_vessel_maps"), 0, "{counters}");
    assert_eq!(field(&counters, "drift_votes"), 0, "{counters}");
    drop(feed);
    cleanup(&domain);
}
