//! The scan's progress on disk (`<run_dir>/<domain>/scan.json`), so that a controller started
//! after a crash or a kill knows the scan it interrupted and `russ scan resume` can go on from
//! there. The telemetry thread writes it from the robot states the loop reports (on each phase
//! change, and every [`WRITE_PERIOD_NS`] while the probe advances); the 1 kHz loop never
//! touches the file.

use russ_core::messages::RobotState;
use russ_robot::control::ScanPhase;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How often the progress is written while the phase does not change.
pub const WRITE_PERIOD_NS: u64 = 100_000_000;

/// What the file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanRecord {
    /// The phase's name (`ScanPhase::name`).
    pub phase: String,
    /// Distance advanced along the vessel, m.
    pub scanned_m: f64,
}

impl ScanRecord {
    /// A scan that was under way: approach, contact or scan.
    pub fn interrupted(&self) -> bool {
        matches!(self.phase.as_str(), "approach" | "contact" | "scan")
    }
}

/// Why the record could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScanRecordError {
    #[error("{path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a scan record: {source}")]
    Parse {
        path: PathBuf,
        source: serde_json::Error,
    },
}

/// Writes the record of this controller's scan.
pub struct ScanRecorder {
    path: PathBuf,
    written: Option<(u8, f64)>,
    next_write_ns: u64,
}

impl ScanRecorder {
    pub fn new(run_dir: &Path, domain: &str) -> Self {
        ScanRecorder {
            path: run_dir.join(domain).join("scan.json"),
            written: None,
            next_write_ns: 0,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The record a previous controller left, if any.
    pub fn read(&self) -> Result<Option<ScanRecord>, ScanRecordError> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(ScanRecordError::Read {
                    path: self.path.clone(),
                    source,
                });
            }
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|source| ScanRecordError::Parse {
                path: self.path.clone(),
                source,
            })
    }

    /// Writes `state`'s scan phase and progress when the phase changed, or when it advanced
    /// and the last write is older than [`WRITE_PERIOD_NS`]. The file is replaced whole
    /// (written beside it, then renamed), so a reader never sees half of it.
    pub fn note(&mut self, state: &RobotState, now_ns: u64) -> std::io::Result<()> {
        let now = (state.scan_state, state.scanned_m);
        let due = match self.written {
            None => true,
            Some((phase, scanned)) => {
                phase != now.0 || (scanned != now.1 && now_ns >= self.next_write_ns)
            }
        };
        if !due {
            return Ok(());
        }
        let phase = ScanPhase::from_code(state.scan_state).map_or("unknown", ScanPhase::name);
        let record = ScanRecord {
            phase: phase.to_string(),
            scanned_m: state.scanned_m,
        };
        if let Some(dir) = self.path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let partial = self.path.with_extension("json.partial");
        std::fs::write(&partial, serde_json::to_vec(&record)?)?;
        std::fs::rename(&partial, &self.path)?;
        self.written = Some(now);
        self.next_write_ns = now_ns + WRITE_PERIOD_NS;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(phase: ScanPhase, scanned_m: f64) -> RobotState {
        RobotState {
            scan_state: phase.code(),
            scanned_m,
            ..RobotState::default()
        }
    }

    #[test]
    fn the_record_follows_the_scan_and_reads_back_as_interrupted() {
        let dir = tempfile::tempdir().unwrap();
        let mut recorder = ScanRecorder::new(dir.path(), "d");
        assert_eq!(recorder.read().unwrap(), None);
        recorder.note(&state(ScanPhase::Scan, 0.010), 0).unwrap();
        // Within the write period nothing is written; a phase change always is.
        recorder.note(&state(ScanPhase::Scan, 0.011), 1).unwrap();
        let record = recorder.read().unwrap().unwrap();
        assert_eq!(record.scanned_m, 0.010);
        assert!(record.interrupted());
        recorder
            .note(&state(ScanPhase::Scan, 0.020), WRITE_PERIOD_NS)
            .unwrap();
        assert_eq!(recorder.read().unwrap().unwrap().scanned_m, 0.020);
        recorder
            .note(&state(ScanPhase::Done, 0.129), WRITE_PERIOD_NS + 1)
            .unwrap();
        let done = recorder.read().unwrap().unwrap();
        assert_eq!(done.phase, "done");
        assert!(!done.interrupted());
    }

    #[test]
    fn a_damaged_record_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let recorder = ScanRecorder::new(dir.path(), "d");
        std::fs::create_dir_all(recorder.path().parent().unwrap()).unwrap();
        std::fs::write(recorder.path(), "{\"phase\": ").unwrap();
        let err = recorder.read().unwrap_err().to_string();
        assert!(
            err.contains("scan.json") && err.contains("not a scan record"),
            "{err}"
        );
    }
}
