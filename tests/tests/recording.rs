//! The recorder in the whole simulated system (`config/sim.toml` under `russ up`, its own
//! domain and run folder, the scan autostarted), and `russ record --live` beside it: both files
//! read back with the `mcap` crate, every topic present with increasing log times, nothing
//! lost; and a WebSocket client speaking the Foxglove protocol to `russ record`'s live server
//! is told of the recorded topics and receives their messages.

use russ_tests::{Peer, RECORDED_TOPICS, bin, recorded_topics, sim_config, unique_domain};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// `config/sim.toml` with this run's domain, run folder and ports, and the scan autostarted.
fn config(dir: &Path, domain: &str) -> PathBuf {
    sim_config(dir, domain, &[("autostart_scan", "true")])
}

/// Every recorded topic is in the file, with log times that never go back. How many messages
/// a second the system made is left to the benchmarks: on two shared cores a debug build of
/// the whole system makes fewer frames than 30 a second at times, and the recorders' own
/// `lost=` counters say whether they lost any of those.
fn check(path: &Path) {
    let topics = recorded_topics(path);
    for topic in RECORDED_TOPICS {
        let (n, monotonic) = topics
            .get(topic)
            .copied()
            .unwrap_or_else(|| panic!("{}: no {topic} in {topics:?}", path.display()));
        assert!(n > 0, "{topic}");
        assert!(monotonic, "{topic}: log times went back");
    }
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
    // The scan under way, `russ record` beside the service for 6 s, served live.
    std::thread::sleep(Duration::from_secs(6));
    let own = dir.path().join("own.mcap");
    let live = free_tcp_address();
    let record = Command::new(bin("russ"))
        .args(["record", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&own)
        .args(["--seconds", "6", "--live", &live])
        .env_remove("RUSS_DOMAIN")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (topics, messages) = watch_live(&live, Duration::from_secs(4));
    let record = record.wait_with_output().unwrap();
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
    check(&own);
    for topic in ["/frame", "/mask", "/robot/state", "/gaze/heatmap"] {
        assert!(
            topics.iter().any(|t| t == topic),
            "{topic} not advertised live: {topics:?}"
        );
    }
    assert!(messages > 100, "{messages} live messages in 4 s");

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
    check(&recordings[0]);
    assert_eq!(counters_lost(&line), 0, "the recorder lost samples: {line}");
}

/// A loopback TCP address that is free now.
fn free_tcp_address() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.local_addr().unwrap().to_string()
}

/// Connects to a Foxglove WebSocket server at `addr` (retrying while it starts), subscribes to
/// every channel it advertises, and for `listen` counts the binary message-data frames; returns
/// the advertised topics and that count.
fn watch_live(addr: &str, listen: Duration) -> (Vec<String>, u64) {
    use tungstenite::Message;
    use tungstenite::client::IntoClientRequest;
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let (mut socket, _) = loop {
        let mut request = format!("ws://{addr}").into_client_request().unwrap();
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        match std::net::TcpStream::connect(addr) {
            Ok(stream) => match tungstenite::client(request, stream) {
                Ok(connected) => break connected,
                Err(e) => panic!("WebSocket handshake with {addr}: {e}"),
            },
            Err(_) if std::time::Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(100))
            }
            Err(e) => panic!("no live server on {addr}: {e}"),
        }
    };
    socket
        .get_ref()
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let (mut topics, mut messages, mut next_id) = (Vec::new(), 0, 1);
    let end = std::time::Instant::now() + listen;
    while std::time::Instant::now() < end {
        match socket.read() {
            Ok(Message::Text(text)) => {
                let json: serde_json::Value = serde_json::from_str(&text).unwrap();
                if json["op"] != "advertise" {
                    continue;
                }
                let channels = json["channels"].as_array().cloned().unwrap_or_default();
                let mut subscriptions = Vec::new();
                for channel in channels {
                    topics.push(channel["topic"].as_str().unwrap_or("").to_string());
                    subscriptions
                        .push(serde_json::json!({"id": next_id, "channelId": channel["id"]}));
                    next_id += 1;
                }
                let subscribe =
                    serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                socket.send(Message::text(subscribe.to_string())).unwrap();
            }
            // Opcode 1: message data.
            Ok(Message::Binary(data)) if data.first() == Some(&1) => messages += 1,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => panic!("live connection to {addr}: {e}"),
        }
    }
    (topics, messages)
}
