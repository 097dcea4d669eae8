//! The supervisor's status file, which `russ status` reads.
//!
//! A file (rather than a channel) so that the last known state stays readable after the
//! supervisor itself died, and so that `russ status` needs no shared memory.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ServiceStatus {
    pub name: String,
    pub pid: Option<u32>,
    /// starting, running, backoff, stopping, exited, failed, gave-up
    pub state: String,
    pub restarts: u32,
    /// Age of the last heartbeat, ms (none before the first).
    pub heartbeat_age_ms: Option<u64>,
    /// How the last run ended, e.g. `exit status 3`, `killed: no heartbeat for 2000 ms`.
    pub last_exit: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SystemStatus {
    pub supervisor_pid: u32,
    pub domain: String,
    pub config: String,
    /// True while the supervisor runs; false in the file it leaves when it stops.
    pub running: bool,
    pub services: Vec<ServiceStatus>,
}

impl SystemStatus {
    /// The services not yet up: those not running, and those running that have not beaten
    /// once (a service beats only after it has opened its channels and loaded its models).
    pub fn not_up(&self) -> Vec<&str> {
        self.services
            .iter()
            .filter(|s| s.state != "running" || s.heartbeat_age_ms.is_none())
            .map(|s| s.name.as_str())
            .collect()
    }
}

/// `<run_dir>/<domain>/status.json`
pub fn status_path(run_dir: &str, domain: &str) -> PathBuf {
    Path::new(run_dir).join(domain).join("status.json")
}

/// Writes atomically (temp file + rename), so a reader never sees half a file.
pub fn write_status(path: &Path, status: &SystemStatus) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension("json.tmp");
    std::fs::write(
        &tmp,
        serde_json::to_vec_pretty(status).map_err(std::io::Error::other)?,
    )?;
    std::fs::rename(tmp, path)
}

pub fn read_status(path: &Path) -> std::io::Result<SystemStatus> {
    let bytes = std::fs::read(path)?;
    serde_json::from_slice(&bytes)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

/// The table `russ status` prints.
pub fn format_status(s: &SystemStatus, supervisor_alive: bool) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let sup = match (s.running, supervisor_alive) {
        (true, true) => "running",
        (true, false) => "dead (status is stale)",
        (false, _) => "stopped",
    };
    let _ = writeln!(
        out,
        "supervisor pid {} {sup}; domain {}; config {}",
        s.supervisor_pid, s.domain, s.config
    );
    let _ = writeln!(
        out,
        "{:<14} {:>8} {:<9} {:>8} {:>13}  last exit",
        "service", "pid", "state", "restarts", "heartbeat ms"
    );
    for svc in &s.services {
        let _ = writeln!(
            out,
            "{:<14} {:>8} {:<9} {:>8} {:>13}  {}",
            svc.name,
            svc.pid.map(|p| p.to_string()).unwrap_or_else(|| "-".into()),
            svc.state,
            svc.restarts,
            svc.heartbeat_age_ms
                .map(|a| a.to_string())
                .unwrap_or_else(|| "-".into()),
            svc.last_exit.as_deref().unwrap_or("-")
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn service(name: &str, state: &str, heartbeat_age_ms: Option<u64>) -> ServiceStatus {
        ServiceStatus {
            name: name.into(),
            pid: Some(1),
            state: state.into(),
            restarts: 0,
            heartbeat_age_ms,
            last_exit: None,
        }
    }

    #[test]
    fn a_service_is_up_only_once_it_runs_and_has_beaten() {
        let status = SystemStatus {
            supervisor_pid: 1,
            domain: "d".into(),
            config: "c".into(),
            running: true,
            services: vec![
                service("segmenter", "running", Some(20)),
                service("vessel-map", "running", None),
                service("gaze", "backoff", Some(3000)),
            ],
        };
        assert_eq!(status.not_up(), ["vessel-map", "gaze"]);
        let up = SystemStatus {
            services: vec![service("segmenter", "running", Some(0))],
            ..status
        };
        assert!(up.not_up().is_empty());
    }
}
