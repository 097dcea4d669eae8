//! A recording read back: the recorder's typed records by topic, the events, and the config
//! the recorded system ran with (`docs/ARCHITECTURE.md`, recording).

use foxglove::Decode;
use foxglove::messages::Log;
use russ_recorder::{
    CONFIG_METADATA, FrameRecord, LatencyRecord, LinkHealthRecord, MaskRecord, OperatorRecord,
    RobotStateRecord, SimTruthRecord,
};
use russ_system::SystemConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not a readable MCAP file: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{path}: message {index} on {topic} does not decode: {reason}")]
    Message {
        path: PathBuf,
        topic: String,
        index: u64,
        reason: String,
    },
    #[error("{path} has no {CONFIG_METADATA} metadata: not written by russ-recorder")]
    NoConfig { path: PathBuf },
    #[error("{path}: the recorded config does not load: {source}")]
    Config {
        path: PathBuf,
        source: russ_config::ConfigError,
    },
}

/// Messages and log-time order of one topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicStats {
    pub messages: u64,
    /// Whether every message's log time was at or after the one before it.
    pub monotonic: bool,
    last_log_time: u64,
}

/// What the report needs of a recording. Images are counted, not kept.
pub struct Recording {
    pub path: PathBuf,
    pub config: SystemConfig,
    pub config_toml: String,
    pub topics: BTreeMap<String, TopicStats>,
    /// By frame sequence number (a restarted grabber's frames replace older ones of the same
    /// number).
    pub frames: BTreeMap<u64, FrameRecord>,
    pub masks: Vec<MaskRecord>,
    pub states: Vec<RobotStateRecord>,
    pub truth: BTreeMap<u64, SimTruthRecord>,
    pub operator: BTreeMap<u64, OperatorRecord>,
    pub latency: Vec<LatencyRecord>,
    pub link_health: Vec<LinkHealthRecord>,
    pub events: Vec<Log>,
}

impl Recording {
    pub fn read(path: &Path) -> Result<Recording, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mcap_error = |source| ReadError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let config_toml =
            read_config(&bytes)
                .map_err(mcap_error)?
                .ok_or_else(|| ReadError::NoConfig {
                    path: path.to_path_buf(),
                })?;
        let config =
            SystemConfig::parse(&config_toml, &path.join(CONFIG_METADATA)).map_err(|source| {
                ReadError::Config {
                    path: path.to_path_buf(),
                    source,
                }
            })?;
        let mut recording = Recording {
            path: path.to_path_buf(),
            config,
            config_toml,
            topics: BTreeMap::new(),
            frames: BTreeMap::new(),
            masks: Vec::new(),
            states: Vec::new(),
            truth: BTreeMap::new(),
            operator: BTreeMap::new(),
            latency: Vec::new(),
            link_health: Vec::new(),
            events: Vec::new(),
        };
        for message in mcap::MessageStream::new(&bytes).map_err(mcap_error)? {
            let message = message.map_err(mcap_error)?;
            let topic = message.channel.topic.as_str();
            let stats = recording
                .topics
                .entry(topic.to_string())
                .or_insert(TopicStats {
                    monotonic: true,
                    ..TopicStats::default()
                });
            stats.monotonic &= message.log_time >= stats.last_log_time;
            stats.last_log_time = message.log_time;
            stats.messages += 1;
            let index = stats.messages - 1;
            let bad = |reason: String| ReadError::Message {
                path: path.to_path_buf(),
                topic: topic.to_string(),
                index,
                reason,
            };
            let data = &message.data[..];
            let json = |reason: serde_json::Error| bad(reason.to_string());
            match topic {
                "/frame/info" => {
                    let f: FrameRecord = decode(data).map_err(json)?;
                    recording.frames.insert(f.seq, f);
                }
                "/sim/truth" => {
                    let t: SimTruthRecord = decode(data).map_err(json)?;
                    recording.truth.insert(t.seq, t);
                }
                "/sim/operator" => {
                    let o: OperatorRecord = decode(data).map_err(json)?;
                    recording.operator.insert(o.seq, o);
                }
                "/mask/result" => recording.masks.push(decode(data).map_err(json)?),
                "/robot/state" => recording.states.push(decode(data).map_err(json)?),
                "/latency" => recording.latency.push(decode(data).map_err(json)?),
                "/link/health" => recording.link_health.push(decode(data).map_err(json)?),
                "/events" => recording
                    .events
                    .push(Log::decode(data).map_err(|e| bad(e.to_string()))?),
                _ => {}
            }
        }
        Ok(recording)
    }
}

/// One of the recorder's own records (JSON).
fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, serde_json::Error> {
    serde_json::from_slice(data)
}

/// The config text of the recording's [`CONFIG_METADATA`] record, if it has one.
fn read_config(bytes: &[u8]) -> Result<Option<String>, mcap::McapError> {
    let Some(summary) = mcap::Summary::read(bytes)? else {
        return Ok(None);
    };
    for index in &summary.metadata_indexes {
        if index.name == CONFIG_METADATA {
            let mut metadata = mcap::read::metadata(bytes, index)?;
            return Ok(metadata.metadata.remove("toml"));
        }
    }
    Ok(None)
}
