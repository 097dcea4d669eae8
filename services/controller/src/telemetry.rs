//! The controller's telemetry thread (the process's main thread): everything the 1 kHz thread
//! must not do. It feeds the loop (newest mask into the latest-value slot, scan requests into
//! the atomic), and takes what the loop reports: robot states to publish, latency traces and
//! loop timing to record, link conditions to log and publish.

use crate::rt_loop::LoopShared;
use crate::scan_record::ScanRecorder;
use crate::{LoopStats, MaskInput, Telemetry};
use crossbeam_channel::Receiver;
use russ_config::Common;
use russ_core::latency::{DropReason, LatencyRecorder, format_table};
use russ_core::messages::{GazePresence, LINK_CONDITION_SLOTS, LinkHealth, ScanRequest};
use russ_ipc::{
    ChannelOpenError, Ipc, Shape, SliceSubscriber, ValuePublisher, ValueSubscriber, channels,
};
use russ_robot::config::GazeSilenceAction;
use russ_robot::config::RobotSection;
use russ_robot::control::ScanPhase;
use russ_robot::link::LinkConditionCounts;
use russ_service::Reporter;
use std::sync::atomic::Ordering;
use std::time::Duration;

const NAME: &str = "controller";
/// Loop tables, link conditions and the fault line go out this often.
const REPORT_PERIOD_NS: u64 = 1_000_000_000;

/// The telemetry thread's ports and records.
pub struct TelemetryThread {
    masks: SliceSubscriber<channels::Masks>,
    requests: ValueSubscriber<channels::ScanRequests>,
    states: ValuePublisher<channels::RobotStates>,
    loop_latency: ValuePublisher<channels::Latency>,
    health: ValuePublisher<channels::LinkHealths>,
    latency: LatencyRecorder,
    loop_stats: LoopStats,
    faults: FaultReport,
    reporter: Reporter,
    publish_errors: u64,
    mask_errors: u64,
    /// The loop's drop counts already added to `latency`: superseded, not commanding.
    loop_drops_counted: [u64; 2],
    /// The scan's progress on disk.
    recorder: ScanRecorder,
    /// A previous controller's interrupted scan waits for `russ scan resume`.
    resumable: bool,
    next_report_ns: u64,
    on_gaze_silence: GazeSilenceAction,
    /// The newest mask said the gaze was silent.
    gaze_silent: bool,
    /// `robot.control.cycle_s`, ms, for the send-period mismatch message.
    cycle_ms: f64,
}

impl TelemetryThread {
    /// Opens the thread's ports on the process's node; `resumable` says whether the loop holds
    /// an interrupted scan to resume.
    pub fn open(
        ipc: &Ipc,
        common: &Common,
        robot: &RobotSection,
        recorder: ScanRecorder,
        resumable: bool,
        now_ns: u64,
    ) -> Result<Self, ChannelOpenError> {
        let size = common.sizes.segmenter_size;
        // The loop answers only a robot sending at its control cycle (link condition "send
        // period mismatch" otherwise).
        let period_ns = (robot.control.cycle_s * 1e9).round() as u64;
        Ok(TelemetryThread {
            masks: ipc.subscriber::<channels::Masks>(Shape::image(size, size))?,
            requests: ipc.value_subscriber::<channels::ScanRequests>()?,
            states: ipc.value_publisher::<channels::RobotStates>()?,
            loop_latency: ipc.value_publisher::<channels::Latency>()?,
            health: ipc.value_publisher::<channels::LinkHealths>()?,
            latency: LatencyRecorder::new((common.system.budget_ms * 1e6) as u64),
            loop_stats: LoopStats::new(period_ns),
            faults: FaultReport::default(),
            reporter: Reporter::default(),
            publish_errors: 0,
            mask_errors: 0,
            loop_drops_counted: [0; 2],
            recorder,
            resumable,
            next_report_ns: now_ns + REPORT_PERIOD_NS,
            on_gaze_silence: robot.controller.on_gaze_silence,
            gaze_silent: false,
            cycle_ms: robot.control.cycle_s * 1e3,
        })
    }

    /// The frame-to-command latency record (for the runtime's latency table).
    pub fn latency(&self) -> &LatencyRecorder {
        &self.latency
    }

    /// One pass: hands the newest mask and scan request to the loop, takes what the loop
    /// reported, and once a second publishes the loop table and link conditions.
    pub fn step(&mut self, shared: &LoopShared, rx: &Receiver<Telemetry>, now_ns: u64) {
        loop {
            match self.masks.receive() {
                Ok(Some(mask)) => {
                    let header = mask.header();
                    self.note_gaze(header.gaze);
                    self.hand_over(shared, MaskInput::from_header(header), header.gaze);
                }
                Ok(None) => break,
                Err(e) => {
                    self.mask_errors += 1;
                    self.reporter.warn("mask", e);
                    break;
                }
            }
        }
        self.count_loop_drops(shared);
        match self.requests.receive() {
            Ok(Some(request)) => self.forward(shared, request.kind),
            Ok(None) => {}
            Err(e) => self.reporter.warn("scan request", e),
        }
        self.drain(rx);
        if now_ns >= self.next_report_ns {
            let pid = std::process::id();
            let _ =
                self.loop_latency
                    .send(self.loop_stats.snapshot("controller-loop", pid, now_ns));
            self.faults.report(shared);
            let _ = self.health.send(LinkHealth {
                t_ns: now_ns,
                pid,
                side: LinkHealth::CLIENT,
                counts: self.faults.link_counts,
                session_drops: shared.session_drops.load(Ordering::Relaxed),
                ..LinkHealth::default()
            });
            self.next_report_ns = now_ns + REPORT_PERIOD_NS;
        }
    }

    /// Hands a scan request to the loop; a resume with nothing to resume is refused here, so
    /// that the log says why nothing happens.
    fn forward(&mut self, shared: &LoopShared, kind: u8) {
        match kind {
            ScanRequest::RESUME if !self.resumable => {
                tracing::warn!(
                    "scan resume: no interrupted scan to resume ({} holds none)",
                    self.recorder.path().display()
                );
                return;
            }
            ScanRequest::RESUME | ScanRequest::START => self.resumable = false,
            _ => {}
        }
        shared.scan_request.store(kind, Ordering::Relaxed);
    }

    /// Logs where gaze silence begins and ends, as the masks carry it.
    fn note_gaze(&mut self, gaze: GazePresence) {
        let silent = gaze.silent != 0;
        if silent == self.gaze_silent {
            return;
        }
        self.gaze_silent = silent;
        if silent {
            let what = match self.on_gaze_silence {
                GazeSilenceAction::Pause => "the scan pauses (x, y and rotation held, force kept)",
                GazeSilenceAction::KeepTarget => "the scan goes on along the followed vessel",
            };
            tracing::warn!(
                "gaze silent: the operator's intention is unknown; {what} \
                 (robot.controller.on_gaze_silence)"
            );
        } else {
            tracing::info!("gaze back: the scan follows the operator's attention again");
        }
    }

    /// Puts `mask` in the loop's slot, counting each frame that ends here: a mask without a
    /// target, and a mask the loop never took from the slot.
    fn hand_over(&mut self, shared: &LoopShared, mask: Option<MaskInput>, gaze: GazePresence) {
        if mask.is_none() {
            self.latency.count_dropped(DropReason::NoTarget, 1);
        }
        if shared.publish_mask(mask, gaze).is_some() {
            let reason = if shared.commanding.load(Ordering::Relaxed) {
                DropReason::Superseded
            } else {
                DropReason::NotCommanding
            };
            self.latency.count_dropped(reason, 1);
        }
    }

    /// Adds what the loop counted since the last call to the frame account.
    fn count_loop_drops(&mut self, shared: &LoopShared) {
        let totals = [
            shared.masks_superseded.load(Ordering::Relaxed),
            shared.masks_not_commanding.load(Ordering::Relaxed),
        ];
        let reasons = [DropReason::Superseded, DropReason::NotCommanding];
        for ((total, counted), reason) in totals
            .into_iter()
            .zip(&mut self.loop_drops_counted)
            .zip(reasons)
        {
            self.latency.count_dropped(reason, total - *counted);
            *counted = total;
        }
    }

    /// Sleeps until a mask arrives or `timeout` passes.
    pub fn wait(&self, timeout: Duration) {
        self.masks.wait(timeout);
    }

    /// Takes every entry the loop queued.
    pub fn drain(&mut self, rx: &Receiver<Telemetry>) {
        while let Ok(entry) = rx.try_recv() {
            match entry {
                Telemetry::State(state) => {
                    if self.states.send(state).is_err() {
                        self.publish_errors += 1;
                    }
                    // A fresh controller is idle: that says nothing about an earlier scan.
                    if state.scan_state != ScanPhase::Idle.code()
                        && let Err(e) = self.recorder.note(&state, state.t_ns)
                    {
                        self.reporter.warn("scan record", e);
                    }
                }
                Telemetry::Cycle {
                    receive_to_send_ns,
                    period_ns,
                } => {
                    if receive_to_send_ns > 0 {
                        self.loop_stats.record_receive_to_send(receive_to_send_ns);
                    }
                    if period_ns > 0 {
                        self.loop_stats.record_period(period_ns);
                    }
                }
                Telemetry::FirstCommand { trace, sent_ns } => {
                    self.latency.record_trace(&trace, sent_ns);
                }
                Telemetry::FirstCondition {
                    condition,
                    error,
                    from,
                    robot_period_ms,
                } => {
                    let detail = match (error, from, robot_period_ms) {
                        (Some(e), _, _) => format!(": {e}"),
                        (None, Some(from), _) => format!(" (from {from})"),
                        (None, None, Some(ms)) => format!(
                            " (the robot sends every {ms} ms, robot.control.cycle_s is {} ms: \
                             the arm is kept where it is)",
                            self.cycle_ms
                        ),
                        (None, None, None) => String::new(),
                    };
                    tracing::warn!(
                        "FRI link: first {}{detail}; counted from now on",
                        condition.name()
                    );
                }
            }
        }
    }

    /// The closing lines: drops, errors and both tables.
    pub fn summary(&self, shared: &LoopShared, now_ns: u64) -> String {
        let pid = std::process::id();
        format!(
            "{NAME}: stopped; telemetry dropped {}, publish errors {}, mask errors {}\n{}",
            shared.telemetry_dropped.load(Ordering::Relaxed),
            self.publish_errors,
            self.mask_errors,
            format_table(&[
                self.loop_stats.snapshot("controller-loop", pid, now_ns),
                self.latency.snapshot(NAME, pid, now_ns),
            ])
        )
    }
}

/// Prints the link conditions and the other error counters when they grew (called about once
/// a second, so a flood of bad packets gives one line a second, not one per packet).
#[derive(Default)]
struct FaultReport {
    link_counts: [u64; LINK_CONDITION_SLOTS],
    socket_errors: u64,
    telemetry_dropped: u64,
}

impl FaultReport {
    fn report(&mut self, shared: &LoopShared) {
        let link_counts: [u64; LINK_CONDITION_SLOTS] =
            std::array::from_fn(|i| shared.link_counts[i].load(Ordering::Relaxed));
        let socket_errors = shared.socket_errors.load(Ordering::Relaxed);
        let telemetry_dropped = shared.telemetry_dropped.load(Ordering::Relaxed);
        if (link_counts, socket_errors, telemetry_dropped)
            != (self.link_counts, self.socket_errors, self.telemetry_dropped)
        {
            tracing::info!(
                "so far: FRI link conditions: {}; {socket_errors} socket errors, \
                 {telemetry_dropped} telemetry entries dropped",
                LinkConditionCounts::from_slots(link_counts).summary()
            );
            self.link_counts = link_counts;
            self.socket_errors = socket_errors;
            self.telemetry_dropped = telemetry_dropped;
        }
    }
}
