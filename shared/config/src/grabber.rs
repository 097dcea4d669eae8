//! `[grabber]`: the frame source.

use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;
use std::path::PathBuf;

/// Which device the grabber reads frames from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GrabberSource {
    /// Renders the `[sim]` phantom at the simulated robot's probe pose (or the scripted sweep).
    #[default]
    Sim,
    /// Plays a folder of PNG frames.
    Replay,
    /// Plays the frames of a russ recording, in lockstep with the pipeline (`russ replay`).
    Recording,
    /// Captures from a UVC frame grabber (Video4Linux2).
    V4l2,
}

/// Where frames come from.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GrabberSection {
    /// `sim`, `replay`, `recording` or `v4l2`.
    pub source: GrabberSource,
    /// Frame rate of the `sim` source (and of `replay` unless it sets its own), Hz. Default 30.
    pub rate_hz: f64,
    /// A simulated robot's probe pose is used while it is at most this old, ms; older (or none)
    /// and the `sim` source follows the scripted `[sim.sweep]`. Default 100.
    pub pose_timeout_ms: f64,
    /// No frame from the source for this long is a stall, reported and counted, ms. Default
    /// 500 (15 frames at 30 Hz).
    pub stall_ms: f64,
    pub replay: ReplaySection,
    pub recording: RecordingSection,
    pub v4l2: V4l2Section,
}

impl Default for GrabberSection {
    fn default() -> Self {
        GrabberSection {
            source: GrabberSource::Sim,
            rate_hz: 30.0,
            pose_timeout_ms: 100.0,
            stall_ms: 500.0,
            replay: ReplaySection::default(),
            recording: RecordingSection::default(),
            v4l2: V4l2Section::default(),
        }
    }
}

impl Validate for GrabberSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "rate_hz"), self.rate_hz, 0.5, 500.0);
        p.range(
            key(at, "pose_timeout_ms"),
            self.pose_timeout_ms,
            1.0,
            10_000.0,
        );
        p.range(key(at, "stall_ms"), self.stall_ms, 50.0, 60_000.0);
        self.replay
            .validate(&key(at, "replay"), self.source == GrabberSource::Replay, p);
        self.recording.validate(
            &key(at, "recording"),
            self.source == GrabberSource::Recording,
            p,
        );
        self.v4l2.validate(&key(at, "v4l2"), p);
    }
}

/// Checks a `[lateral, axial]` pixel spacing.
fn validate_spacing(at: &str, spacing: [f32; 2], p: &mut Problems) {
    for v in spacing {
        p.range(key(at, "pixel_spacing_mm"), v, 0.001, 10.0);
    }
}

/// `[grabber.replay]`: a folder of PNG frames played back as if captured.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplaySection {
    /// Folder of `*.png` frames, played in sorted file-name order (required for `replay`).
    pub dir: PathBuf,
    /// Playback rate, Hz; absent = `grabber.rate_hz`. Ignored when `timestamps` is set.
    pub rate_hz: Option<f64>,
    /// Start over after the last frame (else the grabber idles, still heartbeating).
    pub looping: bool,
    /// Optional text file with one capture time per frame, s (one number a line, increasing,
    /// `#` comments allowed); frames are then played at those relative times.
    pub timestamps: Option<PathBuf>,
    /// Pixel size of the recorded frames after resizing, `[lateral, axial]`, mm.
    pub pixel_spacing_mm: [f32; 2],
}

impl Default for ReplaySection {
    fn default() -> Self {
        ReplaySection {
            dir: PathBuf::new(),
            rate_hz: None,
            looping: true,
            timestamps: None,
            pixel_spacing_mm: [0.15, 0.15],
        }
    }
}

impl ReplaySection {
    fn validate(&self, at: &str, selected: bool, p: &mut Problems) {
        if selected && self.dir.as_os_str().is_empty() {
            p.push(
                key(at, "dir"),
                "\"\"",
                "a folder of PNG frames (source = \"replay\")",
            );
        }
        if let Some(rate) = self.rate_hz {
            p.range(key(at, "rate_hz"), rate, 0.5, 500.0);
        }
        validate_spacing(at, self.pixel_spacing_mm, p);
    }
}

/// How fast a recording is played.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlaybackSpeed {
    /// Each frame at its recorded time after the first (and not before the one before it is
    /// done).
    #[default]
    Realtime,
    /// Each frame as soon as the one before it is done.
    Max,
}

/// `[grabber.recording]`: the frames of a russ recording played back through the pipeline.
///
/// Lockstep: a frame goes out only once the one before it has its mask and its attention map
/// (or `lockstep_timeout_ms` passed, counted), so no frame is skipped or paired with another
/// frame's map however slow the host: a replay makes the same masks every time
/// (`docs/ARCHITECTURE.md`, replay).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingSection {
    /// MCAP file written by russ-recorder (required for `recording`).
    pub file: PathBuf,
    /// `realtime` or `max`. Default `realtime`.
    pub speed: PlaybackSpeed,
    /// Longest wait for the previous frame's mask and attention map, ms. Default 2000.
    pub lockstep_timeout_ms: u64,
}

impl Default for RecordingSection {
    fn default() -> Self {
        RecordingSection {
            file: PathBuf::new(),
            speed: PlaybackSpeed::Realtime,
            lockstep_timeout_ms: 2000,
        }
    }
}

impl RecordingSection {
    fn validate(&self, at: &str, selected: bool, p: &mut Problems) {
        if selected && self.file.as_os_str().is_empty() {
            p.push(
                key(at, "file"),
                "\"\"",
                "an MCAP recording (source = \"recording\")",
            );
        }
        p.range(
            key(at, "lockstep_timeout_ms"),
            self.lockstep_timeout_ms,
            1,
            600_000,
        );
    }
}

/// Pixel format requested from a V4L2 device.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum V4l2Format {
    /// Packed YUV 4:2:2 (`YUYV`); the grey level is the luma.
    #[default]
    Yuyv,
    /// 8-bit greyscale (`GREY`).
    Grey,
    /// Motion-JPEG (`MJPG`): one baseline JPEG per buffer; the grey level is the decoded luma.
    /// The only format in which cheap HDMI-to-USB grabbers deliver 720p/1080p at 30 fps.
    Mjpeg,
}

/// A region of interest in device pixels; `width`/`height` 0 mean "to the frame's edge".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Roi {
    /// Left edge, pixels.
    pub x: u32,
    /// Top edge, pixels.
    pub y: u32,
    /// Width, pixels (0 = to the right edge).
    pub width: u32,
    /// Height, pixels (0 = to the bottom edge).
    pub height: u32,
}

/// `[grabber.v4l2]`: a UVC grabber on the ultrasound machine's video output.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct V4l2Section {
    /// Device node.
    pub device: PathBuf,
    /// Capture size requested from the device, pixels (the driver may pick the nearest).
    pub capture_width: u32,
    pub capture_height: u32,
    /// Pixel format requested.
    pub format: V4l2Format,
    /// The B-mode image inside the captured screen (crop before resizing to `[sizes]`).
    pub roi: Roi,
    /// Pixel size of the B-mode image after resizing, `[lateral, axial]`, mm (read it off the
    /// scanner's depth scale).
    pub pixel_spacing_mm: [f32; 2],
    /// Capture buffers queued in the driver.
    pub buffers: u32,
}

impl Default for V4l2Section {
    fn default() -> Self {
        V4l2Section {
            device: PathBuf::from("/dev/video0"),
            capture_width: 640,
            capture_height: 480,
            format: V4l2Format::Yuyv,
            roi: Roi::default(),
            pixel_spacing_mm: [0.15, 0.15],
            buffers: 4,
        }
    }
}

impl V4l2Section {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "capture_width"), self.capture_width, 16, 8192);
        p.range(key(at, "capture_height"), self.capture_height, 16, 8192);
        p.range(key(at, "buffers"), self.buffers, 2, 32);
        let roi = key(at, "roi");
        p.range(
            key(&roi, "x"),
            self.roi.x,
            0,
            self.capture_width.saturating_sub(1),
        );
        p.range(
            key(&roi, "y"),
            self.roi.y,
            0,
            self.capture_height.saturating_sub(1),
        );
        p.range(
            key(&roi, "width"),
            self.roi.width,
            0,
            self.capture_width - self.roi.x.min(self.capture_width),
        );
        p.range(
            key(&roi, "height"),
            self.roi.height,
            0,
            self.capture_height - self.roi.y.min(self.capture_height),
        );
        validate_spacing(at, self.pixel_spacing_mm, p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v4l2_format_parses_from_toml() {
        for (name, format) in [
            ("yuyv", V4l2Format::Yuyv),
            ("grey", V4l2Format::Grey),
            ("mjpeg", V4l2Format::Mjpeg),
        ] {
            let v4l2: V4l2Section = toml::from_str(&format!("format = \"{name}\"")).unwrap();
            assert_eq!(v4l2.format, format, "{name}");
        }
        assert!(toml::from_str::<V4l2Section>("format = \"h264\"").is_err());
    }
}
