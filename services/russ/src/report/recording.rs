//! A recording read back: the recorder's typed records by topic, the events, and the config
//! the recorded system ran with (`docs/ARCHITECTURE.md`, recording).

use foxglove::Decode;
use foxglove::messages::Log;
use russ_recorder::playback::{PlaybackError, decode, read_messages};
use russ_recorder::{
    FrameRecord, LatencyRecord, LinkHealthRecord, MaskRecord, OperatorRecord, RobotStateRecord,
    SimTruthRecord,
};
use russ_system::SystemConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error(transparent)]
    Read(#[from] PlaybackError),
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
    /// A recording of `path` with nothing in it yet.
    pub fn empty(path: &Path) -> Recording {
        Recording {
            path: path.to_path_buf(),
            config: SystemConfig::default(),
            config_toml: String::new(),
            topics: BTreeMap::new(),
            frames: BTreeMap::new(),
            masks: Vec::new(),
            states: Vec::new(),
            truth: BTreeMap::new(),
            operator: BTreeMap::new(),
            latency: Vec::new(),
            link_health: Vec::new(),
            events: Vec::new(),
        }
    }

    pub fn read(path: &Path) -> Result<Recording, ReadError> {
        let mut recording = Recording::empty(path);
        recording.config_toml = read_messages(path, |m| {
            let stats = recording
                .topics
                .entry(m.topic.to_string())
                .or_insert(TopicStats {
                    monotonic: true,
                    ..TopicStats::default()
                });
            stats.monotonic &= m.log_time >= stats.last_log_time;
            stats.last_log_time = m.log_time;
            stats.messages += 1;
            let data = m.data;
            match m.topic {
                "/frame/info" => {
                    let f: FrameRecord = decode(data)?;
                    recording.frames.insert(f.seq, f);
                }
                "/sim/truth" => {
                    let t: SimTruthRecord = decode(data)?;
                    recording.truth.insert(t.seq, t);
                }
                "/sim/operator" => {
                    let o: OperatorRecord = decode(data)?;
                    recording.operator.insert(o.seq, o);
                }
                "/mask/result" => recording.masks.push(decode(data)?),
                "/robot/state" => recording.states.push(decode(data)?),
                "/latency" => recording.latency.push(decode(data)?),
                "/link/health" => recording.link_health.push(decode(data)?),
                "/events" => recording
                    .events
                    .push(Log::decode(data).map_err(|e| e.to_string())?),
                _ => {}
            }
            Ok(())
        })?;
        recording.config = SystemConfig::parse(
            &recording.config_toml,
            &path.join(russ_recorder::CONFIG_METADATA),
        )
        .map_err(|source| ReadError::Config {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(recording)
    }
}
