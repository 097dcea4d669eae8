//! The controller service behind `russ-controller`: the FRI client, clocked by the robot.
//!
//! * [`FriLink`]: the client's UDP socket. It blocks (with a timeout) until a monitoring message
//!   arrives, then drains whatever else is queued and keeps only the newest datagram, so a
//!   client that was held up answers the robot's current state, not a backlog.
//! * [`ControlCycle`]: one FRI cycle, pure logic with time passed in: decode, session
//!   bookkeeping ([`ClientSession`]), the scan controller ([`Controller`], which re-seeds from
//!   the measured joints on every session change) on the newest vessel mask, and the command
//!   to send when a reply is due. It also fills the [`RobotState`] for telemetry.
//! * [`LoopStats`]: the loop's own histograms (receive-to-send time, packet period and its
//!   deviation from the send period), published as a latency snapshot beside the trace rows.
//! * [`realtime`]: SCHED_FIFO and mlockall for the 1 kHz thread, where permitted.
//!
//! Nothing on the per-cycle path allocates.

use hdrhistogram::Histogram;
use russ_core::clock::{Stage, Trace};
use russ_core::latency::{LatencyRow, LatencySnapshot, fixed_name};
use russ_core::messages::{Pose, RobotState, VesselMaskHeader};
use russ_robot::control::{
    ControlError, ControlParams, Controller, RobotMeasurement, ScanPhase, VisionInput,
};
use russ_robot::fri::{
    CommandData, CommandMessage, FriBuffer, FriError, MonitoringMessage, SessionState,
};
use russ_robot::session::{Arrival, ClientSession};
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

pub mod realtime;

/// A scan request as the telemetry thread hands it to the 1 kHz thread (`ScanRequest::kind`).
pub const SCAN_REQUEST_NONE: u8 = 0;
pub const SCAN_REQUEST_START: u8 = 1;
pub const SCAN_REQUEST_STOP: u8 = 2;

/// The client end of the FRI link.
pub struct FriLink {
    socket: UdpSocket,
    /// The newest datagram of the last receive.
    newest: FriBuffer,
    newest_len: usize,
    /// Where a drained datagram is read before it becomes the newest.
    scratch: FriBuffer,
    robot: Option<SocketAddr>,
    /// Older datagrams dropped because a newer one was queued behind them.
    skipped: u64,
}

impl FriLink {
    /// Binds `address` (the robot sends its monitoring messages there).
    pub fn bind(address: SocketAddr) -> io::Result<Self> {
        let socket = UdpSocket::bind(address)?;
        socket.set_nonblocking(true)?;
        Ok(FriLink {
            socket,
            newest: [0; russ_robot::fri::FRI_MAX_MESSAGE_BYTES],
            newest_len: 0,
            scratch: [0; russ_robot::fri::FRI_MAX_MESSAGE_BYTES],
            robot: None,
            skipped: 0,
        })
    }

    pub fn local_address(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Waits up to `timeout_ms` for a datagram, then drains the queue; returns the newest
    /// datagram, or `None` on timeout. Datagrams longer than a FRI message are cut to the
    /// buffer and then refused by the decoder.
    pub fn receive_newest(&mut self, timeout_ms: i32) -> io::Result<Option<&[u8]>> {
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
                Ok(None)
            } else {
                Err(error)
            };
        }
        if ready == 0 {
            return Ok(None);
        }
        let mut got = false;
        loop {
            match self.socket.recv_from(&mut self.scratch) {
                Ok((len, from)) => {
                    if got {
                        self.skipped += 1;
                    }
                    std::mem::swap(&mut self.newest, &mut self.scratch);
                    self.newest_len = len;
                    self.robot = Some(from);
                    got = true;
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                // ICMP errors from an earlier send (robot not up yet): nothing to read.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e),
            }
        }
        Ok(got.then(|| &self.newest[..self.newest_len]))
    }

    /// Sends `bytes` to the sender of the newest monitoring message (FRI replies go there).
    pub fn reply(&self, bytes: &[u8]) -> io::Result<()> {
        match self.robot {
            Some(robot) => self.socket.send_to(bytes, robot).map(|_| ()),
            None => Err(io::Error::new(
                io::ErrorKind::NotConnected,
                "no monitoring message received yet",
            )),
        }
    }

    /// Datagrams dropped in favour of a newer one.
    pub fn skipped(&self) -> u64 {
        self.skipped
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
    /// The first command computed from this mask goes out with this cycle: its trace, with
    /// the controller stage stamped except for `done` (the caller stamps the send time).
    pub first_command_of: Option<Trace>,
}

/// Why a datagram gave no command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CycleError {
    #[error("bad monitoring message: {0}")]
    Decode(#[from] FriError),
    #[error("{0}")]
    Control(#[from] ControlError),
    #[error("monitoring message is a duplicate or older than the newest one")]
    NotFresh,
}

/// Counters of the cycle logic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleCounters {
    pub decode_errors: u64,
    pub control_errors: u64,
    pub stale_datagrams: u64,
    /// Masks received (with or without a target).
    pub masks: u64,
    /// Cycles in a moving phase without fresh vision.
    pub vision_stale: u64,
}

/// One FRI cycle of the client: decode, session, controller, reply.
pub struct ControlCycle {
    session: ClientSession,
    controller: Controller,
    params_budget_ns: u64,
    mask: Option<MaskInput>,
    /// The newest mask has not yet produced a command.
    mask_unused: bool,
    counters: CycleCounters,
}

impl ControlCycle {
    pub fn new(params: ControlParams) -> Self {
        ControlCycle {
            session: ClientSession::new(),
            params_budget_ns: (params.vision_budget_ms * 1e6) as u64,
            controller: Controller::new(params),
            mask: None,
            mask_unused: false,
            counters: CycleCounters::default(),
        }
    }

    /// A new mask arrived (the newest one wins).
    pub fn set_mask(&mut self, mask: Option<MaskInput>) {
        self.counters.masks += 1;
        self.mask = mask;
        self.mask_unused = mask.is_some();
    }

    /// Applies a scan request ([`SCAN_REQUEST_START`] / [`SCAN_REQUEST_STOP`]).
    pub fn request(&mut self, kind: u8) {
        match kind {
            SCAN_REQUEST_START => {
                // A finished scan can be started again.
                if self.controller.phase() == ScanPhase::Done {
                    self.controller.reset();
                }
                self.controller.start();
            }
            SCAN_REQUEST_STOP => self.controller.stop(),
            _ => {}
        }
    }

    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    pub fn session(&self) -> &ClientSession {
        &self.session
    }

    pub fn counters(&self) -> &CycleCounters {
        &self.counters
    }

    /// Runs one cycle on the datagram `bytes` received at `received_ns`; writes the command
    /// into `out` when a reply is due.
    pub fn on_datagram(
        &mut self,
        bytes: &[u8],
        received_ns: u64,
        out: &mut FriBuffer,
    ) -> Result<CycleOutput, CycleError> {
        let message = MonitoringMessage::decode(bytes).inspect_err(|_| {
            self.counters.decode_errors += 1;
        })?;
        let verdict = self.session.on_monitoring(&message);
        if !matches!(verdict.arrival, Arrival::Fresh { .. }) {
            self.counters.stale_datagrams += 1;
            return Err(CycleError::NotFresh);
        }
        let measured = RobotMeasurement {
            joint_position_rad: message.monitor_data.measured_joint_position_rad,
            external_torque_nm: message.monitor_data.external_torque_nm,
            session_state: message.connection_info.session_state,
        };
        let vision = self.mask.as_ref().map(|m| &m.vision);
        let fresh_vision = vision
            .is_some_and(|v| received_ns.saturating_sub(v.capture_ns) <= self.params_budget_ns);
        let phase = self.controller.phase();
        if !fresh_vision && phase == ScanPhase::Scan {
            self.counters.vision_stale += 1;
        }
        // The controller re-seeds from `measured` itself when the session state changed.
        let command = self
            .controller
            .step(&measured, vision, received_ns)
            .inspect_err(|_| self.counters.control_errors += 1)?;

        let active = measured.session_state == SessionState::CommandingActive;
        let mut first_command_of = None;
        let reply_len = if verdict.reply_due {
            let reply = CommandMessage {
                header: self.session.next_command_header(),
                command_data: CommandData {
                    joint_position_rad: command,
                    cartesian_wrench_feed_forward: None,
                    joint_torque_nm: None,
                },
            };
            let len = reply.encode(out)?;
            if active
                && fresh_vision
                && self.mask_unused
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

        let counters = self.controller.counters();
        let state = RobotState {
            t_ns: received_ns,
            fri_sequence: message.header.sequence_counter,
            session_state: message.connection_info.session_state.to_wire() as u8,
            quality: message.connection_info.quality.to_wire() as u8,
            safety_state: message.robot_info.safety_state.to_wire() as u8,
            scan_state: self.controller.phase().code(),
            measured_q_rad: measured.joint_position_rad,
            commanded_q_rad: command,
            external_torque_nm: measured.external_torque_nm,
            probe_pose: Pose::from(
                &self
                    .controller
                    .kinematics()
                    .tip_pose(&measured.joint_position_rad),
            ),
            force_z_n: self.controller.contact_force_n(),
            force_setpoint_n: self.controller.force_setpoint_n(),
            vision_age_ns: self.mask.as_ref().map_or(u64::MAX, |m| {
                received_ns.saturating_sub(m.vision.capture_ns)
            }),
            lost_packets: self.session.counters().lost,
            guard_interventions: counters.velocity_clamps
                + counters.position_limit_clamps
                + counters.workspace_clamps
                + counters.force_ceiling_retracts,
        };
        Ok(CycleOutput {
            reply_len,
            state,
            first_command_of,
        })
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
}

#[cfg(test)]
mod tests;
