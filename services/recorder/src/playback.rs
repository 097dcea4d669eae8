//! A recording read back for replay: the frames with their records, the gaze samples, the
//! operator's truth and the masks, in log-time order (`docs/ARCHITECTURE.md`, replay).
//!
//! An image topic and its record topic (`/frame` and `/frame/info`, `/mask` and `/mask/result`)
//! are written one after the other for each sample with the same log time, so each record is
//! paired with the image just before it; a record without one (an image the writer dropped) is
//! skipped and counted.

use crate::{CONFIG_METADATA, FrameRecord, GazeSampleRecord, MaskRecord, OperatorRecord};
use foxglove::Decode;
use foxglove::messages::RawImage;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum PlaybackError {
    #[error("cannot read recording {path}: {source}")]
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
    #[error("{path} has no frames (/frame with /frame/info)")]
    NoFrames { path: PathBuf },
}

/// One message of a recording, as [`read_messages`] hands it out.
pub struct Message<'a> {
    pub topic: &'a str,
    pub log_time: u64,
    /// Its place among its topic's messages, from 0.
    pub index: u64,
    pub data: &'a [u8],
}

/// Reads `path`: hands every message to `each` in file order (a message `each` refuses, with
/// the reason, fails the read naming the message) and returns the recorded config's text.
pub fn read_messages(
    path: &Path,
    mut each: impl FnMut(Message<'_>) -> Result<(), String>,
) -> Result<String, PlaybackError> {
    let bytes = std::fs::read(path).map_err(|source| PlaybackError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mcap_error = |source| PlaybackError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    let config = recorded_config(&bytes)
        .map_err(mcap_error)?
        .ok_or_else(|| PlaybackError::NoConfig {
            path: path.to_path_buf(),
        })?;
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).map_err(mcap_error)? {
        let message = message.map_err(mcap_error)?;
        let topic = message.channel.topic.as_str();
        let count = counts.entry(topic.to_string()).or_default();
        let index = *count;
        *count += 1;
        each(Message {
            topic,
            log_time: message.log_time,
            index,
            data: &message.data,
        })
        .map_err(|reason| PlaybackError::Message {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            index,
            reason,
        })?;
    }
    Ok(config)
}

/// The config text of the recording's [`CONFIG_METADATA`] record, if it has one.
fn recorded_config(bytes: &[u8]) -> Result<Option<String>, mcap::McapError> {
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

/// One of the recorder's own records (JSON), or why it is not one.
pub fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| e.to_string())
}

/// One recorded frame: its record and its pixels (`width x height` grey levels).
#[derive(Debug, Clone)]
pub struct RecordedFrame {
    pub info: FrameRecord,
    pub pixels: Vec<u8>,
}

/// One recorded mask: its record and its pixels, 0 or 1 as the segmenter made them.
#[derive(Debug, Clone)]
pub struct RecordedMask {
    pub result: MaskRecord,
    pub pixels: Vec<u8>,
}

/// What a replay feeds back and compares with, by topic.
#[derive(Debug, Clone, Default)]
pub struct Playback {
    /// In recorded order (a restarted grabber's sequence starts again).
    pub frames: Vec<RecordedFrame>,
    /// In recorded order: the gaze service's samples, in time order.
    pub gaze_samples: Vec<GazeSampleRecord>,
    pub operator: BTreeMap<u64, OperatorRecord>,
    pub masks: Vec<RecordedMask>,
    /// Records whose image was not in the recording.
    pub unpaired: u64,
}

impl Playback {
    /// Reads `path`, and the config it was recorded with. Fails if it has no frame.
    pub fn read(path: &Path) -> Result<(Playback, String), PlaybackError> {
        let mut playback = Playback::default();
        // The newest image of each image topic, with its log time, waiting for its record.
        let mut frame_image: Option<(u64, Vec<u8>)> = None;
        let mut mask_image: Option<(u64, Vec<u8>)> = None;
        let config = read_messages(path, |m| {
            let image = || {
                RawImage::decode(m.data)
                    .map(|i| (m.log_time, i.data.to_vec()))
                    .map_err(|e| e.to_string())
            };
            match m.topic {
                "/frame" => frame_image = Some(image()?),
                "/mask" => mask_image = Some(image()?),
                "/frame/info" => {
                    let info: FrameRecord = decode(m.data)?;
                    match frame_image.take() {
                        Some((t, pixels)) if t == m.log_time => {
                            playback.frames.push(RecordedFrame { info, pixels })
                        }
                        _ => playback.unpaired += 1,
                    }
                }
                "/mask/result" => {
                    let result: MaskRecord = decode(m.data)?;
                    match mask_image.take() {
                        Some((t, pixels)) if t == m.log_time => {
                            // Recorded as 0/255 for viewing; the segmenter's values are 0/1.
                            let pixels = pixels.iter().map(|&v| u8::from(v != 0)).collect();
                            playback.masks.push(RecordedMask { result, pixels })
                        }
                        _ => playback.unpaired += 1,
                    }
                }
                "/gaze/sample" => playback.gaze_samples.push(decode(m.data)?),
                "/sim/operator" => {
                    let o: OperatorRecord = decode(m.data)?;
                    playback.operator.insert(o.seq, o);
                }
                _ => {}
            }
            Ok(())
        })?;
        if playback.frames.is_empty() {
            return Err(PlaybackError::NoFrames {
                path: path.to_path_buf(),
            });
        }
        Ok((playback, config))
    }
}
