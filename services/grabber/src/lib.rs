//! russ-grabber: the frame source of gaze-russ.
//!
//! One of four sources (`[grabber] source`) feeds `channels::Frames` at its own pace:
//! - [`sim`]: B-mode frames of the simulated phantom, rendered straight into the loaned
//!   shared-memory sample, with the ground truth on `channels::SimTruth` (same `seq`);
//! - [`replay`]: a folder of PNG frames;
//! - [`recording`]: the frames of a russ recording, in lockstep with the pipeline;
//! - [`v4l2`]: a UVC capture device (`YUYV`, `GREY` or MJPEG), converted by [`convert`].
//!
//! Every frame carries its trace (`seq`, capture time, `Stage::Grabber` stamps), the pixel
//! spacing, and the probe pose from the newest fresh `RobotState` (robot base frame).

pub mod convert;
pub mod recording;
pub mod replay;
pub mod sim;
pub mod v4l2;

use russ_config::{GrabberSection, GrabberSource, V4l2Format, V4l2Section};
use russ_core::clock::{Stage, Trace};
use russ_core::latency::{DropReason, LatencyRecorder};
use russ_core::messages::{FrameSource, Pose, ProbeTruth, RobotState, UsFrameHeader};
use russ_core::monotonic_ns;
use russ_ipc::{ChannelOpenError, Shape, SlicePublisher, ValueSubscriber, channels};
use russ_service::{Context, Reporter, STEP_WAIT, Service, Step};
use russ_sim::SimSection;
use std::time::Duration;
use thiserror::Error;

russ_service::sections! {
    /// The sections the grabber reads.
    pub struct GrabberConfig {
        grabber: GrabberSection,
        /// The simulated scene (source `sim`).
        sim: SimSection,
    }
}

/// Why the grabber could not start.
#[derive(Debug, Error)]
pub enum GrabberError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Sim(#[from] sim::SimSourceError),
    #[error(transparent)]
    Replay(#[from] replay::ReplayError),
    #[error(transparent)]
    Recording(#[from] recording::RecordingSourceError),
    #[error(transparent)]
    V4l2(#[from] v4l2::V4l2Error),
    #[error("v4l2: {0}")]
    Roi(#[from] convert::ConvertError),
}

/// Brightest grey of a frame counted as all black: no echo at all (the probe in the air, or the
/// scanner's video lost). Speckle in tissue is far brighter than this.
pub const BLACK_MAX_GREY: u8 = 8;
/// Darkest grey of a frame counted as saturated (gain or the video level far too high).
pub const SATURATED_MIN_GREY: u8 = 247;

/// What a frame's pixels say about the source, beside the frame itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameContent {
    Image,
    /// Every pixel at most [`BLACK_MAX_GREY`].
    AllBlack {
        max: u8,
    },
    /// Every pixel at least [`SATURATED_MIN_GREY`].
    Saturated {
        min: u8,
    },
}

impl FrameContent {
    pub fn of(pixels: &[u8]) -> FrameContent {
        let (min, max) = pixels
            .iter()
            .fold((u8::MAX, u8::MIN), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        if pixels.is_empty() {
            FrameContent::Image
        } else if max <= BLACK_MAX_GREY {
            FrameContent::AllBlack { max }
        } else if min >= SATURATED_MIN_GREY {
            FrameContent::Saturated { min }
        } else {
            FrameContent::Image
        }
    }
}

/// Frames the grabber sent whose content shows a problem upstream. They still go out (the
/// segmenter finds no vessel in them and the controller holds on stale vision); they are
/// counted and reported so that the operator learns why.
#[derive(Debug, Default, Clone, Copy)]
struct ContentCounts {
    all_black: u64,
    saturated: u64,
}

/// The frame channel, the pose source and the frame counter every source shares.
struct Output {
    frames: SlicePublisher<channels::Frames>,
    robot: ValueSubscriber<channels::RobotStates>,
    newest_robot: Option<RobotState>,
    pose_timeout_ns: u64,
    width: u32,
    height: u32,
    seq: u64,
    latency: LatencyRecorder,
    content: ContentCounts,
    reporter: Reporter,
    stall: StallWatch,
}

/// A source that delivers no frame for `after_ns`: a scanner whose video output stopped, a
/// capture card that lost its signal, a replay that ended. The segmenter and the controller see
/// only that vision is stale (and the scan holds); this names the cause.
struct StallWatch {
    source: FrameSource,
    after_ns: u64,
    newest_frame_ns: u64,
    stalled: bool,
    stalls: u64,
}

impl StallWatch {
    fn frame(&mut self, now_ns: u64) {
        if self.stalled {
            self.stalled = false;
            tracing::info!(
                "frames again after {} ms without one",
                now_ns.saturating_sub(self.newest_frame_ns) / 1_000_000
            );
        }
        self.newest_frame_ns = now_ns;
    }

    fn check(&mut self, now_ns: u64) {
        let silent_ns = now_ns.saturating_sub(self.newest_frame_ns);
        if self.stalled || silent_ns <= self.after_ns {
            return;
        }
        self.stalled = true;
        self.stalls += 1;
        let cause = match self.source {
            FrameSource::Sim => "the renderer was not run (an overloaded host)",
            FrameSource::Replay => "the replay has ended (grabber.replay.looping = false)",
            FrameSource::Recording => {
                "the recording has ended, or the pipeline does not finish the frame before \
                 (lockstep)"
            }
            FrameSource::V4l2 => {
                "the capture card delivers none: check the scanner's video output, the cable \
                 and the card's input"
            }
        };
        tracing::warn!(
            "frame source stalled: no frame for {} ms; {cause}. Vision is stale, so the scan \
             holds; {} stalls so far",
            silent_ns / 1_000_000,
            self.stalls
        );
    }
}

impl Output {
    /// The probe pose of the newest robot state, if it is fresh.
    fn probe_pose(&mut self, now_ns: u64) -> Option<Pose> {
        match self.robot.receive_latest() {
            Ok(Some(state)) => self.newest_robot = Some(state),
            Ok(None) => {}
            Err(e) => self.reporter.warn("robot state receive", e),
        }
        self.newest_robot
            .filter(|s| now_ns.saturating_sub(s.t_ns) <= self.pose_timeout_ns)
            .map(|s| s.probe_pose)
    }

    /// Publishes one frame, which `fill` writes into the loaned sample, with the newest fresh
    /// robot pose; returns its trace, or `None` (counted and reported) when `fill` or the
    /// channel failed.
    fn publish<E: std::fmt::Display>(
        &mut self,
        source: FrameSource,
        capture_ns: u64,
        received_ns: u64,
        pixel_spacing_mm: [f32; 2],
        fill: impl FnOnce(&mut [u8]) -> Result<(), E>,
    ) -> Option<Trace> {
        let pose = self.probe_pose(received_ns);
        self.publish_with_pose(
            source,
            capture_ns,
            received_ns,
            pixel_spacing_mm,
            pose,
            fill,
        )
    }

    /// As [`Self::publish`], with the pose given (a recorded frame's).
    fn publish_with_pose<E: std::fmt::Display>(
        &mut self,
        source: FrameSource,
        capture_ns: u64,
        received_ns: u64,
        pixel_spacing_mm: [f32; 2],
        pose: Option<Pose>,
        fill: impl FnOnce(&mut [u8]) -> Result<(), E>,
    ) -> Option<Trace> {
        let mut trace = Trace::new(self.seq, capture_ns);
        trace.set_received(Stage::Grabber, received_ns);
        let mut outcome = Ok(());
        let mut content = FrameContent::Image;
        let (width, height) = (self.width, self.height);
        let sent = self.frames.publish(|header, pixels| {
            outcome = fill(pixels);
            if outcome.is_ok() {
                content = FrameContent::of(pixels);
            }
            trace.set_done(Stage::Grabber, monotonic_ns());
            // A loan cannot be withdrawn through the channel API, so a frame whose fill failed
            // goes out with a 0x0 header, which every consumer's shape check refuses.
            let ok = outcome.is_ok() as u32;
            *header = UsFrameHeader {
                trace,
                width: width * ok,
                height: height * ok,
                pixel_spacing_mm,
                probe_pose: pose.unwrap_or_default(),
                pose_valid: pose.is_some() as u8,
                source: source as u8,
            };
        });
        self.seq += 1;
        self.latency.count_captured();
        self.stall.frame(received_ns);
        // A frame whose fill failed still went out (0x0), so the segmenter counts it; one the
        // channel refused ends here.
        if let Err(e) = sent {
            self.latency.count_dropped(DropReason::Failed, 1);
            self.reporter.warn("frame publish", e);
            return None;
        }
        if let Err(e) = outcome {
            self.reporter
                .warn("bad frame", format_args!("frame {}: {e}", trace.seq));
            return None;
        }
        self.latency.record_stage(Stage::Grabber, &trace);
        match content {
            FrameContent::Image => {}
            FrameContent::AllBlack { max } => {
                self.content.all_black += 1;
                self.reporter.warn(
                    "all-black frame",
                    format_args!(
                        "frame {} is all black (brightest grey {max}): the probe is off the \
                         skin, or the scanner's video is lost; {} such frames so far",
                        trace.seq, self.content.all_black
                    ),
                );
            }
            FrameContent::Saturated { min } => {
                self.content.saturated += 1;
                self.reporter.warn(
                    "saturated frame",
                    format_args!(
                        "frame {} is saturated (darkest grey {min}): the scanner's gain or the \
                         grabber's video level is far too high; {} such frames so far",
                        trace.seq, self.content.saturated
                    ),
                );
            }
        }
        Some(trace)
    }
}

/// The configured source with what it needs.
enum Source {
    Sim {
        source: Box<sim::SimSource>,
        truth: Box<SlicePublisher<channels::SimTruth>>,
        probe: Box<ValueSubscriber<channels::ProbeTruths>>,
        newest_truth: Option<ProbeTruth>,
        period_ns: u64,
        start_ns: u64,
        due_ns: u64,
    },
    Replay {
        replay: replay::Replay,
        spacing: [f32; 2],
        start_ns: u64,
        k: u64,
    },
    Recording {
        source: Box<recording::RecordingSource>,
        finished_reported: bool,
    },
    V4l2 {
        capture: Box<v4l2::V4l2Capture>,
        mjpeg: Option<convert::MjpegDecoder>,
        params: V4l2Section,
    },
}

pub struct GrabberService {
    out: Output,
    source: Source,
}

impl Service for GrabberService {
    const NAME: &'static str = "grabber";
    type Config = GrabberConfig;
    type Error = GrabberError;

    fn open(ctx: &mut Context, config: GrabberConfig) -> Result<Self, GrabberError> {
        let cfg = config.grabber;
        let sizes = ctx.common.sizes.clone();
        let shape = Shape::image(sizes.frame_width, sizes.frame_height);
        let frame_size = (sizes.frame_width as usize, sizes.frame_height as usize);
        let pose_timeout_ns = (cfg.pose_timeout_ms * 1e6) as u64;
        let out = Output {
            frames: ctx.ipc.publisher::<channels::Frames>(shape)?,
            robot: ctx.ipc.value_subscriber::<channels::RobotStates>()?,
            newest_robot: None,
            pose_timeout_ns,
            width: sizes.frame_width,
            height: sizes.frame_height,
            seq: 0,
            latency: LatencyRecorder::new(ctx.budget_ns()),
            content: ContentCounts::default(),
            reporter: Reporter::default(),
            stall: StallWatch {
                source: match cfg.source {
                    GrabberSource::Sim => FrameSource::Sim,
                    GrabberSource::Replay => FrameSource::Replay,
                    GrabberSource::Recording => FrameSource::Recording,
                    GrabberSource::V4l2 => FrameSource::V4l2,
                },
                after_ns: (cfg.stall_ms * 1e6) as u64,
                newest_frame_ns: monotonic_ns(),
                stalled: false,
                stalls: 0,
            },
        };
        let now = monotonic_ns();
        let source = match cfg.source {
            GrabberSource::Sim => Source::Sim {
                source: Box::new(sim::SimSource::new(
                    &config.sim,
                    frame_size,
                    pose_timeout_ns,
                )?),
                truth: Box::new(ctx.ipc.publisher::<channels::SimTruth>(shape)?),
                probe: Box::new(ctx.ipc.value_subscriber::<channels::ProbeTruths>()?),
                newest_truth: None,
                period_ns: (1e9 / cfg.rate_hz) as u64,
                start_ns: now,
                due_ns: now,
            },
            GrabberSource::Replay => {
                let replay =
                    replay::Replay::load(&cfg.replay, cfg.rate_hz, frame_size.0, frame_size.1)?;
                tracing::info!(
                    "replaying {} frames from {}",
                    replay.len(),
                    cfg.replay.dir.display()
                );
                Source::Replay {
                    replay,
                    spacing: cfg.replay.pixel_spacing_mm,
                    start_ns: now,
                    k: 0,
                }
            }
            GrabberSource::Recording => {
                let source = recording::RecordingSource::open(
                    &cfg.recording,
                    (sizes.frame_width, sizes.frame_height),
                    &ctx.ipc,
                    sizes.segmenter_size,
                )?;
                tracing::info!(
                    "replaying the {} frames of {} in lockstep ({:?})",
                    source.len(),
                    cfg.recording.file.display(),
                    cfg.recording.speed
                );
                Source::Recording {
                    source: Box::new(source),
                    finished_reported: false,
                }
            }
            GrabberSource::V4l2 => {
                let capture = v4l2::V4l2Capture::open(&cfg.v4l2)?;
                let (w, h) = capture.size();
                convert::resolve_roi(&cfg.v4l2.roi, w, h)?;
                let mjpeg = (cfg.v4l2.format == V4l2Format::Mjpeg)
                    .then(|| convert::MjpegDecoder::new(w, h));
                Source::V4l2 {
                    capture: Box::new(capture),
                    mjpeg,
                    params: cfg.v4l2,
                }
            }
        };
        Ok(GrabberService { out, source })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, GrabberError> {
        // First: every branch below may return early while no frame comes.
        self.out.stall.check(monotonic_ns());
        let out = &mut self.out;
        match &mut self.source {
            Source::Sim {
                source,
                truth,
                probe,
                newest_truth,
                period_ns,
                start_ns,
                due_ns,
            } => {
                if !sleep_until(*due_ns) {
                    return Ok(Step::Continue);
                }
                let now = monotonic_ns();
                match probe.receive_latest() {
                    Ok(Some(t)) => *newest_truth = Some(t),
                    Ok(None) => {}
                    Err(e) => out.reporter.warn("probe truth receive", e),
                }
                let elapsed_s = (now - *start_ns) as f64 * 1e-9;
                let (pose, _) = source.pose(newest_truth.as_ref(), now, elapsed_s);
                let spacing = source.pixel_spacing_mm();
                let sent = out.publish(FrameSource::Sim, now, now, spacing, |pixels| {
                    source.render(&pose, pixels)
                });
                if let Some(trace) = sent {
                    let published = truth.publish(|header, mask| {
                        header.trace = trace;
                        source.write_truth(header, mask);
                    });
                    if let Err(e) = published {
                        out.reporter.warn("truth publish", e);
                    }
                }
                *due_ns = next_due(*due_ns, *period_ns, monotonic_ns());
            }
            Source::Replay {
                replay,
                spacing,
                start_ns,
                k,
            } => {
                // A non-looping replay that has ended stays up (heartbeating) until stopped.
                let Some(offset_ns) = replay.due_ns(*k) else {
                    std::thread::sleep(STEP_WAIT);
                    return Ok(Step::Continue);
                };
                if !sleep_until(*start_ns + offset_ns) {
                    return Ok(Step::Continue);
                }
                let now = monotonic_ns();
                let frame = replay.frame(replay.index_of(*k));
                out.publish(FrameSource::Replay, now, now, *spacing, |pixels| {
                    pixels.copy_from_slice(frame);
                    Ok::<(), std::convert::Infallible>(())
                });
                *k += 1;
            }
            Source::Recording {
                source,
                finished_reported,
            } => match source.next(STEP_WAIT) {
                recording::Next::Due(k) => {
                    let (pose, seq, spacing, pixels) = source.take(k);
                    out.seq = seq;
                    let now = monotonic_ns();
                    out.publish_with_pose(FrameSource::Recording, now, now, spacing, pose, |p| {
                        p.copy_from_slice(pixels);
                        Ok::<(), std::convert::Infallible>(())
                    });
                }
                recording::Next::Wait => {}
                recording::Next::Finished => {
                    if !*finished_reported {
                        tracing::info!(
                            "the recording's {} frames went out ({} without waiting for the \
                             one before, lockstep timeouts; {} receive errors)",
                            source.len(),
                            source.lockstep_timeouts,
                            source.receive_errors
                        );
                        *finished_reported = true;
                    }
                    std::thread::sleep(STEP_WAIT);
                }
            },
            Source::V4l2 {
                capture,
                mjpeg,
                params,
            } => capture_v4l2(out, capture, mjpeg.as_mut(), params),
        }
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(&self.out.latency)
    }

    fn counters(&self) -> Option<String> {
        let out = &self.out;
        Some(format!(
            "grabber counters: frames={} all_black={} saturated={} stalls={}",
            out.seq, out.content.all_black, out.content.saturated, out.stall.stalls
        ))
    }

    fn stop(self, _ctx: &mut Context) -> Result<(), GrabberError> {
        let bad = self.out.reporter.count("bad frame");
        if bad > 0 {
            tracing::warn!("stopped after {bad} frame errors");
        }
        Ok(())
    }
}

/// Sleeps towards `due_ns`, at most one [`STEP_WAIT`]; true once it is due.
fn sleep_until(due_ns: u64) -> bool {
    let now = monotonic_ns();
    if now >= due_ns {
        return true;
    }
    std::thread::sleep(Duration::from_nanos(due_ns - now).min(STEP_WAIT));
    monotonic_ns() >= due_ns
}

/// The next frame time: one period after the last, unless the loop fell more than a period
/// behind (a stall), when it starts again from now instead of sending a burst.
fn next_due(due_ns: u64, period_ns: u64, now_ns: u64) -> u64 {
    let next = due_ns + period_ns;
    if next + period_ns < now_ns {
        now_ns
    } else {
        next
    }
}

/// Captures one frame (or waits at most [`STEP_WAIT`] for it); `mjpeg` decodes the frames of
/// an MJPEG capture.
fn capture_v4l2(
    out: &mut Output,
    capture: &mut v4l2::V4l2Capture,
    mjpeg: Option<&mut convert::MjpegDecoder>,
    params: &V4l2Section,
) {
    let (width, height) = (out.width as usize, out.height as usize);
    let received = capture.next(STEP_WAIT, |frame| {
        let now = monotonic_ns();
        // Decoded and checked before loaning, so a bad buffer is skipped rather than sent as
        // 0x0.
        let raw = match convert::decode_frame(frame.raw, &params.roi, mjpeg) {
            Ok(raw) => raw,
            Err(e) => {
                out.reporter.warn("bad frame", e);
                return;
            }
        };
        out.publish(
            FrameSource::V4l2,
            frame.monotonic_ns.unwrap_or(now),
            now,
            params.pixel_spacing_mm,
            |pixels| convert::convert_frame(&raw, &params.roi, pixels, width, height),
        );
    });
    if let Err(e) = received {
        out.reporter.warn("capture", e);
        // A device that keeps failing (unplugged) must not spin the CPU.
        std::thread::sleep(STEP_WAIT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_content_names_black_and_saturated_frames() {
        assert_eq!(
            FrameContent::of(&[0, 3, 8]),
            FrameContent::AllBlack { max: 8 }
        );
        assert_eq!(FrameContent::of(&[0, 3, 9]), FrameContent::Image);
        assert_eq!(
            FrameContent::of(&[255, 247]),
            FrameContent::Saturated { min: 247 }
        );
        assert_eq!(FrameContent::of(&[255, 246]), FrameContent::Image);
        assert_eq!(FrameContent::of(&[]), FrameContent::Image);
    }

    #[test]
    fn pacing_keeps_rhythm_but_does_not_burst_after_a_stall() {
        assert_eq!(next_due(1_000, 100, 1_050), 1_100);
        assert_eq!(next_due(1_000, 100, 1_150), 1_100);
        assert_eq!(next_due(1_000, 100, 5_000), 5_000);
    }
}
