//! `russ-grabber` in its `sim` and `replay` modes, publishing to this test process through real
//! channels; all-black and saturated frames counted and reported; its clear refusals of a bad
//! replay folder and a missing V4L2 device.

use russ_core::messages::FrameSource;
use russ_ipc::{Domain, Ipc, Shape, channels};
use russ_sim::image::{GrayImage, write_png_gray};
use russ_tests::{Peer, bin, unique_domain};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(15);
const SIZE: u32 = 64;

/// Writes a config for a 64 x 64 grabber with `grabber` as its `[grabber]` body.
fn config(dir: &Path, domain: &str, grabber: &str) -> std::path::PathBuf {
    let text = format!(
        "[system]\ndomain = \"{domain}\"\n\n[sizes]\nframe_width = {SIZE}\nframe_height = {SIZE}\n\n\
         [sim.probe]\nwidth_px = {SIZE}\nheight_px = {SIZE}\n\n[grabber]\n{grabber}\n"
    );
    let path = dir.join("system.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn grabber(config: &Path, domain: &str) -> Peer {
    let mut cmd = Command::new(bin("russ-grabber"));
    cmd.arg("--config").arg(config).env("RUSS_DOMAIN", domain);
    Peer::spawn(cmd)
}

/// A grabber replaying, at 50 Hz and looping (or, from `start_with`, as its keys say), a folder
/// of uniform 32 x 32 PNGs (upscaled to 64 x 64 by the grabber), with a subscriber to its
/// frames.
struct ReplayGrabber {
    _dir: tempfile::TempDir,
    _ipc: Ipc,
    frames: russ_ipc::SliceSubscriber<channels::Frames>,
    domain: String,
    peer: Peer,
}

impl ReplayGrabber {
    fn start(tag: &str, levels: &[(&str, u8)]) -> ReplayGrabber {
        Self::start_with(tag, levels, "", true)
    }

    /// `grabber` adds lines to `[grabber]`.
    fn start_with(
        tag: &str,
        levels: &[(&str, u8)],
        grabber_keys: &str,
        looping: bool,
    ) -> ReplayGrabber {
        let dir = tempfile::tempdir().unwrap();
        let frames_dir = dir.path().join("frames");
        std::fs::create_dir(&frames_dir).unwrap();
        for &(name, level) in levels {
            let image = GrayImage {
                width: 32,
                height: 32,
                pixels: vec![level; 32 * 32],
            };
            write_png_gray(&frames_dir.join(name), &image).unwrap();
        }
        let domain = unique_domain(tag);
        let ipc = Ipc::open("grabber-test", &Domain::new(&domain).unwrap()).unwrap();
        let frames = ipc
            .subscriber::<channels::Frames>(Shape::image(SIZE, SIZE))
            .unwrap();
        let body = format!(
            "source = \"replay\"\n{grabber_keys}\n[grabber.replay]\ndir = \"{}\"\nrate_hz = 50\n\
             looping = {looping}",
            frames_dir.display()
        );
        let peer = grabber(&config(dir.path(), &domain, &body), &domain);
        ReplayGrabber {
            _dir: dir,
            _ipc: ipc,
            frames,
            domain,
            peer,
        }
    }
}

/// Stops the grabber with SIGTERM and checks it exits 0; removes the domain's files.
fn stop(mut peer: Peer, domain: &str) {
    peer.signal(libc::SIGTERM);
    let status = peer.wait_exit(WAIT).expect("grabber exits on SIGTERM");
    assert_eq!(status.code(), Some(0), "{status:?}");
    Domain::new(domain).unwrap().remove_leftover_files();
}

/// Exit code and stderr of a grabber that must refuse to start.
fn refusal(config: &Path, domain: &str) -> (Option<i32>, String) {
    let out = Command::new(bin("russ-grabber"))
        .arg("--config")
        .arg(config)
        .env("RUSS_DOMAIN", domain)
        .output()
        .unwrap();
    Domain::new(domain).unwrap().remove_leftover_files();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn sim_frames_and_truth_reach_another_process() {
    let dir = tempfile::tempdir().unwrap();
    let d = unique_domain("grabsim");
    let ipc = Ipc::open("grabber-test", &Domain::new(&d).unwrap()).unwrap();
    let shape = Shape::image(SIZE, SIZE);
    let frames = ipc.subscriber::<channels::Frames>(shape).unwrap();
    let truths = ipc.subscriber::<channels::SimTruth>(shape).unwrap();
    let peer = grabber(
        &config(dir.path(), &d, "source = \"sim\"\nrate_hz = 30"),
        &d,
    );

    let mut seqs = Vec::new();
    let mut truth_seqs = Vec::new();
    let deadline = Instant::now() + WAIT;
    while (seqs.len() < 4 || truth_seqs.len() < 4) && Instant::now() < deadline {
        frames.wait(Duration::from_millis(50));
        while let Some(f) = frames.receive().unwrap() {
            let h = f.header();
            assert_eq!((h.width, h.height), (SIZE, SIZE));
            assert_eq!(h.source, FrameSource::Sim as u8);
            assert!(h.pixel_spacing_mm.iter().all(|&s| s > 0.0));
            let stamp = h.trace.stamp(russ_core::clock::Stage::Grabber);
            assert!(stamp.done_ns >= stamp.received_ns && stamp.received_ns > 0);
            assert!(
                f.payload().iter().any(|&p| p > 0),
                "a B-mode frame is not black"
            );
            seqs.push(h.trace.seq);
        }
        while let Some(t) = truths.receive().unwrap() {
            let h = t.header();
            assert_eq!((h.width, h.height), (SIZE, SIZE));
            for slot in 0..h.n_vessels as usize {
                let area = t
                    .payload()
                    .iter()
                    .filter(|&&m| m & (1 << slot) != 0)
                    .count();
                assert_eq!(area as u32, h.vessels[slot].area_px);
            }
            truth_seqs.push(h.trace.seq);
        }
    }
    assert!(seqs.len() >= 4, "frames: {seqs:?}");
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    assert!(
        truth_seqs.iter().all(|s| seqs.contains(s)),
        "truth seqs {truth_seqs:?} not among frame seqs {seqs:?}"
    );
    stop(peer, &d);
}

#[test]
fn replay_plays_a_png_folder_in_order_and_loops() {
    // Names sort as 0, 1, 2.
    let replay = ReplayGrabber::start("grabreplay", &[("b.png", 20), ("a.png", 10), ("c.png", 30)]);
    let (peer, d, sub) = (replay.peer, replay.domain, replay.frames);
    let mut levels = Vec::new();
    let deadline = Instant::now() + WAIT;
    while levels.len() < 7 && Instant::now() < deadline {
        sub.wait(Duration::from_millis(50));
        while let Some(f) = sub.receive().unwrap() {
            assert_eq!(f.header().source, FrameSource::Replay as u8);
            let px = f.payload();
            assert!(
                px.iter().all(|&p| p == px[0]),
                "a uniform PNG stays uniform"
            );
            levels.push((f.header().trace.seq, px[0]));
        }
    }
    assert!(levels.len() >= 7, "{levels:?}");
    for (seq, level) in &levels {
        assert_eq!(*level, [10, 20, 30][(*seq % 3) as usize], "{levels:?}");
    }
    stop(peer, &d);
}

#[test]
fn all_black_and_saturated_frames_go_out_counted_and_reported() {
    let replay = ReplayGrabber::start(
        "grabcontent",
        &[("a.png", 0), ("b.png", 255), ("c.png", 90)],
    );
    let (peer, d, sub) = (replay.peer, replay.domain, replay.frames);
    peer.expect_line(WAIT, "the all-black warning", |l| {
        l.contains("is all black (brightest grey 0)")
    });
    peer.expect_line(WAIT, "the saturated warning", |l| {
        l.contains("is saturated (darkest grey 255)")
    });
    // They still go out: the segmenter finds nothing in them and the controller holds.
    let mut levels = std::collections::BTreeSet::new();
    let deadline = Instant::now() + WAIT;
    while levels.len() < 3 && Instant::now() < deadline {
        sub.wait(Duration::from_millis(50));
        while let Some(f) = sub.receive().unwrap() {
            levels.insert(f.payload()[0]);
        }
    }
    assert_eq!(levels.into_iter().collect::<Vec<_>>(), [0, 90, 255]);
    peer.signal(libc::SIGTERM);
    let line = peer.expect_line(WAIT, "the counters at stop", |l| {
        l.contains("grabber counters:")
    });
    let count = |key: &str| -> u64 {
        line.split_whitespace()
            .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {key} in {line}"))
    };
    let frames = count("frames");
    assert!(count("all_black") >= 1 && count("saturated") >= 1, "{line}");
    // One frame in three of each kind (the counts trail the frames by at most one each).
    assert!(
        count("all_black") + count("saturated") <= 2 * frames / 3 + 2,
        "{line}"
    );
    drop(sub);
    stop(peer, &d);
}

#[test]
fn bad_replay_folders_are_refused_with_the_problem_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = unique_domain("grabbad");
    let missing = dir.path().join("no-such-folder");
    let body = format!(
        "source = \"replay\"\n[grabber.replay]\ndir = \"{}\"",
        missing.display()
    );
    let (code, err) = refusal(&config(dir.path(), &d, &body), &d);
    assert_eq!(code, Some(2), "start-up failure: {err}");
    assert!(
        err.contains("no-such-folder") && err.contains("cannot read"),
        "{err}"
    );

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let body = format!(
        "source = \"replay\"\n[grabber.replay]\ndir = \"{}\"",
        empty.display()
    );
    let (code, err) = refusal(&config(dir.path(), &d, &body), &d);
    assert_eq!(code, Some(2), "start-up failure: {err}");
    assert!(err.contains("no *.png frames"), "{err}");

    std::fs::write(empty.join("broken.png"), b"not a png").unwrap();
    let (code, err) = refusal(&config(dir.path(), &d, &body), &d);
    assert_eq!(code, Some(2), "start-up failure: {err}");
    assert!(err.contains("broken.png"), "{err}");
}

#[test]
fn a_missing_v4l2_device_is_refused_with_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let d = unique_domain("grabv4l2");
    let body = "source = \"v4l2\"\n[grabber.v4l2]\ndevice = \"/dev/video-russ-test-missing\"";
    let (code, err) = refusal(&config(dir.path(), &d, body), &d);
    assert_eq!(code, Some(2), "start-up failure: {err}");
    assert!(
        err.contains("/dev/video-russ-test-missing") && err.contains("cannot open"),
        "{err}"
    );
}

#[test]
fn a_stalled_frame_source_is_reported_as_such_and_counted() {
    let replay = ReplayGrabber::start_with(
        "grabstall",
        &[("a.png", 90), ("b.png", 100), ("c.png", 110)],
        "stall_ms = 200",
        false,
    );
    let (peer, d, sub) = (replay.peer, replay.domain, replay.frames);
    // Three frames, then none: a stall, named with its cause.
    let line = peer.expect_line(WAIT, "the stall warning", |l| {
        l.contains("frame source stalled")
    });
    assert!(line.contains("the replay has ended"), "{line}");
    std::thread::sleep(Duration::from_millis(500));
    peer.signal(libc::SIGTERM);
    let line = peer.expect_line(WAIT, "the counters at stop", |l| {
        l.contains("grabber counters:")
    });
    assert!(line.contains("frames=3 "), "{line}");
    assert!(
        line.ends_with("stalls=1"),
        "one stall, counted once: {line}"
    );
    drop(sub);
    stop(peer, &d);
}
