//! `[recorder]`: where the recordings go.

use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;

/// `[recorder]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderSection {
    /// Folder of the recordings; empty: `<system.run_dir>/<domain>`. Each start writes
    /// `recording-<unix seconds>.mcap` there.
    pub dir: String,
    /// Address (`host:port`) on which the recorder also serves what it records, live, over the
    /// Foxglove WebSocket protocol (Foxglove: open connection, `ws://host:port`); empty
    /// (default): not served. Observers never slow the recording: a slow client loses the
    /// oldest messages of its own queue.
    pub live: String,
}

impl RecorderSection {
    /// The live address, if one is set (checked by [`Validate`]).
    pub fn live_address(&self) -> Option<std::net::SocketAddr> {
        self.live.parse().ok()
    }
}

impl Validate for RecorderSection {
    /// Any folder will do; whether it can be created is known when the recorder starts.
    fn validate(&self, at: &str, p: &mut Problems) {
        if !self.live.is_empty() && self.live.parse::<std::net::SocketAddr>().is_err() {
            p.push(
                key(at, "live"),
                format!("{:?}", self.live),
                "empty, or an IP address and port such as \"127.0.0.1:8765\"",
            );
        }
    }
}
