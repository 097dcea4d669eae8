//! The sections every process shares: the system, the supervisor and its services, sizes.

use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;

/// System-wide settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SystemSection {
    /// iceoryx2 domain: isolates this system's shared memory from other systems on the host.
    pub domain: String,
    /// Frame-to-command latency budget, ms (`docs/ARCHITECTURE.md`, timing).
    pub budget_ms: f64,
    /// Directory for the supervisor's status file (per domain).
    pub run_dir: String,
}

impl Default for SystemSection {
    fn default() -> Self {
        SystemSection {
            domain: "default".into(),
            budget_ms: 36.0,
            run_dir: "/tmp/gaze-russ".into(),
        }
    }
}

impl Validate for SystemSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        let ok = !self.domain.is_empty()
            && self.domain.len() <= 32
            && self
                .domain
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !ok {
            p.push(
                key(at, "domain"),
                format!("{:?}", self.domain),
                "1-32 characters of A-Z, a-z, 0-9, '_', '-'",
            );
        }
        p.range(key(at, "budget_ms"), self.budget_ms, 1.0, 1000.0);
        if self.run_dir.is_empty() {
            p.push(key(at, "run_dir"), "\"\"", "a directory path");
        }
    }
}

/// How `russ up` watches its children.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorSection {
    /// A service whose last heartbeat is older than this is killed and restarted, ms.
    pub heartbeat_timeout_ms: u64,
    /// Time a service has after start before its first heartbeat is due, ms.
    pub startup_grace_ms: u64,
    /// Time between SIGTERM and SIGKILL when stopping a service, ms.
    pub stop_grace_ms: u64,
    /// First restart delay; doubles with each restart inside the window, ms.
    pub backoff_initial_ms: u64,
    /// Longest restart delay, ms.
    pub backoff_max_ms: u64,
}

impl Default for SupervisorSection {
    fn default() -> Self {
        SupervisorSection {
            heartbeat_timeout_ms: 2000,
            startup_grace_ms: 10_000,
            stop_grace_ms: 3000,
            backoff_initial_ms: 250,
            backoff_max_ms: 8000,
        }
    }
}

impl Validate for SupervisorSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(
            key(at, "heartbeat_timeout_ms"),
            self.heartbeat_timeout_ms,
            100,
            600_000,
        );
        p.range(
            key(at, "startup_grace_ms"),
            self.startup_grace_ms,
            100,
            600_000,
        );
        p.range(key(at, "stop_grace_ms"), self.stop_grace_ms, 10, 60_000);
        p.range(
            key(at, "backoff_initial_ms"),
            self.backoff_initial_ms,
            1,
            60_000,
        );
        p.range(
            key(at, "backoff_max_ms"),
            self.backoff_max_ms,
            self.backoff_initial_ms,
            600_000,
        );
    }
}

/// When a stopped service is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    OnFailure,
    Always,
}

/// One supervised process.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceSpec {
    pub enabled: bool,
    pub restart: RestartPolicy,
    /// Restarts allowed inside `restart_window_s` before the supervisor gives up.
    pub max_restarts: u32,
    pub restart_window_s: u64,
    /// CPU core to pin the service's main (or real-time) thread to.
    pub cpu: Option<usize>,
    /// Nice value of the process's ordinary threads (-20..19; below 0 needs CAP_SYS_NICE, and
    /// the service warns and keeps 0 without it). Part of the CPU plan: the stages on the
    /// frame-to-command path run ahead of those beside it.
    pub nice: Option<i32>,
    /// This service's own `supervisor.heartbeat_timeout_ms`, ms. For a service that runs on
    /// what the others leave (a high nice value): under load it is starved for seconds, which
    /// is not hung, and killing it for that would only throw away its work.
    pub heartbeat_timeout_ms: Option<u64>,
    /// This service's own `supervisor.startup_grace_ms`, ms: starved the same way, such a
    /// service also starts late (its model load runs on what the others leave).
    pub startup_grace_ms: Option<u64>,
    /// Program and arguments; empty means the binary `russ-<name>` beside `russ`.
    pub command: Vec<String>,
    /// For a service with a `command`: the channels it publishes (iceoryx2 names such as
    /// `russ/frame`), checked against the channel graph by `russ check`.
    pub publishes: Vec<String>,
    /// For a service with a `command`: the channels it needs a publisher for.
    pub subscribes: Vec<String>,
}

impl Default for ServiceSpec {
    fn default() -> Self {
        ServiceSpec {
            enabled: true,
            restart: RestartPolicy::OnFailure,
            max_restarts: 5,
            restart_window_s: 60,
            cpu: None,
            nice: None,
            heartbeat_timeout_ms: None,
            startup_grace_ms: None,
            command: Vec::new(),
            publishes: Vec::new(),
            subscribes: Vec::new(),
        }
    }
}

impl Validate for ServiceSpec {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "max_restarts"), self.max_restarts, 0, 1000);
        p.range(
            key(at, "restart_window_s"),
            self.restart_window_s,
            1,
            86_400,
        );
        if self.command.is_empty() {
            for (name, channels) in [
                ("publishes", &self.publishes),
                ("subscribes", &self.subscribes),
            ] {
                if !channels.is_empty() {
                    p.push(
                        key(at, name),
                        format!("{channels:?}"),
                        "nothing for a built-in service (the channel graph declares its channels); \
                         only a service with a `command` declares its own",
                    );
                }
            }
        }
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        if let Some(cpu) = self.cpu {
            // A lab PC has more cores than a CI runner: accept any plausible core index and let
            // the service warn if the core does not exist where it runs.
            if cpu >= 1024 {
                p.push(
                    key(at, "cpu"),
                    cpu,
                    format!("a core index (this machine has {cores})"),
                );
            }
        }
        if let Some(nice) = self.nice {
            p.range(key(at, "nice"), nice, -20, 19);
        }
        if let Some(timeout) = self.heartbeat_timeout_ms {
            p.range(key(at, "heartbeat_timeout_ms"), timeout, 100, 600_000);
        }
        if let Some(grace) = self.startup_grace_ms {
            p.range(key(at, "startup_grace_ms"), grace, 100, 600_000);
        }
    }
}

/// Image and tensor sizes shared by every service (a mismatch between two processes is refused
/// when they open a channel).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sizes {
    /// B-mode frame size, pixels.
    pub frame_width: u32,
    pub frame_height: u32,
    /// Segmenter input (and attention map) size, pixels (square).
    pub segmenter_size: u32,
    /// Estimator history frame size, pixels (square).
    pub history_size: u32,
    /// Frames in the history window (the paper's T).
    pub history_frames: u32,
}

impl Default for Sizes {
    fn default() -> Self {
        Sizes {
            frame_width: 256,
            frame_height: 256,
            segmenter_size: 128,
            history_size: 64,
            history_frames: 64,
        }
    }
}

impl Validate for Sizes {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "frame_width"), self.frame_width, 32, 512);
        p.range(key(at, "frame_height"), self.frame_height, 32, 1024);
        for (name, v) in [
            ("segmenter_size", self.segmenter_size),
            ("history_size", self.history_size),
        ] {
            if !(16..=512).contains(&v) || v % 16 != 0 {
                p.push(
                    key(at, name),
                    v,
                    "a multiple of 16 in [16, 512] (the networks pool by 16)",
                );
            }
        }
        p.range(key(at, "history_frames"), self.history_frames, 8, 256);
    }
}

/// Whether a real-time loop asks for SCHED_FIFO and locked memory, and what it does without.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RealtimeMode {
    /// Refuse to run without both (a lab PC set up for it).
    Require,
    /// Ask; without them warn once and run on the normal scheduler.
    Prefer,
    /// Do not ask (tests on a shared machine).
    Off,
}
