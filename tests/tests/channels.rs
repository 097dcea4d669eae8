//! Real processes exchanging full-size frames over the typed iceoryx2 channels.

use russ_ipc::Domain;
use russ_tests::{Peer, bin, unique_domain};
use std::process::Command;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(20);

fn peer(args: &[&str]) -> Peer {
    let mut cmd = Command::new(bin("ipc_peer"));
    cmd.args(args);
    Peer::spawn(cmd)
}

fn seq_of(line: &str, prefix: &str) -> Option<u64> {
    line.strip_prefix(prefix)
        .and_then(|s| s.trim().parse().ok())
}

#[test]
fn subscriber_survives_a_killed_publisher_and_reads_its_replacement() {
    let d = unique_domain("pubkill");
    let sub = peer(&["sub", &d, "256", "256"]);
    sub.expect_line(WAIT, "ready", |l| l == "ready");
    let mut first = peer(&["pub", &d, "256", "256", "0"]);
    sub.expect_line(WAIT, "frames from the first publisher", |l| {
        seq_of(l, "got ").is_some_and(|s| s >= 10)
    });
    first.signal(libc::SIGKILL);
    first.wait_exit(WAIT).expect("publisher killed");
    let _second = peer(&["pub", &d, "256", "256", "100000"]);
    sub.expect_line(WAIT, "frames from the replacement publisher", |l| {
        assert!(!l.starts_with("bad"), "corrupt frame: {l}");
        seq_of(l, "got ").is_some_and(|s| s >= 100_010)
    });
    drop(sub);
    drop(_second);
    cleanup(&d);
}

#[test]
fn publisher_survives_a_killed_subscriber_and_feeds_its_replacement() {
    let d = unique_domain("subkill");
    let publisher = peer(&["pub", &d, "256", "256", "0"]);
    let mut first = peer(&["sub", &d, "256", "256"]);
    first.expect_line(WAIT, "frames", |l| seq_of(l, "got ").is_some());
    first.signal(libc::SIGKILL);
    first.wait_exit(WAIT).expect("subscriber killed");
    // The publisher must not block on the dead subscriber: it keeps sending.
    let before = seq_of(
        &publisher.expect_line(WAIT, "sent", |l| l.starts_with("sent ")),
        "sent ",
    )
    .unwrap();
    publisher.expect_line(WAIT, "sending continues", |l| {
        seq_of(l, "sent ").is_some_and(|s| s >= before + 100)
    });
    let second = peer(&["sub", &d, "256", "256"]);
    second.expect_line(WAIT, "frames in the replacement subscriber", |l| {
        assert!(!l.starts_with("bad"), "corrupt frame: {l}");
        seq_of(l, "got ").is_some_and(|s| s > before)
    });
    drop(second);
    drop(publisher);
    cleanup(&d);
}

#[test]
fn a_second_publisher_of_a_single_publisher_channel_is_refused_by_name() {
    let d = unique_domain("second-pub");
    let publisher = peer(&["pub", &d, "256", "256", "0"]);
    publisher.expect_line(WAIT, "sent", |l| l.starts_with("sent "));
    let mut second = peer(&["pub", &d, "256", "256", "0"]);
    let line = second.expect_line(WAIT, "publisher refused", |l| l.starts_with("stderr:"));
    assert!(
        line.contains("russ/frame") && line.contains("another process already publishes it"),
        "{line}"
    );
    assert_eq!(second.wait_exit(WAIT).and_then(|s| s.code()), Some(2));
    drop(publisher);
    cleanup(&d);
}

#[test]
fn a_size_mismatch_is_a_clear_error_at_open() {
    let d = unique_domain("shape");
    let publisher = peer(&["pub", &d, "256", "256", "0"]);
    publisher.expect_line(WAIT, "sent", |l| l.starts_with("sent "));
    let mut wrong = peer(&["sub", &d, "128", "128"]);
    let line = wrong.expect_line(WAIT, "shape error", |l| l.starts_with("stderr:"));
    assert!(
        line.contains("different shape") && line.contains("128x128") && line.contains("russ/frame"),
        "{line}"
    );
    assert_eq!(wrong.wait_exit(WAIT).and_then(|s| s.code()), Some(2));
    drop(publisher);
    cleanup(&d);
}

#[test]
fn a_type_mismatch_is_a_clear_error_at_open() {
    let d = unique_domain("type");
    let publisher = peer(&["pub", &d, "256", "256", "0"]);
    publisher.expect_line(WAIT, "sent", |l| l.starts_with("sent "));
    let mut wrong = peer(&["wrong-type", &d]);
    let line = wrong.expect_line(WAIT, "type error", |l| {
        l.starts_with("stderr:") || l == "opened"
    });
    assert!(
        line.contains("different message type") && line.contains("russ/frame"),
        "{line}"
    );
    assert_eq!(wrong.wait_exit(WAIT).and_then(|s| s.code()), Some(2));
    drop(publisher);
    cleanup(&d);
}

/// Peers are SIGKILLed when dropped; remove what they left so /dev/shm stays clean.
fn cleanup(domain: &str) {
    Domain::new(domain).unwrap().remove_leftover_files();
}

#[test]
fn a_service_cannot_open_a_port_the_channel_graph_does_not_give_it() {
    let d = unique_domain("graph");
    let domain = Domain::new(&d).unwrap();
    let ipc = russ_ipc::Ipc::open("controller", &domain).unwrap();
    assert!(
        ipc.subscriber::<russ_ipc::channels::Masks>(russ_ipc::Shape::image(128, 128))
            .is_ok()
    );
    let err = ipc
        .value_subscriber::<russ_ipc::channels::ProbeTruths>()
        .err()
        .expect("the controller does not read the simulator's probe truth");
    let text = err.to_string();
    assert!(
        text.contains("russ/probe-truth")
            && text.contains("controller service does not subscribe to it"),
        "{text}"
    );
    let err = ipc
        .publisher::<russ_ipc::channels::Frames>(russ_ipc::Shape::image(256, 256))
        .err()
        .expect("the controller does not publish frames");
    assert!(
        matches!(err, russ_ipc::ChannelOpenError::Undeclared { .. }),
        "{err}"
    );
    // A process that is not a built-in service (a tool, this test) is not held to the graph.
    let tool = russ_ipc::Ipc::open("graph-test-tool", &domain).unwrap();
    assert!(
        tool.value_subscriber::<russ_ipc::channels::ProbeTruths>()
            .is_ok()
    );
    drop((ipc, tool));
    cleanup(&d);
}
