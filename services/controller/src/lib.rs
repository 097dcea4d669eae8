//! The controller service behind `russ-controller`: the FRI client, clocked by the robot.
//!
//! * [`FriLink`]: the client's UDP socket. It takes datagrams only from the configured robot
//!   address (others are dropped unread and counted), blocks (with a timeout) until a
//!   monitoring message arrives, then drains whatever else is queued into a batch.
//! * [`ControlCycle::on_datagrams`] takes a batch in arrival order: every datagram is decoded
//!   and classified (damaged, duplicate, reordered: counted), and only the newest fresh
//!   message runs the control law and is answered, so a client that was held up answers the
//!   robot's current state, not a backlog, and a datagram that overtook an older one is
//!   answered instead of the older one.
//! * [`ControlCycle`]: one FRI cycle, pure logic with time passed in: decode, session
//!   bookkeeping ([`ClientSession`]), the scan controller ([`Controller`], which re-seeds from
//!   the measured joints on every session change) on the newest vessel mask, and the command
//!   to send when a reply is due. It commands absolute joint positions and never reads the
//!   robot's interpolator position, so it works whatever overlay the robot application runs.
//!   No reply in IDLE or without a session state; in the commanding states a message without
//!   what the control law needs (measured joints; external torques while active) is a named
//!   [`LinkCondition`] on which it holds its last command. It also fills the [`RobotState`].
//! * [`LoopStats`]: the loop's own histograms (receive-to-send time, packet period and its
//!   deviation from the send period), published as a latency snapshot beside the trace rows.
//! * [`rt_loop`]: the 1 kHz thread, which owns the socket and the cycle and nothing else.
//! * [`telemetry`]: the telemetry thread that feeds it and publishes what it reports.
//!
//! Nothing on the per-cycle path allocates.

use hdrhistogram::Histogram;
use russ_core::clock::{Stage, Trace};
use russ_core::latency::{LatencyRow, LatencySnapshot, fixed_name};
use russ_core::messages::{
    GazePresence, LINK_CONDITION_SLOTS, Pose, RobotState, ScanRequest, VesselMaskHeader,
};
use russ_robot::config::GazeSilenceAction;
use russ_robot::control::{ControlParams, Controller, RobotMeasurement, ScanPhase, VisionInput};
use russ_robot::fri::{
    CommandData, CommandMessage, FriBuffer, FriError, Joints, MonitoringMessage, SessionState,
};
use russ_robot::link::{LinkCondition, LinkConditionCounts};
use russ_robot::session::{Arrival, ClientSession, MonitoringVerdict};
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

pub mod rt_loop;
pub mod scan_record;
pub mod service;
pub mod telemetry;

/// Bytes a receive can take: one more than an FRI message, so oversize is seen as such.
pub const RECEIVE_BUFFER_BYTES: usize = russ_robot::fri::FRI_MAX_MESSAGE_BYTES + 1;
type ReceiveBuffer = [u8; RECEIVE_BUFFER_BYTES];

/// Datagrams one receive keeps: a cycle late by this many periods keeps its newest ones
/// (the older arrivals beyond are dropped unread and counted as overflow).
pub const BATCH_DATAGRAMS: usize = 8;

/// The client end of the FRI link.
pub struct FriLink {
    socket: UdpSocket,
    /// The last receive's datagrams, a ring in arrival order from `first`.
    batch: [ReceiveBuffer; BATCH_DATAGRAMS],
    lengths: [usize; BATCH_DATAGRAMS],
    first: usize,
    count: usize,
    /// Where a datagram is read while the ring is full, before it is known to be the robot's.
    scratch: ReceiveBuffer,
    /// The robot controller's address: the only sender taken, and where replies go.
    robot: SocketAddr,
    /// Datagrams dropped unread because more than [`BATCH_DATAGRAMS`] were queued.
    overflow: u64,
    /// Datagrams from other senders, dropped unread.
    foreign: u64,
    /// The sender of the first foreign datagram, for the log.
    first_foreign: Option<SocketAddr>,
}

impl FriLink {
    /// Binds `address` (the robot sends its monitoring messages there) and takes datagrams
    /// from `robot` only.
    pub fn bind(address: SocketAddr, robot: SocketAddr) -> io::Result<Self> {
        let socket = UdpSocket::bind(address)?;
        socket.set_nonblocking(true)?;
        Ok(FriLink {
            socket,
            batch: [[0; RECEIVE_BUFFER_BYTES]; BATCH_DATAGRAMS],
            lengths: [0; BATCH_DATAGRAMS],
            first: 0,
            count: 0,
            scratch: [0; RECEIVE_BUFFER_BYTES],
            robot,
            overflow: 0,
            foreign: 0,
            first_foreign: None,
        })
    }

    pub fn local_address(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Waits up to `timeout_ms` for a datagram, then drains the queue; returns the robot's
    /// datagrams in arrival order (the newest [`BATCH_DATAGRAMS`] of them), empty on timeout
    /// or when only other senders spoke. Each buffer is one byte longer than an FRI message,
    /// so that a longer datagram (which the kernel cuts to the buffer) is refused by the
    /// decoder as oversize.
    pub fn receive_batch(&mut self, timeout_ms: i32) -> io::Result<Batch<'_>> {
        self.first = 0;
        self.count = 0;
        let mut poll_fd = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd for the duration of the call.
        let ready = unsafe { libc::poll(&mut poll_fd, 1, timeout_ms) };
        if ready < 0 {
            let error = io::Error::last_os_error();
            return if error.kind() == io::ErrorKind::Interrupted {
                Ok(Batch { link: self })
            } else {
                Err(error)
            };
        }
        if ready == 0 {
            return Ok(Batch { link: self });
        }
        loop {
            // A datagram lands in the slot after the last; with the ring full, in the scratch
            // buffer first, so that one from a stranger cannot overwrite the oldest kept.
            let full = self.count == BATCH_DATAGRAMS;
            let next = (self.first + self.count) % BATCH_DATAGRAMS;
            let buffer = if full {
                &mut self.scratch
            } else {
                &mut self.batch[next]
            };
            match self.socket.recv_from(buffer) {
                Ok((_, from)) if from != self.robot => {
                    self.foreign += 1;
                    self.first_foreign.get_or_insert(from);
                }
                Ok((len, _)) => {
                    if full {
                        // The oldest arrival gives way: `next` is its slot.
                        std::mem::swap(&mut self.batch[next], &mut self.scratch);
                        self.first = (self.first + 1) % BATCH_DATAGRAMS;
                        self.overflow += 1;
                    } else {
                        self.count += 1;
                    }
                    self.lengths[next] = len;
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                // ICMP errors from an earlier send (robot not up yet): nothing to read.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e),
            }
        }
        Ok(Batch { link: self })
    }

    /// Sends `bytes` to the robot.
    pub fn reply(&self, bytes: &[u8]) -> io::Result<()> {
        self.socket.send_to(bytes, self.robot).map(|_| ())
    }

    /// Datagrams dropped unread because more than [`BATCH_DATAGRAMS`] were queued.
    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    /// Datagrams from senders other than the robot, dropped unread.
    pub fn foreign(&self) -> u64 {
        self.foreign
    }

    /// The first sender other than the robot, if any spoke.
    pub fn first_foreign(&self) -> Option<SocketAddr> {
        self.first_foreign
    }
}

/// The datagrams of one receive, in arrival order.
pub struct Batch<'a> {
    link: &'a FriLink,
}

impl Batch<'_> {
    pub fn is_empty(&self) -> bool {
        self.link.count == 0
    }

    pub fn iter(&self) -> impl Iterator<Item = &[u8]> {
        let link = self.link;
        (0..link.count).map(move |k| {
            let slot = (link.first + k) % BATCH_DATAGRAMS;
            &link.batch[slot][..link.lengths[slot]]
        })
    }
}

/// The newest mask's content as the controller uses it, with its trace.
#[derive(Debug, Clone, Copy)]
pub struct MaskInput {
    pub vision: VisionInput,
    pub trace: Trace,
}

impl MaskInput {
    /// The controller's view of a mask header: `None` without a target vessel or with
    /// non-finite figures (the scan then holds as on stale vision).
    pub fn from_header(header: &VesselMaskHeader) -> Option<Self> {
        let lateral_mm = f64::from(header.target.centroid_mm[0]);
        let offset_mm = f64::from(header.confidence.d_c_mm);
        if header.target.found == 0 || !lateral_mm.is_finite() || !offset_mm.is_finite() {
            return None;
        }
        Some(MaskInput {
            vision: VisionInput {
                capture_ns: header.trace.capture_ns,
                lateral_error_m: lateral_mm * 1e-3,
                confidence_offset_m: offset_mm * 1e-3,
            },
            trace: header.trace,
        })
    }
}

/// What one cycle produced.
#[derive(Debug, Clone, Copy)]
pub struct CycleOutput {
    /// Bytes of the encoded command in the caller's buffer, when a reply is due.
    pub reply_len: Option<usize>,
    /// The robot state of this cycle, for telemetry.
    pub state: RobotState,
    /// The first command after this mask arrived goes out with this cycle (computed from it,
    /// or holding because it came later than the budget): its trace, with the controller
    /// stage stamped except for `done` (the caller stamps the send time).
    pub first_command_of: Option<Trace>,
}

/// Why a datagram gave no cycle at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CycleError {
    #[error("bad monitoring message: {0}")]
    Decode(#[from] FriError),
    #[error("monitoring message is a duplicate or older than the newest one")]
    NotFresh,
}

/// Counters of the cycle logic besides the link conditions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleCounters {
    /// Masks received (with or without a target).
    pub masks: u64,
    /// Cycles in a moving phase without fresh vision.
    pub vision_stale: u64,
    /// Cycles that held the last command for lack of usable measurements.
    pub holds: u64,
    /// Times the robot's session left COMMANDING_ACTIVE.
    pub session_drops: u64,
    /// Masks replaced by a newer one before a command came from them, while commanding.
    pub masks_superseded: u64,
    /// Masks replaced unused while the session was not commanding.
    pub masks_not_commanding: u64,
    /// Fresh monitoring messages not answered because a newer one came in the same receive.
    pub superseded: u64,
    /// Cycles of the scan phase paused because the operator's gaze was silent.
    pub gaze_silence_holds: u64,
}

/// One FRI cycle of the client: decode, session, controller, reply.
pub struct ControlCycle {
    session: ClientSession,
    controller: Controller,
    vision_max_age_ns: u64,
    mask: Option<MaskInput>,
    /// The newest mask has not yet produced a command.
    mask_unused: bool,
    /// The last fresh message ran the control law in COMMANDING_ACTIVE (a mask there is
    /// commanded at the next reply).
    commanding: bool,
    /// How far the scan a previous controller left interrupted had advanced, m, until
    /// [`ScanRequest::RESUME`] takes it.
    resumable_m: Option<f64>,
    /// The joint positions of the last reply, what a hold repeats.
    last_command: Option<Joints>,
    /// The newest measured joints and external torques seen, for telemetry.
    last_measured: Joints,
    last_torque: Joints,
    conditions: LinkConditionCounts,
    /// The decoding error of each condition's first occurrence, for the log.
    first_errors: [Option<FriError>; LINK_CONDITION_SLOTS],
    counters: CycleCounters,
    /// The newest mask's gaze presence.
    gaze: GazePresence,
    /// `robot.controller.on_gaze_silence = "pause"`.
    pause_in_gaze_silence: bool,
    /// The control law's cycle (`robot.control.cycle_s`), ms: the send period it may command.
    cycle_ms: f64,
    /// The first send period the robot announced that differed from `cycle_ms`.
    mismatched_period_ms: Option<u32>,
}

/// What one fresh message allows the controller to do.
enum CycleAction {
    /// No reply (IDLE, or no session state).
    Silent,
    /// Run the control law on these measurements.
    Control(RobotMeasurement),
    /// Outside commanding, measured joints but no torques: follow the session and re-seed.
    Observe(Joints, SessionState),
    /// Repeat the last command: what is needed is missing or not finite.
    Hold(LinkCondition),
}

impl ControlCycle {
    pub fn new(params: ControlParams) -> Self {
        ControlCycle {
            session: ClientSession::new(),
            cycle_ms: params.cycle_s * 1e3,
            mismatched_period_ms: None,
            vision_max_age_ns: (params.vision_max_age_ms * 1e6) as u64,
            controller: Controller::new(params),
            mask: None,
            mask_unused: false,
            commanding: false,
            resumable_m: None,
            gaze: GazePresence::default(),
            pause_in_gaze_silence: true,
            last_command: None,
            last_measured: [0.0; 7],
            last_torque: [0.0; 7],
            conditions: LinkConditionCounts::default(),
            first_errors: [None; LINK_CONDITION_SLOTS],
            counters: CycleCounters::default(),
        }
    }

    /// A new mask arrived (the newest one wins; one that gave no command yet is counted as
    /// dropped, superseded or not commanding).
    /// Pauses the scan while the gaze is silent, or goes on ([`GazeSilenceAction`]).
    pub fn with_gaze_silence(mut self, action: GazeSilenceAction) -> Self {
        self.pause_in_gaze_silence = action == GazeSilenceAction::Pause;
        self
    }

    /// The gaze presence of the newest mask.
    pub fn set_gaze(&mut self, gaze: GazePresence) {
        self.gaze = gaze;
    }

    pub fn set_mask(&mut self, mask: Option<MaskInput>) {
        if self.mask_unused {
            if self.commanding {
                self.counters.masks_superseded += 1;
            } else {
                self.counters.masks_not_commanding += 1;
            }
        }
        self.counters.masks += 1;
        self.mask = mask;
        self.mask_unused = mask.is_some();
    }

    /// Applies a scan request ([`ScanRequest::START`], [`ScanRequest::STOP`],
    /// [`ScanRequest::RESUME`]).
    pub fn request(&mut self, kind: u8) {
        match kind {
            ScanRequest::START => {
                // A new scan: the interrupted one is not resumed any more.
                self.resumable_m = None;
                // A finished scan can be started again.
                if self.controller.phase() == ScanPhase::Done {
                    self.controller.reset();
                }
                self.controller.start();
            }
            ScanRequest::STOP => self.controller.stop(),
            ScanRequest::RESUME => {
                if let Some(scanned_m) = self.resumable_m.take() {
                    self.controller.resume(scanned_m);
                }
            }
            _ => {}
        }
    }

    /// The scan a previous controller process left interrupted at `scanned_m`, for
    /// [`ScanRequest::RESUME`].
    pub fn set_resumable(&mut self, scanned_m: Option<f64>) {
        self.resumable_m = scanned_m;
    }

    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    pub fn session(&self) -> &ClientSession {
        &self.session
    }

    /// The last fresh message ran the control law in COMMANDING_ACTIVE.
    pub fn is_commanding(&self) -> bool {
        self.commanding
    }

    pub fn counters(&self) -> &CycleCounters {
        &self.counters
    }

    /// How often each link condition occurred (datagrams from other senders included, once
    /// the caller reported them with [`ControlCycle::set_foreign`]).
    pub fn conditions(&self) -> &LinkConditionCounts {
        &self.conditions
    }

    /// Takes the link's count of datagrams from other senders.
    pub fn set_foreign(&mut self, total: u64) {
        while self.conditions.get(LinkCondition::ForeignSender) < total {
            self.conditions.note(LinkCondition::ForeignSender);
        }
    }

    /// The decoding error behind the first occurrence of `condition`, if it has one.
    pub fn first_error(&self, condition: LinkCondition) -> Option<FriError> {
        self.first_errors[condition.index()]
    }

    /// Counts `condition`, keeping the error of its first occurrence.
    fn note(&mut self, condition: LinkCondition, error: Option<FriError>) {
        if self.conditions.note(condition) {
            self.first_errors[condition.index()] = error;
        }
    }

    /// Runs one cycle on the datagram `bytes` received at `received_ns`; writes the command
    /// into `out` when a reply is due. A refused or outdated datagram is counted under its
    /// condition (see [`ControlCycle::conditions`]) and returned as the error.
    pub fn on_datagram(
        &mut self,
        bytes: &[u8],
        received_ns: u64,
        out: &mut FriBuffer,
    ) -> Result<CycleOutput, CycleError> {
        self.on_datagrams(std::iter::once(bytes), received_ns, out)
    }

    /// Runs one cycle on the datagrams of one receive at `received_ns`, in arrival order:
    /// each is decoded and classified (and counted when refused or outdated), and the newest
    /// fresh one runs the control law and is answered; the fresh ones before it are counted
    /// as superseded. Without a fresh one, the last one's error is returned.
    pub fn on_datagrams<'b>(
        &mut self,
        datagrams: impl IntoIterator<Item = &'b [u8]>,
        received_ns: u64,
        out: &mut FriBuffer,
    ) -> Result<CycleOutput, CycleError> {
        let mut newest = Err(CycleError::NotFresh);
        for bytes in datagrams {
            let taken = self.take(bytes);
            if taken.is_ok() {
                if newest.is_ok() {
                    self.counters.superseded += 1;
                }
                newest = taken;
            } else if newest.is_err() {
                newest = taken;
            }
        }
        let (message, verdict) = newest?;
        self.act(&message, verdict, received_ns, out)
    }

    /// Decodes and classifies one datagram; a fresh monitoring message comes back with the
    /// session's verdict.
    fn take(&mut self, bytes: &[u8]) -> Result<(MonitoringMessage, MonitoringVerdict), CycleError> {
        let message = MonitoringMessage::decode(bytes).inspect_err(|e| {
            self.note(LinkCondition::of_error(e), Some(*e));
        })?;
        let verdict = self.session.on_monitoring(&message);
        match verdict.arrival {
            Arrival::Duplicate => {
                self.note(LinkCondition::Duplicate, None);
                return Err(CycleError::NotFresh);
            }
            Arrival::Reordered => {
                self.note(LinkCondition::Reordered, None);
                return Err(CycleError::NotFresh);
            }
            Arrival::NewSession => {
                self.note(LinkCondition::RobotSessionRestart, None);
                // The old session's command says nothing about where the new one stands: a hold
                // before the law's first command in it sends no joint positions (the robot
                // keeps its own) instead of stepping the arm back there.
                self.last_command = None;
            }
            Arrival::Fresh { .. } => {}
        }
        if verdict
            .session_change
            .is_some_and(|c| c.from == SessionState::CommandingActive)
        {
            self.counters.session_drops += 1;
        }
        if let Some(q) = message.measured_joint_position_rad() {
            self.last_measured = *q;
        }
        if let Some(tau) = message.external_torque_nm() {
            self.last_torque = *tau;
        }
        Ok((message, verdict))
    }

    /// The control law on the fresh `message` and, when one is due, the reply in `out`.
    fn act(
        &mut self,
        message: &MonitoringMessage,
        verdict: MonitoringVerdict,
        received_ns: u64,
        out: &mut FriBuffer,
    ) -> Result<CycleOutput, CycleError> {
        let action = match Self::action(message) {
            // Each step of the law and of its guards is sized for one cycle: on a robot that
            // sends at another period they would be as many times too fast (or too slow) as the
            // periods differ, so the arm is only kept where it is.
            CycleAction::Control(measured) if let Some(ms) = self.differing_period(message) => {
                self.mismatched_period_ms.get_or_insert(ms);
                self.note(LinkCondition::SendPeriodMismatch, None);
                CycleAction::Observe(measured.joint_position_rad, measured.session_state)
            }
            action => action,
        };
        let paused = self.pause_in_gaze_silence
            && self.gaze.silent != 0
            && self.controller.phase() == ScanPhase::Scan;
        if paused {
            self.counters.gaze_silence_holds += 1;
        }
        // Paused, the scan holds as on stale vision: x, y and the rotation, the force kept.
        let vision = self.mask.as_ref().map(|m| &m.vision).filter(|_| !paused);
        let fresh_vision = vision
            .is_some_and(|v| received_ns.saturating_sub(v.capture_ns) <= self.vision_max_age_ns);
        let command = match action {
            CycleAction::Silent => None,
            CycleAction::Control(measured) => {
                if !fresh_vision && self.controller.phase() == ScanPhase::Scan {
                    self.counters.vision_stale += 1;
                }
                // The controller re-seeds from `measured` itself when the session changed.
                match self.controller.step(&measured, vision, received_ns) {
                    Ok(command) => Some(command),
                    Err(_) => self.hold(LinkCondition::NonFiniteMeasurement),
                }
            }
            CycleAction::Observe(q, state) => match self.controller.observe(&q, state) {
                Ok(command) => Some(command),
                Err(_) => self.hold(LinkCondition::NonFiniteMeasurement),
            },
            CycleAction::Hold(condition) => self.hold(condition),
        };
        if message.connection_info.is_none() {
            self.note(LinkCondition::NoConnectionInfo, None);
        }

        let active = message.session_state() == Some(SessionState::CommandingActive);
        self.commanding = active && matches!(action, CycleAction::Control(_));
        let mut first_command_of = None;
        let reply_len = if verdict.reply_due {
            let reply = CommandMessage {
                header: self.session.next_command_header(),
                command_data: Some(CommandData {
                    joint_position_rad: command,
                    cartesian_wrench_feed_forward: None,
                    joint_torque_nm: None,
                }),
            };
            let len = reply.encode(out)?;
            if command.is_some() {
                self.last_command = command;
            }
            // A mask older than the budget is traced too: its latency counts as a budget miss
            // instead of vanishing from the histogram (the command then holds x, y and the
            // rotation, which is the system's answer to it).
            if active
                && self.mask_unused
                && matches!(action, CycleAction::Control(_))
                && let Some(mask) = &self.mask
            {
                let mut trace = mask.trace;
                trace.set_received(Stage::Controller, received_ns);
                first_command_of = Some(trace);
                self.mask_unused = false;
            }
            Some(len)
        } else {
            None
        };

        let state = self.robot_state(message, received_ns, command);
        Ok(CycleOutput {
            reply_len,
            state,
            first_command_of,
        })
    }

    /// What a fresh message allows: no reply in IDLE or without connectionInfo; the control
    /// law when the state's needs are met; otherwise a hold under the missing item's name.
    fn action(message: &MonitoringMessage) -> CycleAction {
        let Some(state) = message.session_state() else {
            return CycleAction::Silent;
        };
        let q = message.measured_joint_position_rad();
        let torque = message.external_torque_nm();
        match (state, q, torque) {
            (SessionState::Idle, _, _) => CycleAction::Silent,
            (_, Some(q), Some(torque)) => CycleAction::Control(RobotMeasurement {
                joint_position_rad: *q,
                external_torque_nm: *torque,
                session_state: state,
            }),
            (SessionState::CommandingWait | SessionState::CommandingActive, None, _) => {
                CycleAction::Hold(LinkCondition::NoMeasuredJoints)
            }
            (SessionState::CommandingActive, Some(_), None) => {
                CycleAction::Hold(LinkCondition::NoExternalTorque)
            }
            (_, Some(q), None) => CycleAction::Observe(*q, state),
            // Monitoring without joints: nothing is followed, repeat what was sent.
            (_, None, _) => CycleAction::Hold(LinkCondition::NoMeasuredJoints),
        }
    }

    /// The send period the robot announces, ms, where it is not the control cycle (one it
    /// does not announce is taken as the configured one).
    fn differing_period(&self, message: &MonitoringMessage) -> Option<u32> {
        message
            .connection_info
            .and_then(|c| c.send_period_ms)
            .filter(|&ms| (f64::from(ms) - self.cycle_ms).abs() > 1e-6)
    }

    /// The first send period the robot announced that was not the control cycle, ms.
    pub fn mismatched_period_ms(&self) -> Option<u32> {
        self.mismatched_period_ms
    }

    /// Repeats the last command under `condition` (nothing before the first one).
    fn hold(&mut self, condition: LinkCondition) -> Option<Joints> {
        self.counters.holds += 1;
        self.note(condition, None);
        self.last_command
    }

    fn robot_state(
        &self,
        message: &MonitoringMessage,
        received_ns: u64,
        command: Option<Joints>,
    ) -> RobotState {
        let counters = self.controller.counters();
        let measured = self.last_measured;
        RobotState {
            t_ns: received_ns,
            fri_sequence: message.header.sequence_counter,
            session_state: self.session.session_state().to_wire() as u8,
            quality: self.session.quality().to_wire() as u8,
            safety_state: message
                .safety_state()
                .map_or(u8::MAX, |s| s.to_wire() as u8),
            scan_state: self.controller.phase().code(),
            measured_q_rad: measured,
            commanded_q_rad: command.or(self.last_command).unwrap_or(measured),
            external_torque_nm: self.last_torque,
            probe_pose: Pose::from(&self.controller.kinematics().tip_pose(&measured)),
            force_z_n: self.controller.contact_force_n(),
            force_setpoint_n: self.controller.force_setpoint_n(),
            scanned_m: self.controller.scanned_m(),
            vision_age_ns: self.mask.as_ref().map_or(u64::MAX, |m| {
                received_ns.saturating_sub(m.vision.capture_ns)
            }),
            gaze_silent_for_ns: self.gaze.silent_for_ns,
            gaze_silent: self.gaze.silent,
            lost_packets: self.session.counters().lost,
            guard_interventions: counters.velocity_clamps
                + counters.position_limit_clamps
                + counters.workspace_clamps
                + counters.force_ceiling_retracts,
        }
    }
}

/// Longest value the loop histograms hold, ns (a stalled loop clamps here).
const LOOP_MAX_NS: u64 = 10_000_000_000;

/// The 1 kHz loop's own timing: receive-to-send time of every cycle and the packet period.
pub struct LoopStats {
    nominal_period_ns: u64,
    receive_to_send: Histogram<u64>,
    period: Histogram<u64>,
    /// `|period - nominal|`.
    jitter: Histogram<u64>,
}

impl LoopStats {
    pub fn new(nominal_period_ns: u64) -> Self {
        let histogram =
            || Histogram::new_with_bounds(1, LOOP_MAX_NS, 3).expect("constant histogram bounds");
        LoopStats {
            nominal_period_ns,
            receive_to_send: histogram(),
            period: histogram(),
            jitter: histogram(),
        }
    }

    pub fn record_receive_to_send(&mut self, ns: u64) {
        self.receive_to_send.saturating_record(ns.max(1));
    }

    /// Records the time between two consecutive monitoring messages (no loss between them).
    pub fn record_period(&mut self, ns: u64) {
        self.period.saturating_record(ns.max(1));
        self.jitter
            .saturating_record(ns.abs_diff(self.nominal_period_ns).max(1));
    }

    fn row(name: &str, h: &Histogram<u64>) -> LatencyRow {
        LatencyRow::from_histogram(name, h, 0)
    }

    /// The three rows as a latency snapshot of `process`.
    pub fn snapshot(&self, process: &str, pid: u32, t_ns: u64) -> LatencySnapshot {
        let mut snapshot = LatencySnapshot {
            process: fixed_name(process),
            pid,
            t_ns,
            budget_ns: self.nominal_period_ns,
            ..LatencySnapshot::default()
        };
        let rows = [
            Self::row("fri recv->send", &self.receive_to_send),
            Self::row("fri period", &self.period),
            Self::row("fri period jitter", &self.jitter),
        ];
        snapshot.n_rows = rows.len() as u32;
        snapshot.rows[..rows.len()].copy_from_slice(&rows);
        snapshot
    }
}

/// What the 1 kHz thread hands to the telemetry thread (by value, through a bounded queue).
#[derive(Debug, Clone, Copy)]
pub enum Telemetry {
    State(RobotState),
    /// Receive-to-send time of the cycle (0 when no reply was due), and the period since the
    /// previous monitoring message (0 when a message was lost in between).
    Cycle {
        receive_to_send_ns: u64,
        period_ns: u64,
    },
    /// A mask's first command went out at `sent_ns`.
    FirstCommand {
        trace: Trace,
        sent_ns: u64,
    },
    /// A link condition occurred for the first time: the decoding error behind it, the
    /// sender of a foreign datagram, or the send period the robot announced.
    FirstCondition {
        condition: LinkCondition,
        error: Option<FriError>,
        from: Option<SocketAddr>,
        robot_period_ms: Option<u32>,
    },
}

#[cfg(test)]
mod tests;
