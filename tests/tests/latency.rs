//! Stage stamps written by several processes combine into the right latency figures.

use russ_core::Stage;
use russ_core::latency::{LatencyRecorder, name_str};
use russ_ipc::{Domain, Ipc, Shape, channels};
use russ_tests::{Peer, bin, unique_domain};
use std::process::Command;
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;

#[test]
fn stamps_from_two_processes_give_the_injected_stage_and_end_to_end_latencies() {
    let d = unique_domain("lat");
    let domain = Domain::new(&d).unwrap();
    let ipc = Ipc::open("latency-test", &domain).unwrap();
    let masks = ipc
        .subscriber::<channels::Masks>(Shape::image(64, 64))
        .unwrap();
    let stage = |mode: &str| {
        let mut cmd = Command::new(bin("stage_peer"));
        cmd.args([mode, &d]);
        Peer::spawn(cmd)
    };
    let seg = stage("seg");
    let grab = stage("grab");
    let mut rec = LatencyRecorder::new(15 * MS);
    let mut n = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while n < 20 && Instant::now() < deadline {
        while let Some(mask) = masks.receive().unwrap() {
            let trace = mask.header().trace;
            // The controller's first command from this mask: 1 ms after the segmenter finished.
            rec.record_trace(&trace, trace.stamp(Stage::Segmenter).done_ns + MS);
            n += 1;
        }
        masks.wait(Duration::from_millis(50));
    }
    assert!(n >= 20, "only {n} masks arrived");
    let snap = rec.snapshot("test", 0, 0);
    let row = |name: &str| {
        *snap
            .rows()
            .iter()
            .find(|r| name_str(&r.name) == name)
            .unwrap()
    };
    // hdrhistogram keeps 3 significant digits: compare within 0.1 %.
    let near = |v: u64, ms: u64| (v as f64 - (ms * MS) as f64).abs() <= (ms * MS) as f64 * 1e-3;
    for (name, ms) in [
        ("grabber", 2),
        ("capture->grabber", 2),
        ("segmenter", 10),
        ("capture->segmenter", 15),
        ("end-to-end", 16),
    ] {
        let r = row(name);
        assert!(
            near(r.p50_ns, ms) && near(r.max_ns, ms),
            "{name}: p50 {} max {} ns, expected {ms} ms",
            r.p50_ns,
            r.max_ns
        );
        assert_eq!(r.count, n as u64, "{name}");
    }
    assert_eq!(
        row("end-to-end").misses,
        n as u64,
        "16 ms is over the 15 ms budget"
    );
    assert_eq!(row("capture->grabber").misses, 0);
    drop(grab);
    drop(seg);
    drop(masks);
    drop(ipc);
    domain.remove_leftover_files();
}
