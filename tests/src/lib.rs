//! Helpers shared by the multi-process integration tests in `tests/tests/`.
//!
//! The tests start real processes: the workspace's service binaries and the helper binaries in
//! `src/bin/` (a frame publisher/subscriber, and a service that crashes, hangs or ignores
//! SIGTERM on request). `cargo test --workspace` builds all of them next to the test binaries.
//! [`lossy_link`] is the kit's network fault injector for the FRI link.

pub mod lossy_link;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Path of a binary built by this workspace (same profile as the running test).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target profile dir");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not built: run the tests with `cargo test --workspace`",
        path.display()
    );
    path
}

/// Every test domain starts with this, so `scripts/test` can remove what killed test processes
/// leave in shared memory (files named `russ_test-...`).
pub const TEST_DOMAIN_PREFIX: &str = "test-";

/// A unique iceoryx2 domain for one test, so parallel tests never share services.
pub fn unique_domain(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let tag: String = tag.chars().take(10).collect();
    format!(
        "{TEST_DOMAIN_PREFIX}{tag}{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A child process whose stdout lines arrive on a channel; killed when dropped.
pub struct Peer {
    pub child: Child,
    lines: mpsc::Receiver<String>,
}

impl Peer {
    pub fn spawn(mut cmd: Command) -> Peer {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn peer");
        let (tx, lines) = mpsc::channel();
        let out = child.stdout.take().expect("stdout");
        let err = child.stderr.take().expect("stderr");
        let tx_err = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if tx_err.send(format!("stderr: {line}")).is_err() {
                    break;
                }
            }
        });
        Peer { child, lines }
    }

    /// Waits for a line for which `pred` holds; returns it, or panics with everything seen.
    pub fn expect_line(
        &self,
        timeout: Duration,
        what: &str,
        pred: impl Fn(&str) -> bool,
    ) -> String {
        let deadline = Instant::now() + timeout;
        let mut seen = Vec::new();
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(line) if pred(&line) => return line,
                Ok(line) => {
                    seen.push(line);
                    if seen.len() > 40 {
                        seen.remove(0);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => break,
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        panic!(
            "no line matching {what} within {timeout:?}; last lines:\n{}",
            seen.join("\n")
        );
    }

    /// Every line the peer printed that no `expect_line` took yet, without waiting.
    pub fn lines_so_far(&self) -> Vec<String> {
        self.lines.try_iter().collect()
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own unreaped child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, sig);
        }
    }

    /// Waits for the process to exit, up to `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Each service's entry of a `russ up` status file (`<run_dir>/<domain>/status.json`), by name;
/// empty while the file is missing or half written.
pub fn supervisor_status(
    path: &std::path::Path,
) -> std::collections::BTreeMap<String, serde_json::Value> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Default::default();
    };
    let Ok(json) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Default::default();
    };
    json["services"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|s| (s["name"].as_str().unwrap_or("").to_string(), s.clone()))
        .collect()
}

/// A free loopback UDP port (released again; the test binds it a moment later), from the same
/// allocator as `russ experiment` and `russ bench`: never one from the kernel's ephemeral range,
/// never one twice per test process (`russ_system::loopback`).
pub fn free_udp_port() -> u16 {
    russ_system::loopback::free_udp_port().expect("a free loopback UDP port")
}

/// True if a process with this pid exists (zombies included).
pub fn pid_alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
}

/// A config file for an FRI link on loopback: the controller at `client_port`, the robot at
/// `robot_port`, the controller on the normal scheduler (tests share two cores; robot-sim
/// keeps its default, SCHED_FIFO where permitted, as the real robot's controller), and the
/// robot's link grading relaxed so that a test client descheduled for a few ms does not drop
/// the session (a 200 ms stall still does); `controller` adds lines to `[robot.controller]` (a
/// `realtime` line among them replaces the normal scheduler) and `extra` follows as more TOML.
pub fn fri_link_config(
    client_port: u16,
    robot_port: u16,
    controller: &str,
    extra: &str,
) -> tempfile::NamedTempFile {
    use std::io::Write;
    let realtime = if controller.contains("realtime") {
        ""
    } else {
        "realtime = \"off\""
    };
    let mut config = tempfile::NamedTempFile::new().expect("temp config");
    write!(
        config,
        r#"
[robot.link]
controller_address = "127.0.0.1:{client_port}"
robot_address = "127.0.0.1:{robot_port}"

[robot.controller]
{realtime}
{controller}

[robot.session]
reply_deadline_ms = 20.0
bad_replies_for_fair = 16
bad_replies_for_poor = 32
{extra}
"#
    )
    .expect("write config");
    config
}

/// Reads `LinkHealth` of `side` until `pred` holds for one (both ends publish once a second);
/// panics after `timeout` with the last one seen.
pub fn wait_link_health(
    domain: &str,
    side: u8,
    timeout: Duration,
    pred: impl Fn(&russ_robot::link::LinkConditionCounts) -> bool,
) -> russ_robot::link::LinkConditionCounts {
    use russ_robot::link::LinkConditionCounts;
    let ipc = russ_ipc::Ipc::open(
        "link-health-test",
        &russ_ipc::Domain::new(domain).expect("domain"),
    )
    .expect("node");
    let health = ipc
        .value_subscriber::<russ_ipc::channels::LinkHealths>()
        .expect("link health subscriber");
    let deadline = Instant::now() + timeout;
    let mut last = None;
    while Instant::now() < deadline {
        while let Some(h) = health.receive().expect("receive link health") {
            if h.side != side {
                continue;
            }
            let counts = LinkConditionCounts::from_slots(h.counts);
            if pred(&counts) {
                return counts;
            }
            last = Some(counts);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!(
        "no link health of side {side} as expected within {timeout:?}; last: {}",
        last.map_or("none".into(), |c| c.summary())
    );
}

/// An FRI client in the manner of KUKA's `LBRClient` examples, written here from the protocol
/// (not from the project's controller): no reply in IDLE; in the monitoring states it echoes
/// `monitorData.commandedJointPosition`; in COMMANDING_WAIT the interpolator position; in
/// COMMANDING_ACTIVE the interpolator position plus the overlay's offset.
pub struct OverlayClient {
    socket: std::net::UdpSocket,
    robot: std::net::SocketAddr,
    sequence: u32,
    buffer: [u8; 2048],
}

impl OverlayClient {
    /// Binds the client's FRI address; sends to and takes datagrams from `robot` only.
    pub fn bind(port: u16, robot: std::net::SocketAddr) -> OverlayClient {
        let socket = std::net::UdpSocket::bind(("127.0.0.1", port)).expect("bind client");
        OverlayClient {
            socket,
            robot,
            sequence: 0,
            buffer: [0; 2048],
        }
    }

    /// The next monitoring message from the robot, or `None` after `timeout`.
    pub fn receive(&mut self, timeout: Duration) -> Option<russ_robot::fri::MonitoringMessage> {
        let deadline = Instant::now() + timeout;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            self.socket
                .set_read_timeout(Some(left.max(Duration::from_millis(1))))
                .expect("read timeout");
            match self.socket.recv_from(&mut self.buffer) {
                Ok((len, from)) if from == self.robot => {
                    return Some(
                        russ_robot::fri::MonitoringMessage::decode(&self.buffer[..len])
                            .expect("robot-sim sends valid monitoring messages"),
                    );
                }
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::ConnectionRefused
                    ) => {}
                Err(e) => panic!("client receive: {e}"),
            }
        }
        None
    }

    /// Answers `message` as KUKA's client does, adding `offset` while COMMANDING_ACTIVE;
    /// returns the joint positions sent (`None`: no reply).
    pub fn answer(
        &mut self,
        message: &russ_robot::fri::MonitoringMessage,
        offset: &[f64; 7],
    ) -> Option<[f64; 7]> {
        use russ_robot::fri::{
            COMMAND_MESSAGE_ID, CommandData, CommandMessage, FriBuffer, MessageHeader, SessionState,
        };
        let joints = match message.session_state()? {
            SessionState::Idle => return None,
            SessionState::CommandingWait => *message.ipo_joint_position_rad()?,
            SessionState::CommandingActive => {
                let ipo = message.ipo_joint_position_rad()?;
                std::array::from_fn(|i| ipo[i] + offset[i])
            }
            _ => *message.commanded_joint_position_rad()?,
        };
        let reply = CommandMessage {
            header: MessageHeader {
                message_identifier: COMMAND_MESSAGE_ID,
                sequence_counter: self.sequence,
                reflected_sequence_counter: message.header.sequence_counter,
            },
            command_data: Some(CommandData {
                joint_position_rad: Some(joints),
                ..CommandData::default()
            }),
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut out: FriBuffer = [0; russ_robot::fri::FRI_MAX_MESSAGE_BYTES];
        let len = reply.encode(&mut out).expect("encode");
        self.socket
            .send_to(&out[..len], self.robot)
            .expect("send reply");
        Some(joints)
    }
}

/// A reference FRI message from `shared/robot/tests/fixtures/fri/` (`v2/...` for set 2).
pub fn fri_vector(name: &str) -> Vec<u8> {
    let path = format!(
        "{}/../shared/robot/tests/fixtures/fri/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"))
}

/// `config/sim.toml` for one test, in `dir`: its own domain, run folder and FRI ports, the model
/// manifest by absolute path, and every `key = value` line whose key `set` names given that
/// value (`set` values are TOML; a key the file does not have is not added). Returns its path.
pub fn sim_config(dir: &std::path::Path, domain: &str, set: &[(&str, &str)]) -> PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("config/sim.toml")).expect("config/sim.toml");
    let (client, robot) = (free_udp_port(), free_udp_port());
    let manifest = root
        .join("models/manifest.toml")
        .canonicalize()
        .expect("models/manifest.toml");
    let fixed = [
        ("domain", format!("{domain:?}")),
        ("run_dir", format!("{:?}", dir.display().to_string())),
        ("controller_address", format!("\"127.0.0.1:{client}\"")),
        ("robot_address", format!("\"127.0.0.1:{robot}\"")),
        ("manifest", format!("{:?}", manifest.display().to_string())),
    ];
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        let value = set
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v.to_string())
            .or_else(|| {
                fixed
                    .iter()
                    .find(|(k, _)| *k == key)
                    .map(|(_, v)| v.clone())
            });
        match value {
            Some(value) if line.contains('=') => out.push_str(&format!("{key} = {value}\n")),
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
        if line.trim() == "[services.display]" {
            out.push_str(DISPLAY_OFF);
        }
    }
    let path = dir.join("config.toml");
    std::fs::write(&path, out).expect("write the test config");
    path
}

/// What [`sim_config`] writes into `[services.display]`: tests run headless, whatever session
/// they are started from, unless they start their own X server ([`display_on`]).
const DISPLAY_OFF: &str = "enabled = false\n";

/// Turns the operator display of a [`sim_config`] file back on.
pub fn display_on(config: &std::path::Path) {
    let text = std::fs::read_to_string(config).expect("the test config");
    let on = text.replacen(
        &format!("[services.display]\n{DISPLAY_OFF}"),
        "[services.display]\nenabled = true\n",
        1,
    );
    assert_ne!(on, text, "no [services.display] in {}", config.display());
    std::fs::write(config, on).expect("the test config");
}

/// An X server of the test's own (Xvfb, 1920 x 1080), for the operator display; stopped when
/// dropped. `display` is the value for `DISPLAY`.
pub struct XServer {
    child: Child,
    pub display: String,
}

impl XServer {
    pub fn start() -> XServer {
        let first = 200 + std::process::id() % 500;
        for number in first..first + 50 {
            if std::path::Path::new(&format!("/tmp/.X{number}-lock")).exists() {
                continue;
            }
            let mut child = Command::new("Xvfb")
                .arg(format!(":{number}"))
                .args(["-screen", "0", "1920x1080x24", "-nolisten", "tcp"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("Xvfb runs (scripts/test installs the xvfb package)");
            let socket = format!("/tmp/.X11-unix/X{number}");
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = child.try_wait() {
                    break;
                }
                if std::path::Path::new(&socket).exists() {
                    return XServer {
                        child,
                        display: format!(":{number}"),
                    };
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        panic!(
            "no X display number free for Xvfb in {first}..{}",
            first + 50
        );
    }

    /// Runs `xdotool ARGS` on this server (moving and resizing windows as a window manager
    /// or the operator would); returns its standard output.
    pub fn xdotool(&self, args: &[&str]) -> String {
        let out = Command::new("xdotool")
            .args(args)
            .env("DISPLAY", &self.display)
            .output()
            .expect("xdotool runs (scripts/test installs the xdotool package)");
        assert!(
            out.status.success(),
            "xdotool {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    }
}

impl Drop for XServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Every topic the recorder writes in a simulated system.
pub const RECORDED_TOPICS: [&str; 15] = [
    "/frame",
    "/probe",
    "/frame/info",
    "/gaze/heatmap",
    "/gaze/sample",
    "/attention",
    "/mask",
    "/mask/result",
    "/vessel-map",
    "/robot/state",
    "/link/health",
    "/latency",
    "/events",
    "/sim/truth",
    "/sim/operator",
];

/// An MCAP file's messages per topic, and whether each topic's log times never went back,
/// read with the `mcap` crate.
pub fn recorded_topics(path: &std::path::Path) -> std::collections::BTreeMap<String, (u64, bool)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut topics: std::collections::BTreeMap<String, (u64, bool, u64)> = Default::default();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let message = message.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let entry = topics
            .entry(message.channel.topic.clone())
            .or_insert((0, true, 0));
        entry.0 += 1;
        entry.1 &= message.log_time >= entry.2;
        entry.2 = message.log_time;
    }
    topics
        .into_iter()
        .map(|(topic, (n, monotonic, _))| (topic, (n, monotonic)))
        .collect()
}

/// [`sim_config`] with a sweep of `scan_length_m` and vision counted fresh up to 300 ms: for
/// tests of what `russ demo` does, not of real time (a debug build of the whole system on two
/// shared cores is slow).
pub fn short_scan_config(dir: &std::path::Path, domain: &str, scan_length_m: f64) -> PathBuf {
    let config = sim_config(dir, domain, &[]);
    let mut text = std::fs::read_to_string(&config).expect("the test config");
    text.push_str(&format!(
        "\n[robot.control]\nscan_length_m = {scan_length_m:?}\nvision_max_age_ms = 300.0\n"
    ));
    std::fs::write(&config, text).expect("the test config");
    config
}

/// Runs `russ demo --config CONFIG --out OUT --max-seconds 150` and `args`, and returns its
/// standard output once it has succeeded (else panics with its output and system log).
pub fn run_demo(config: &std::path::Path, out: &std::path::Path, args: &[&str]) -> String {
    let run = std::process::Command::new(bin("russ"))
        .arg("demo")
        .args(args)
        .arg("--config")
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(["--max-seconds", "150"])
        .env_remove("RUSS_DOMAIN")
        .output()
        .expect("russ demo runs");
    let stdout = String::from_utf8_lossy(&run.stdout).to_string();
    let log = std::fs::read_to_string(out.join("system.log")).unwrap_or_default();
    assert!(
        run.status.success(),
        "{stdout}\n{}\nsystem log:\n{log}",
        String::from_utf8_lossy(&run.stderr)
    );
    stdout
}
