//! The `recording` source: the frames of a russ recording, in lockstep with the pipeline.
//!
//! Each frame keeps its recorded sequence number, pixel spacing and probe pose, so a replay's
//! masks can be compared with the recording's frame by frame, and the gaze service finds the
//! recorded gaze of each frame by its number. A frame goes out only when the one before it has
//! its mask and its attention map (`[grabber.recording]`): however slow the host, no frame is
//! superseded and none is paired with another frame's map, so the masks are the same on every
//! replay (`docs/ARCHITECTURE.md`, replay).

use russ_config::{PlaybackSpeed, RecordingSection};
use russ_core::messages::Pose;
use russ_core::monotonic_ns;
use russ_ipc::{ChannelOpenError, Shape, SliceSubscriber, channels};
use russ_recorder::playback::{Playback, PlaybackError, RecordedFrame};
use std::time::Duration;

/// Why a recording cannot be played as frames.
#[derive(Debug, thiserror::Error)]
pub enum RecordingSourceError {
    #[error(transparent)]
    Playback(#[from] PlaybackError),
    #[error(
        "recording {path}: frame {seq} is {width}x{height} px, the config {expected_width}x{expected_height} px"
    )]
    Size {
        path: String,
        seq: u64,
        width: u32,
        height: u32,
        expected_width: u32,
        expected_height: u32,
    },
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
}

/// Where the replay is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// Frame `k` may go out now.
    Due(usize),
    /// Not yet (pacing, or the previous frame is not done).
    Wait,
    /// Every frame went out.
    Finished,
}

pub struct RecordingSource {
    frames: Vec<RecordedFrame>,
    speed: PlaybackSpeed,
    timeout_ns: u64,
    masks: SliceSubscriber<channels::Masks>,
    attention: SliceSubscriber<channels::Attention>,
    newest_mask: Option<u64>,
    newest_attention: Option<u64>,
    next: usize,
    /// When the first frame went out (pacing of `realtime`).
    started_ns: Option<u64>,
    /// When the previous frame went out.
    sent_ns: u64,
    /// Frames sent before the previous one was done, because the wait timed out.
    pub lockstep_timeouts: u64,
    /// Masks or attention maps that could not be received.
    pub receive_errors: u64,
}

impl RecordingSource {
    pub fn open(
        section: &RecordingSection,
        (width, height): (u32, u32),
        ipc: &russ_ipc::Ipc,
        seg: u32,
    ) -> Result<Self, RecordingSourceError> {
        let (playback, _) = Playback::read(&section.file)?;
        if let Some(f) = playback
            .frames
            .iter()
            .find(|f| f.info.width != width || f.info.height != height)
        {
            return Err(RecordingSourceError::Size {
                path: section.file.display().to_string(),
                seq: f.info.seq,
                width: f.info.width,
                height: f.info.height,
                expected_width: width,
                expected_height: height,
            });
        }
        Ok(RecordingSource {
            frames: playback.frames,
            speed: section.speed,
            timeout_ns: section.lockstep_timeout_ms * 1_000_000,
            masks: ipc.subscriber::<channels::Masks>(Shape::image(seg, seg))?,
            attention: ipc.subscriber::<channels::Attention>(Shape::image(seg, seg))?,
            newest_mask: None,
            newest_attention: None,
            next: 0,
            started_ns: None,
            sent_ns: 0,
            lockstep_timeouts: 0,
            receive_errors: 0,
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Whether frame `k` may go out now; waits at most `max_wait` for that to change.
    pub fn next(&mut self, max_wait: Duration) -> Next {
        let Some(capture_ns) = self.frames.get(self.next).map(|f| f.info.capture_ns) else {
            return Next::Finished;
        };
        let now = monotonic_ns();
        if self.next > 0 {
            let previous = self.frames[self.next - 1].info.seq;
            self.take_done();
            let done = self.newest_mask.is_some_and(|s| s >= previous)
                && self.newest_attention.is_some_and(|s| s >= previous);
            if !done {
                if now.saturating_sub(self.sent_ns) < self.timeout_ns {
                    self.masks.wait(max_wait);
                    return Next::Wait;
                }
                self.lockstep_timeouts += 1;
            }
        }
        if self.speed == PlaybackSpeed::Realtime
            && let Some(started) = self.started_ns
        {
            let first = self.frames[0].info.capture_ns;
            let due = started + capture_ns.saturating_sub(first);
            if now < due {
                std::thread::sleep(Duration::from_nanos(due - now).min(max_wait));
                return Next::Wait;
            }
        }
        Next::Due(self.next)
    }

    /// Frame `k`'s pose (if recorded valid), number, spacing and pixels; marks it sent.
    pub fn take(&mut self, k: usize) -> (Option<Pose>, u64, [f32; 2], &[u8]) {
        let now = monotonic_ns();
        self.started_ns.get_or_insert(now);
        self.sent_ns = now;
        self.next = k + 1;
        let f = &self.frames[k];
        let pose = f.info.pose_valid.then_some(Pose {
            position_m: f.info.probe_position_m,
            orientation_xyzw: f.info.probe_orientation_xyzw,
        });
        (pose, f.info.seq, f.info.pixel_spacing_mm, &f.pixels)
    }

    /// Notes the newest mask and attention map that went out. A receive error ends the drain
    /// and is counted: the frame then waits, at worst until the lockstep timeout.
    fn take_done(&mut self) {
        loop {
            match self.masks.receive() {
                Ok(Some(m)) => self.newest_mask = Some(m.header().trace.seq),
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        loop {
            match self.attention.receive() {
                Ok(Some(a)) => self.newest_attention = Some(a.header().trace.seq),
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
    }
}
