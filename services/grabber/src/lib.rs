//! russ-grabber: the frame source of gaze-russ.
//!
//! One of three sources (`[grabber] source`) feeds `channels::Frames` at its own pace:
//! - [`sim`]: B-mode frames of the simulated phantom, rendered straight into the loaned
//!   shared-memory sample, with the ground truth on `channels::SimTruth` (same `seq`);
//! - [`replay`]: a folder of PNG frames;
//! - [`v4l2`]: a UVC capture device (`YUYV`, `GREY` or MJPEG), converted by [`convert`].
//!
//! Every frame carries its trace (`seq`, capture time, `Stage::Grabber` stamps), the pixel
//! spacing, and the probe pose from the newest fresh `RobotState` (robot base frame).

pub mod convert;
pub mod replay;
pub mod sim;
pub mod v4l2;

use russ_config::{GrabberSource, V4l2Format};
use russ_core::clock::{Stage, Trace};
use russ_core::latency::LatencyRecorder;
use russ_core::messages::{FrameSource, Pose, ProbeTruth, RobotState, UsFrameHeader};
use russ_core::monotonic_ns;
use russ_ipc::{ChannelOpenError, Shape, SlicePublisher, ValueSubscriber, channels};
use russ_service::Runtime;
use std::time::Duration;
use thiserror::Error;

/// Longest sleep between checks of the shutdown flag and heartbeats.
const POLL: Duration = Duration::from_millis(50);
/// Per-frame errors are reported at most this often (with the running count).
const REPORT_PERIOD_NS: u64 = 1_000_000_000;

/// Why the grabber cannot start.
#[derive(Debug, Error)]
pub enum GrabberError {
    #[error("{0}")]
    Channel(#[from] ChannelOpenError),
    #[error("{0}")]
    Sim(#[from] sim::SimSourceError),
    #[error("{0}")]
    Replay(#[from] replay::ReplayError),
    #[error("{0}")]
    V4l2(#[from] v4l2::V4l2Error),
    #[error("v4l2: {0}")]
    Roi(#[from] convert::ConvertError),
}

/// Counts per-frame errors and prints them rate-limited, so a bad input never floods the log.
#[derive(Debug, Default)]
pub struct ErrorLog {
    count: u64,
    reported: u64,
    next_report_ns: u64,
}

impl ErrorLog {
    /// Counts one error; prints it if none was printed within the last second.
    pub fn report(&mut self, what: impl std::fmt::Display) {
        self.count += 1;
        let now = monotonic_ns();
        if now >= self.next_report_ns {
            eprintln!(
                "russ-grabber: {what} ({} errors, {} since the last report)",
                self.count,
                self.count - self.reported
            );
            self.reported = self.count;
            self.next_report_ns = now + REPORT_PERIOD_NS;
        }
    }

    /// Errors counted so far.
    pub fn count(&self) -> u64 {
        self.count
    }
}

/// What every source shares: the frame channel, the pose stamp and the bookkeeping.
struct Output {
    frames: SlicePublisher<channels::Frames>,
    robot: ValueSubscriber<channels::RobotStates>,
    newest_robot: Option<RobotState>,
    pose_timeout_ns: u64,
    width: u32,
    height: u32,
    seq: u64,
    latency: LatencyRecorder,
    errors: ErrorLog,
}

impl Output {
    /// The newest robot state's probe pose if it is fresh (robot base frame).
    fn probe_pose(&mut self, now_ns: u64) -> Option<Pose> {
        match self.robot.receive_latest() {
            Ok(Some(state)) => self.newest_robot = Some(state),
            Ok(None) => {}
            Err(e) => self.errors.report(e),
        }
        self.newest_robot
            .filter(|s| now_ns.saturating_sub(s.t_ns) <= self.pose_timeout_ns)
            .map(|s| s.probe_pose)
    }

    /// Publishes one frame: `fill` writes the pixels into the loaned sample and returns whether
    /// it succeeded (a failed frame is not sent). Returns the trace of a sent frame.
    fn publish(
        &mut self,
        source: FrameSource,
        capture_ns: u64,
        received_ns: u64,
        pixel_spacing_mm: [f32; 2],
        fill: impl FnOnce(&mut [u8]) -> Result<(), String>,
    ) -> Option<Trace> {
        let pose = self.probe_pose(received_ns);
        let mut trace = Trace::new(self.seq, capture_ns);
        trace.set_received(Stage::Grabber, received_ns);
        let mut outcome = Ok(());
        let (width, height) = (self.width, self.height);
        let sent = self.frames.publish(|header, pixels| {
            outcome = fill(pixels);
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
        if let Err(e) = outcome {
            self.errors.report(format!("frame {}: {e}", trace.seq));
            return None;
        }
        if let Err(e) = sent {
            self.errors.report(e);
            return None;
        }
        self.latency.record_stage(Stage::Grabber, &trace);
        Some(trace)
    }
}

/// Sleeps until `due_ns` in steps of at most [`POLL`], heartbeating; false on shutdown.
fn wait_until(rt: &mut Runtime, out: &Output, due_ns: u64) -> bool {
    loop {
        rt.tick(Some(&out.latency));
        if !rt.running() {
            return false;
        }
        let now = monotonic_ns();
        if now >= due_ns {
            return true;
        }
        std::thread::sleep(Duration::from_nanos(due_ns - now).min(POLL));
    }
}

/// Runs the configured source until SIGTERM/SIGINT. Errors only at start.
pub fn run(rt: &mut Runtime) -> Result<(), GrabberError> {
    let cfg = rt.config.grabber.clone();
    let sizes = rt.config.sizes.clone();
    let shape = Shape::image(sizes.frame_width, sizes.frame_height);
    let frame_size = (sizes.frame_width as usize, sizes.frame_height as usize);
    let pose_timeout_ns = (cfg.pose_timeout_ms * 1e6) as u64;
    let mut out = Output {
        frames: rt.ipc.publisher::<channels::Frames>(shape)?,
        robot: rt.ipc.value_subscriber::<channels::RobotStates>()?,
        newest_robot: None,
        pose_timeout_ns,
        width: sizes.frame_width,
        height: sizes.frame_height,
        seq: 0,
        latency: LatencyRecorder::new(rt.budget_ns()),
        errors: ErrorLog::default(),
    };
    match cfg.source {
        GrabberSource::Sim => {
            let mut source = sim::SimSource::new(&rt.config.sim, frame_size, pose_timeout_ns)?;
            let truth = rt.ipc.publisher::<channels::SimTruth>(shape)?;
            let probe = rt.ipc.value_subscriber::<channels::ProbeTruths>()?;
            run_sim(rt, &mut out, &mut source, &truth, &probe, cfg.rate_hz);
        }
        GrabberSource::Replay => {
            let replay =
                replay::Replay::load(&cfg.replay, cfg.rate_hz, frame_size.0, frame_size.1)?;
            eprintln!(
                "russ-grabber: replaying {} frames from {}",
                replay.len(),
                cfg.replay.dir.display()
            );
            run_replay(rt, &mut out, &replay, cfg.replay.pixel_spacing_mm);
        }
        GrabberSource::V4l2 => {
            let mut capture = v4l2::V4l2Capture::open(&cfg.v4l2)?;
            let (w, h) = capture.size();
            convert::resolve_roi(&cfg.v4l2.roi, w, h)?;
            let mut mjpeg =
                (cfg.v4l2.format == V4l2Format::Mjpeg).then(|| convert::MjpegDecoder::new(w, h));
            run_v4l2(rt, &mut out, &mut capture, mjpeg.as_mut(), &cfg.v4l2);
        }
    }
    if out.errors.count() > 0 {
        eprintln!(
            "russ-grabber: stopped after {} frame errors",
            out.errors.count()
        );
    }
    Ok(())
}

fn run_sim(
    rt: &mut Runtime,
    out: &mut Output,
    source: &mut sim::SimSource,
    truth: &SlicePublisher<channels::SimTruth>,
    probe: &ValueSubscriber<channels::ProbeTruths>,
    rate_hz: f64,
) {
    let period_ns = (1e9 / rate_hz) as u64;
    let start_ns = monotonic_ns();
    let mut newest_truth: Option<ProbeTruth> = None;
    let spacing = source.pixel_spacing_mm();
    let mut due_ns = start_ns;
    while wait_until(rt, out, due_ns) {
        let now = monotonic_ns();
        match probe.receive_latest() {
            Ok(Some(t)) => newest_truth = Some(t),
            Ok(None) => {}
            Err(e) => out.errors.report(e),
        }
        let elapsed_s = (now - start_ns) as f64 * 1e-9;
        let (pose, _) = source.pose(newest_truth.as_ref(), now, elapsed_s);
        let sent = out.publish(FrameSource::Sim, now, now, spacing, |pixels| {
            source.render(&pose, pixels).map_err(|e| e.to_string())
        });
        if let Some(trace) = sent {
            let published = truth.publish(|header, mask| {
                header.trace = trace;
                source.write_truth(header, mask);
            });
            if let Err(e) = published {
                out.errors.report(e);
            }
        }
        due_ns = next_due(due_ns, period_ns, monotonic_ns());
    }
}

/// The next frame time after `due_ns`; when the loop fell more than a period behind (a stall),
/// it restarts from `now` instead of bursting to catch up.
fn next_due(due_ns: u64, period_ns: u64, now_ns: u64) -> u64 {
    let next = due_ns + period_ns;
    if next + period_ns < now_ns {
        now_ns
    } else {
        next
    }
}

fn run_replay(rt: &mut Runtime, out: &mut Output, replay: &replay::Replay, spacing: [f32; 2]) {
    let start_ns = monotonic_ns();
    let mut k = 0u64;
    loop {
        let Some(offset_ns) = replay.due_ns(k) else {
            // A non-looping replay has ended: stay up (heartbeating) until told to stop.
            while wait_until(rt, out, monotonic_ns() + POLL.as_nanos() as u64) {}
            return;
        };
        if !wait_until(rt, out, start_ns + offset_ns) {
            return;
        }
        let now = monotonic_ns();
        let frame = replay.frame(replay.index_of(k));
        out.publish(FrameSource::Replay, now, now, spacing, |pixels| {
            pixels.copy_from_slice(frame);
            Ok(())
        });
        k += 1;
    }
}

/// Captures until shutdown; `mjpeg` decodes the frames of an MJPEG capture.
fn run_v4l2(
    rt: &mut Runtime,
    out: &mut Output,
    capture: &mut v4l2::V4l2Capture,
    mut mjpeg: Option<&mut convert::MjpegDecoder>,
    params: &russ_config::V4l2Section,
) {
    let (width, height) = (out.width as usize, out.height as usize);
    while rt.running() {
        rt.tick(Some(&out.latency));
        let received = capture.next(POLL, |frame| {
            let now = monotonic_ns();
            // Decoded and checked before loaning, so a bad buffer is skipped rather than sent
            // as 0x0.
            let raw = match convert::decode_frame(frame.raw, &params.roi, mjpeg.as_deref_mut()) {
                Ok(raw) => raw,
                Err(e) => {
                    out.errors.report(e);
                    return;
                }
            };
            out.publish(
                FrameSource::V4l2,
                frame.monotonic_ns.unwrap_or(now),
                now,
                params.pixel_spacing_mm,
                |pixels| {
                    convert::convert_frame(&raw, &params.roi, pixels, width, height)
                        .map_err(|e| e.to_string())
                },
            );
        });
        if let Err(e) = received {
            out.errors.report(e);
            // A device that keeps failing (unplugged) must not spin the CPU.
            std::thread::sleep(POLL);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacing_keeps_rhythm_but_does_not_burst_after_a_stall() {
        assert_eq!(next_due(1_000, 100, 1_050), 1_100);
        assert_eq!(next_due(1_000, 100, 1_150), 1_100);
        assert_eq!(next_due(1_000, 100, 5_000), 5_000);
    }

    #[test]
    fn error_log_counts_every_error() {
        let mut log = ErrorLog::default();
        log.report("a");
        log.report("b");
        assert_eq!(log.count(), 2);
    }
}
