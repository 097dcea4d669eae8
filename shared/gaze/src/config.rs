//! `[gaze]`: eye-tracker input and raw gaze heatmaps.
//!
//! The heatmap size is not here: it is `sizes.history_size`, which every process that opens
//! the heatmap channel shares.

use crate::{GazeIngestParams, OperatorParams};
use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;
use std::net::SocketAddr;

/// Where the gaze service gets its samples from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GazeSource {
    /// The simulated sonographer, looking at the simulator's vessels (`channels::SimTruth`).
    #[default]
    Sim,
    /// Gaze datagrams v1 (`shared/gaze/DATAGRAM.md`) from a tracker bridge over UDP.
    Udp,
    /// A recorded gaze replay file (CSV v1), played against the live frame clock.
    Replay,
    /// The gaze samples of a russ recording, each with the frame it was recorded with
    /// (`russ replay`).
    Recording,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GazeSection {
    /// `sim`, `udp`, `replay` or `recording`. Default `sim`.
    pub source: GazeSource,
    /// Address the UDP socket binds (source `udp`). Default `127.0.0.1:45454`: loopback only,
    /// so only a bridge on this host can inject gaze; bind a lab-network address on purpose.
    pub udp_bind: String,
    /// Replay file (source `replay`), relative to the working directory. Default empty.
    pub replay_file: String,
    /// MCAP file of russ-recorder (source `recording`). Default empty.
    pub recording_file: String,
    /// Longest frame interval whose gaze goes into one heatmap, ms: after a pause in the frames
    /// (grabber restart) a heatmap holds only this much of the gaze before its frame.
    /// Default 100 (three frames at 30 fps).
    pub max_interval_ms: f64,
    /// Side of the all-ones kernel at a 256 x 256 heatmap, px; scaled to `sizes.history_size`.
    /// Default 30 (the paper).
    pub reference_kernel_px: usize,
    /// Longest time without a usable sample that is not gaze silence, ms: longer than a blink
    /// (100-400 ms) or a tracker's brief loss of the eyes. Default 1000.
    pub silence_ms: f64,
    /// Checks, clock alignment and screen mapping of tracker samples.
    pub ingest: GazeIngestParams,
    /// The simulated sonographer (source `sim`).
    pub operator: OperatorParams,
}

impl Default for GazeSection {
    fn default() -> Self {
        GazeSection {
            source: GazeSource::Sim,
            udp_bind: "127.0.0.1:45454".into(),
            replay_file: String::new(),
            recording_file: String::new(),
            max_interval_ms: 100.0,
            reference_kernel_px: russ_vision::heatmap::PAPER_KERNEL_PX,
            silence_ms: 1000.0,
            ingest: GazeIngestParams::default(),
            operator: OperatorParams::default(),
        }
    }
}

impl Validate for GazeSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        if self.udp_bind.parse::<SocketAddr>().is_err() {
            p.push(
                key(at, "udp_bind"),
                format!("{:?}", self.udp_bind),
                "an IP address and port, such as \"127.0.0.1:45454\"",
            );
        }
        if self.source == GazeSource::Replay && self.replay_file.is_empty() {
            p.push(
                key(at, "replay_file"),
                "\"\"",
                "a gaze replay file when source = \"replay\"",
            );
        }
        if self.source == GazeSource::Recording && self.recording_file.is_empty() {
            p.push(
                key(at, "recording_file"),
                "\"\"",
                "an MCAP recording when source = \"recording\"",
            );
        }
        p.range(
            key(at, "max_interval_ms"),
            self.max_interval_ms,
            1.0,
            10_000.0,
        );
        p.range(
            key(at, "reference_kernel_px"),
            self.reference_kernel_px,
            1,
            russ_vision::heatmap::REFERENCE_SIDE_PX,
        );
        p.range(key(at, "silence_ms"), self.silence_ms, 50.0, 60_000.0);
        self.ingest.validate(&key(at, "ingest"), p);
        self.operator.validate(&key(at, "operator"), p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problems_of(section: &impl Validate) -> String {
        let mut p = Problems::default();
        section.validate("gaze", &mut p);
        p.0.iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("; ")
    }

    #[test]
    fn defaults_are_valid_and_loopback() {
        assert_eq!(problems_of(&GazeSection::default()), "");
        let addr: SocketAddr = GazeSection::default().udp_bind.parse().unwrap();
        assert!(addr.ip().is_loopback());
    }

    #[test]
    fn bad_values_name_their_key() {
        let gaze = GazeSection {
            source: GazeSource::Replay,
            udp_bind: "localhost".into(),
            max_interval_ms: 0.0,
            ..GazeSection::default()
        };
        let text = problems_of(&gaze);
        for k in ["gaze.udp_bind", "gaze.replay_file", "gaze.max_interval_ms"] {
            assert!(text.contains(k), "{k} missing in {text}");
        }
    }

    #[test]
    fn source_parses_from_toml() {
        let gaze: GazeSection =
            toml::from_str("source = \"udp\"\nudp_bind = \"127.0.0.1:5000\"").unwrap();
        assert_eq!(gaze.source, GazeSource::Udp);
        assert!(toml::from_str::<GazeSection>("source = \"tobii\"").is_err());
    }
}
