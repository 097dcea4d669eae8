//! The simulated robot behind `russ-robot-sim`: the robot side of an FRI session, a
//! position-controlled LBR iiwa 7 R800 and the probe's contact with the arm phantom.
//!
//! [`RobotSim`] is pure logic with time passed in; the binary only moves bytes between it and
//! a UDP socket and publishes [`ProbeTruth`]. Each send period the simulator
//!
//! 1. runs the robot application: in MONITORING_READY it starts its motion with the FRI
//!    overlay (after a delay, or when the operator says so), which asks for commanding; the
//!    motion is a position hold, so the interpolator position (`ipoData.jointPosition`) stays
//!    where the arm was when the overlay started;
//! 2. advances every joint's position loop (critically damped second order toward the
//!    commanded position, speed limited by the joint velocity limit): the client's command
//!    while COMMANDING_ACTIVE (POSITION mode: `commanded = client command`, absolute, as on
//!    the real robot), the interpolator position otherwise;
//! 3. evaluates the contact of the probe face with the phantom (`russ_sim::ContactModel`) at
//!    the probe tip pose (forward kinematics + tool, phantom placed in the base frame by
//!    config) and turns the wrench into external joint torques `tau = J^T w`;
//! 4. ticks its [`RobotSession`] and fills a monitoring message with the fields the real
//!    robot sends in that state: no interpolator data while monitoring, no tracking
//!    performance while waiting for commands.
//!
//! A command is applied only when the session says so (COMMANDING_ACTIVE, reply on time). A
//! command that leaves a joint's position range, or steps faster than its velocity limit,
//! triggers a latched safety stop: the arm brakes where it is, the drives go off and the
//! session closes, as on the real robot, until an operator acknowledges it
//! ([`RobotSim::request`] with `RobotAppRequest::ACKNOWLEDGE`).

pub mod arrival;
pub mod service;

use nalgebra::{Isometry3, Vector3, Vector6};
use russ_core::messages::{Pose, ProbeTruth, RobotAppRequest};
use russ_robot::config::{OverlayStart, RobotSection};
use russ_robot::fri::{
    ClientCommandMode, CommandMessage, ControlMode, DriveState, FriError, IpoData, JOINTS,
    MonitorData, MonitoringMessage, OperationMode, OverlayType, RobotInfo, SafetyState,
    SessionState, TimeStamp,
};
use russ_robot::kinematics::{
    JOINT_POSITION_LIMITS_RAD, JOINT_VELOCITY_LIMITS_RAD_S, JointArray, Kinematics,
};
use russ_robot::link::{LinkCondition, LinkConditionCounts};
use russ_robot::session::{RobotCounters, RobotSession, SessionChange};
use russ_sim::SimSection;
use russ_sim::{ContactModel, ContactState, Phantom, SimError, Twist};

russ_service::sections! {
    /// The sections robot-sim reads: the robot (link, session, its own `[robot.sim]`) and the
    /// phantom it presses the probe into.
    pub struct RobotSimConfig {
        robot: RobotSection,
        sim: SimSection,
    }
}

/// Why the simulator could not be built from the config.
#[derive(Debug, thiserror::Error)]
pub enum RobotSimError {
    #[error("robot-sim: the phantom or contact model in [sim] is invalid: {0}")]
    Sim(#[from] SimError),
}

/// Why the arm went to a safety stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopReason {
    /// A commanded joint position outside the joint's range, rad.
    PositionLimit { joint: usize, command_rad: f64 },
    /// A command step faster than the allowed fraction of the joint's velocity limit.
    VelocityLimit {
        joint: usize,
        step_rad: f64,
        allowed_rad: f64,
    },
    /// A command with a non-finite joint value.
    NonFinite { joint: usize },
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            StopReason::PositionLimit { joint, command_rad } => write!(
                f,
                "joint {} commanded to {:.4} rad, beyond its limit of {:.4} rad",
                joint + 1,
                command_rad,
                JOINT_POSITION_LIMITS_RAD[joint]
            ),
            StopReason::VelocityLimit {
                joint,
                step_rad,
                allowed_rad,
            } => write!(
                f,
                "joint {} command stepped {:.5} rad in one cycle, more than the {:.5} rad its velocity limit allows",
                joint + 1,
                step_rad,
                allowed_rad
            ),
            StopReason::NonFinite { joint } => {
                write!(f, "joint {} command is not a finite number", joint + 1)
            }
        }
    }
}

/// What happened to one received command datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandOutcome {
    /// The arm follows the new command.
    Applied,
    /// Valid, but not applied (session not active, the reply was late or unexpected, or it
    /// carried no joint positions).
    Ignored,
    /// The command broke a limit: the arm stopped and the session closed (IDLE).
    SafetyStop(StopReason),
}

/// Tracking error at which the reported tracking performance reaches 0, rad.
const TRACKING_ERROR_FOR_ZERO_PERFORMANCE_RAD: f64 = 0.05;

/// Largest command step seen, relative to the velocity limit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepRecord {
    /// Largest `|step| / (v_max dt)` over joints and applied commands (1.0 = at the limit).
    pub ratio: f64,
    /// The step of that joint, rad.
    pub step_rad: f64,
    /// The joint (0-based).
    pub joint: usize,
}

/// A position-controlled joint set: each joint follows its command through a critically
/// damped second-order loop with time constant `tau`, its speed capped at the joint's limit.
#[derive(Debug, Clone)]
pub struct ArmDynamics {
    position_rad: JointArray,
    velocity_rad_s: JointArray,
    command_rad: JointArray,
    natural_frequency_rad_s: f64,
}

impl ArmDynamics {
    /// At rest at `home`, holding it.
    pub fn new(home: &JointArray, time_constant_s: f64) -> Self {
        ArmDynamics {
            position_rad: *home,
            velocity_rad_s: [0.0; JOINTS],
            command_rad: *home,
            natural_frequency_rad_s: 1.0 / time_constant_s,
        }
    }

    pub fn position_rad(&self) -> &JointArray {
        &self.position_rad
    }

    pub fn velocity_rad_s(&self) -> &JointArray {
        &self.velocity_rad_s
    }

    pub fn command_rad(&self) -> &JointArray {
        &self.command_rad
    }

    pub fn set_command(&mut self, command: &JointArray) {
        self.command_rad = *command;
    }

    /// Brakes: stops where the arm is now and holds that position.
    pub fn brake(&mut self) {
        self.velocity_rad_s = [0.0; JOINTS];
        self.command_rad = self.position_rad;
    }

    /// Advances by `dt_s` (semi-implicit Euler, sub-stepped to stay well inside the
    /// stability bound of the loop's natural frequency).
    pub fn advance(&mut self, dt_s: f64) {
        let w = self.natural_frequency_rad_s;
        let substeps = ((dt_s * w / 0.05).ceil() as usize).max(1);
        let h = dt_s / substeps as f64;
        for _ in 0..substeps {
            for i in 0..JOINTS {
                let error = self.command_rad[i] - self.position_rad[i];
                let accel = w * w * error - 2.0 * w * self.velocity_rad_s[i];
                let v_max = JOINT_VELOCITY_LIMITS_RAD_S[i];
                self.velocity_rad_s[i] = (self.velocity_rad_s[i] + accel * h).clamp(-v_max, v_max);
                let limit = JOINT_POSITION_LIMITS_RAD[i];
                let next = self.position_rad[i] + self.velocity_rad_s[i] * h;
                if next.abs() > limit {
                    self.velocity_rad_s[i] = 0.0;
                }
                self.position_rad[i] = next.clamp(-limit, limit);
            }
        }
    }
}

/// The simulated robot: session, arm and contact.
pub struct RobotSim {
    session: RobotSession,
    arm: ArmDynamics,
    kinematics: Kinematics,
    contact_model: ContactModel,
    phantom: Phantom,
    /// Phantom frame -> robot base frame.
    phantom_in_base: Isometry3<f64>,
    period_s: f64,
    max_command_speed_fraction: f64,
    safety: SafetyState,
    stop_reason: Option<StopReason>,
    external_torque_nm: JointArray,
    contact: ContactState,
    /// Probe tip pose in the phantom frame, as of the last period.
    tip_in_phantom: Isometry3<f64>,
    max_step: StepRecord,
    applied_commands: u64,
    /// The robot application's interpolator position (its own motion), rad.
    ipo_rad: JointArray,
    application: Application,
    conditions: LinkConditionCounts,
    /// Times the session left COMMANDING_ACTIVE (link quality, operator or safety stop).
    session_drops: u64,
}

/// The robot application around the FRI session (a Sunrise program that opens the session
/// and runs a position hold with the FRI overlay).
#[derive(Debug, Clone)]
struct Application {
    start: OverlayStart,
    start_delay_ns: u64,
    restart_after_drop: bool,
    /// The overlay motion runs (commanding requested).
    overlay_running: bool,
    /// An `auto` start is pending (cleared when the operator stops the overlay).
    auto_start: bool,
    /// The operator asked for a start.
    start_requested: bool,
    /// Since when the session is MONITORING_READY without the overlay, ns.
    ready_since_ns: Option<u64>,
}

impl RobotSim {
    /// The simulator of `config` (`[robot]` and `[sim]`), arm at home, session open
    /// (MONITORING_WAIT) and the robot application about to start its overlay motion as
    /// `[robot.sim]` says.
    pub fn new(config: &RobotSimConfig) -> Result<Self, RobotSimError> {
        let robot = &config.robot;
        let phantom = Phantom::new(&config.sim.phantom)?;
        let contact_model = ContactModel::new(&config.sim.probe, &config.sim.contact)?;
        let mut session = RobotSession::new(robot.session.clone());
        session.open();
        let mut sim = RobotSim {
            session,
            arm: ArmDynamics::new(&robot.sim.home_joint_rad, robot.sim.joint_time_constant_s),
            // The controller's tool: both sides must agree where the probe tip is.
            kinematics: Kinematics::new(&robot.control.tool),
            contact_model,
            phantom,
            phantom_in_base: robot.sim.phantom_in_base(),
            period_s: f64::from(robot.session.send_period_ms) * 1e-3,
            max_command_speed_fraction: robot.sim.max_command_speed_fraction,
            safety: SafetyState::Normal,
            stop_reason: None,
            external_torque_nm: [0.0; JOINTS],
            contact: ContactState::default(),
            tip_in_phantom: Isometry3::identity(),
            max_step: StepRecord::default(),
            applied_commands: 0,
            ipo_rad: robot.sim.home_joint_rad,
            application: Application {
                start: robot.sim.overlay_start,
                start_delay_ns: robot.sim.overlay_start_delay_ms * 1_000_000,
                restart_after_drop: robot.sim.overlay_restart_after_drop,
                overlay_running: false,
                auto_start: robot.sim.overlay_start == OverlayStart::Auto,
                start_requested: false,
                ready_since_ns: None,
            },
            conditions: LinkConditionCounts::default(),
            session_drops: 0,
        };
        sim.update_contact();
        Ok(sim)
    }

    /// The send period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// One send period at `now_ns`: runs the robot application, advances the arm, updates
    /// the contact and returns the monitoring message to send, with the session change it
    /// brought, if any.
    pub fn tick(&mut self, now_ns: u64) -> (MonitoringMessage, Option<SessionChange>) {
        self.run_application(now_ns);
        if self.session.state() != SessionState::CommandingActive {
            // The robot application's own motion holds the arm.
            self.arm.set_command(&self.ipo_rad);
        }
        self.arm.advance(self.period_s);
        self.update_contact();
        let tick = self.session.tick(now_ns);
        if let Some(change) = tick.session_change {
            self.on_session_change(change);
        }
        let state = tick.connection_info.session_state;
        let drive = if self.safety == SafetyState::Normal {
            DriveState::Active
        } else {
            DriveState::Off
        };
        let commanding = matches!(
            state,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        let message = MonitoringMessage {
            header: tick.header,
            robot_info: Some(RobotInfo {
                safety_state: Some(self.safety),
                drive_state: Some([drive; JOINTS]),
                operation_mode: Some(OperationMode::Automatic),
                control_mode: Some(ControlMode::Position),
            }),
            monitor_data: Some(MonitorData {
                measured_joint_position_rad: Some(*self.arm.position_rad()),
                // No gravity or inertia model: the only torque the joints feel is the
                // contact's.
                measured_torque_nm: Some(self.external_torque_nm),
                commanded_joint_position_rad: Some(*self.arm.command_rad()),
                commanded_torque_nm: Some([0.0; JOINTS]),
                external_torque_nm: Some(self.external_torque_nm),
                timestamp: Some(TimeStamp {
                    sec: (now_ns / 1_000_000_000) as u32,
                    nanosec: (now_ns % 1_000_000_000) as u32,
                }),
            }),
            connection_info: Some(tick.connection_info),
            // The robot sends its interpolator only while commanding (KUKA's client reads it
            // only then), and grades tracking only while active.
            ipo_data: commanding.then(|| IpoData {
                joint_position_rad: Some(self.ipo_rad),
                client_command_mode: Some(ClientCommandMode::Position),
                overlay_type: Some(OverlayType::Joint),
                tracking_performance: (state == SessionState::CommandingActive)
                    .then(|| self.tracking_performance()),
            }),
        };
        (message, tick.session_change)
    }

    /// 1 when every joint is where it is commanded, falling linearly to 0 at
    /// [`TRACKING_ERROR_FOR_ZERO_PERFORMANCE_RAD`] of the worst joint's error.
    fn tracking_performance(&self) -> f64 {
        let worst = self
            .arm
            .command_rad()
            .iter()
            .zip(self.arm.position_rad())
            .map(|(c, q)| (c - q).abs())
            .fold(0.0, f64::max);
        (1.0 - worst / TRACKING_ERROR_FOR_ZERO_PERFORMANCE_RAD).clamp(0.0, 1.0)
    }

    /// The robot application's step: starts the overlay motion in MONITORING_READY when it
    /// is due.
    fn run_application(&mut self, now_ns: u64) {
        let app = &mut self.application;
        if self.safety != SafetyState::Normal || app.overlay_running {
            return;
        }
        if self.session.state() != SessionState::MonitoringReady {
            app.ready_since_ns = None;
            return;
        }
        let since = *app.ready_since_ns.get_or_insert(now_ns);
        let due = app.auto_start && now_ns.saturating_sub(since) >= app.start_delay_ns;
        if due || app.start_requested {
            app.overlay_running = true;
            app.start_requested = false;
            // A position hold where the arm is commanded now.
            self.ipo_rad = *self.arm.command_rad();
            self.session.request_commanding(true);
        }
    }

    /// The session fell out of commanding (the link's quality dropped): the overlay motion
    /// ends, the arm holds where the client left it, and the application starts again as
    /// configured.
    fn on_session_change(&mut self, change: SessionChange) {
        if change.from == SessionState::CommandingActive {
            self.session_drops += 1;
        }
        let was_commanding = matches!(
            change.from,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        let is_commanding = matches!(
            change.to,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        if was_commanding && !is_commanding && self.application.overlay_running {
            self.end_overlay();
            self.application.auto_start =
                self.application.restart_after_drop && self.application.start == OverlayStart::Auto;
        }
    }

    fn end_overlay(&mut self) {
        self.application.overlay_running = false;
        self.application.ready_since_ns = None;
        self.session.request_commanding(false);
        self.ipo_rad = *self.arm.command_rad();
    }

    /// An operator's request (`RobotAppRequest` kinds); returns what it did, for the log.
    pub fn request(&mut self, kind: u8) -> &'static str {
        match kind {
            RobotAppRequest::START_OVERLAY if self.safety != SafetyState::Normal => {
                "start-overlay refused: safety stop not acknowledged"
            }
            RobotAppRequest::START_OVERLAY if self.application.overlay_running => {
                "start-overlay: the overlay motion already runs"
            }
            RobotAppRequest::START_OVERLAY if self.session.state() == SessionState::Idle => {
                self.session.open();
                self.application.start_requested = true;
                "start-overlay: the application runs again; session reopened, the overlay \
                 motion starts in MONITORING_READY"
            }
            RobotAppRequest::START_OVERLAY => {
                self.application.start_requested = true;
                "start-overlay: the overlay motion starts in MONITORING_READY"
            }
            RobotAppRequest::END_SESSION => {
                if self.application.overlay_running {
                    self.end_overlay();
                }
                self.application.auto_start = false;
                self.application.start_requested = false;
                self.session.close();
                "end-session: the application ended the FRI session (IDLE)"
            }
            RobotAppRequest::STOP_OVERLAY if self.application.overlay_running => {
                self.end_overlay();
                self.application.auto_start = false;
                "stop-overlay: overlay motion ended; waiting for start-overlay"
            }
            RobotAppRequest::STOP_OVERLAY => {
                self.application.start_requested = false;
                self.application.auto_start = false;
                "stop-overlay: no overlay motion runs; automatic start cancelled"
            }
            RobotAppRequest::ACKNOWLEDGE if self.safety != SafetyState::Normal => {
                self.safety = SafetyState::Normal;
                self.stop_reason = None;
                self.ipo_rad = *self.arm.position_rad();
                self.arm.brake();
                self.application.overlay_running = false;
                self.application.start_requested = false;
                self.application.auto_start = self.application.start == OverlayStart::Auto;
                self.session.open();
                "ack: safety stop acknowledged; session reopened"
            }
            RobotAppRequest::ACKNOWLEDGE => "ack: no safety stop to acknowledge",
            _ => "unknown request ignored",
        }
    }

    /// Takes one received datagram at `now_ns`. Malformed bytes are an error (and counted
    /// under their condition); a command that breaks a limit stops the arm.
    pub fn on_datagram(&mut self, bytes: &[u8], now_ns: u64) -> Result<CommandOutcome, FriError> {
        let command = CommandMessage::decode(bytes).inspect_err(|e| {
            self.conditions.note(LinkCondition::of_error(e));
        })?;
        let verdict = self.session.on_command(&command.header, now_ns);
        if !verdict.apply || self.safety != SafetyState::Normal {
            return Ok(CommandOutcome::Ignored);
        }
        let Some(target) = command.joint_position_rad() else {
            self.conditions.note(LinkCondition::NoCommandedJoints);
            return Ok(CommandOutcome::Ignored);
        };
        match self.check_command(target) {
            Ok(()) => {
                self.arm.set_command(target);
                self.applied_commands += 1;
                Ok(CommandOutcome::Applied)
            }
            Err(reason) => {
                self.safety_stop(reason);
                Ok(CommandOutcome::SafetyStop(reason))
            }
        }
    }

    /// Counts a datagram from a sender other than the configured client; true for the first.
    pub fn note_foreign_sender(&mut self) -> bool {
        self.conditions.note(LinkCondition::ForeignSender)
    }

    /// Times the session left COMMANDING_ACTIVE.
    pub fn session_drops(&self) -> u64 {
        self.session_drops
    }

    /// How often each link condition occurred.
    pub fn conditions(&self) -> &LinkConditionCounts {
        &self.conditions
    }

    /// The robot application's interpolator position, rad.
    pub fn ipo_rad(&self) -> &JointArray {
        &self.ipo_rad
    }

    /// Checks a command against the position limits and the per-cycle step allowed by the
    /// velocity limits, and records the largest step.
    fn check_command(&mut self, target: &JointArray) -> Result<(), StopReason> {
        let previous = self.arm.command_rad();
        let mut worst = StepRecord::default();
        for joint in 0..JOINTS {
            let command_rad = target[joint];
            if !command_rad.is_finite() {
                return Err(StopReason::NonFinite { joint });
            }
            if command_rad.abs() > JOINT_POSITION_LIMITS_RAD[joint] {
                return Err(StopReason::PositionLimit { joint, command_rad });
            }
            let step_rad = (command_rad - previous[joint]).abs();
            let ratio = step_rad / (JOINT_VELOCITY_LIMITS_RAD_S[joint] * self.period_s);
            if ratio > worst.ratio {
                worst = StepRecord {
                    ratio,
                    step_rad,
                    joint,
                };
            }
        }
        if worst.ratio > self.max_step.ratio {
            self.max_step = worst;
        }
        if worst.ratio > self.max_command_speed_fraction {
            let allowed_rad = JOINT_VELOCITY_LIMITS_RAD_S[worst.joint]
                * self.period_s
                * self.max_command_speed_fraction;
            return Err(StopReason::VelocityLimit {
                joint: worst.joint,
                step_rad: worst.step_rad,
                allowed_rad,
            });
        }
        Ok(())
    }

    fn safety_stop(&mut self, reason: StopReason) {
        if self.session.state() == SessionState::CommandingActive {
            self.session_drops += 1;
        }
        self.safety = SafetyState::SafetyStop1;
        self.stop_reason = Some(reason);
        self.arm.brake();
        self.ipo_rad = *self.arm.command_rad();
        self.application.overlay_running = false;
        self.session.close();
    }

    /// Recomputes the tip pose, the contact wrench and the external joint torques.
    fn update_contact(&mut self) {
        let q = self.arm.position_rad();
        let (tip_in_base, jacobian) = self.kinematics.tip_pose_and_jacobian(q);
        self.tip_in_phantom = self.phantom_in_base.inverse() * tip_in_base;
        let qd = nalgebra::SVector::<f64, JOINTS>::from(*self.arm.velocity_rad_s());
        let twist_base = jacobian * qd;
        let to_phantom = self.phantom_in_base.rotation.inverse();
        let twist = Twist {
            linear_m_s: to_phantom * twist_base.fixed_rows::<3>(0).into_owned(),
            angular_rad_s: to_phantom * twist_base.fixed_rows::<3>(3).into_owned(),
        };
        self.contact = self
            .contact_model
            .wrench(&self.phantom, &self.tip_in_phantom, &twist);
        let to_base = self.phantom_in_base.rotation;
        let force: Vector3<f64> = to_base * self.contact.force_n;
        let torque: Vector3<f64> = to_base * self.contact.torque_nm;
        let wrench = Vector6::new(force.x, force.y, force.z, torque.x, torque.y, torque.z);
        self.external_torque_nm = Kinematics::joint_torque_of_tip_wrench(&jacobian, &wrench);
    }

    /// The true probe pose and contact force, for the renderer.
    pub fn probe_truth(&self, now_ns: u64) -> ProbeTruth {
        ProbeTruth {
            t_ns: now_ns,
            pose_in_phantom: Pose::from(&self.tip_in_phantom),
            contact_force_n: self.contact.normal_force_n,
        }
    }

    pub fn session_state(&self) -> SessionState {
        self.session.state()
    }

    pub fn session_counters(&self) -> &RobotCounters {
        self.session.counters()
    }

    /// The host did not run the simulator for a whole send period: the client's reply due in
    /// it is not graded (see `RobotSession::excuse_pending_reply`).
    pub fn excuse_pending_reply(&mut self) {
        self.session.excuse_pending_reply();
    }

    pub fn safety_state(&self) -> SafetyState {
        self.safety
    }

    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stop_reason
    }

    pub fn contact(&self) -> &ContactState {
        &self.contact
    }

    pub fn arm(&self) -> &ArmDynamics {
        &self.arm
    }

    pub fn tip_in_phantom(&self) -> &Isometry3<f64> {
        &self.tip_in_phantom
    }

    pub fn phantom(&self) -> &Phantom {
        &self.phantom
    }

    /// The largest command step applied or refused so far.
    pub fn max_step(&self) -> StepRecord {
        self.max_step
    }

    pub fn applied_commands(&self) -> u64 {
        self.applied_commands
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use russ_robot::fri::{COMMAND_MESSAGE_ID, CommandData, FriBuffer, MessageHeader};

    fn command_bytes(reflected: u32, sequence: u32, q: &JointArray) -> Vec<u8> {
        let message = CommandMessage {
            header: MessageHeader {
                message_identifier: COMMAND_MESSAGE_ID,
                sequence_counter: sequence,
                reflected_sequence_counter: reflected,
            },
            command_data: Some(CommandData {
                joint_position_rad: Some(*q),
                cartesian_wrench_feed_forward: None,
                joint_torque_nm: None,
            }),
        };
        let mut buffer: FriBuffer = [0; 1500];
        let n = message.encode(&mut buffer).unwrap();
        buffer[..n].to_vec()
    }

    /// Runs the session with on-time replies holding the commanded joints for `cycles`
    /// send periods; returns the session states sent, one per message.
    fn run(sim: &mut RobotSim, now: &mut u64, cycles: u32) -> Vec<SessionState> {
        let mut states = Vec::new();
        for _ in 0..cycles {
            let (message, _) = sim.tick(*now);
            states.push(message.session_state().unwrap());
            let sequence = message.header.sequence_counter;
            let q = *sim.arm().command_rad();
            let bytes = command_bytes(sequence, sequence, &q);
            sim.on_datagram(&bytes, *now + 100_000).unwrap();
            *now += 1_000_000;
        }
        states
    }

    /// Runs the session with on-time replies until COMMANDING_ACTIVE.
    fn activate(sim: &mut RobotSim, now: &mut u64) {
        for _ in 0..2000 {
            run(sim, now, 1);
            if sim.session_state() == SessionState::CommandingActive {
                return;
            }
        }
        panic!("session never became active: {:?}", sim.session_state());
    }

    /// Each state once, in the order first sent.
    fn distinct(states: &[SessionState]) -> Vec<SessionState> {
        let mut seen = Vec::new();
        for &state in states {
            if seen.last() != Some(&state) {
                seen.push(state);
            }
        }
        seen
    }

    #[test]
    fn the_session_shows_every_state_and_waits_in_monitoring_ready_for_the_overlay() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let mut now = 1_000_000_000;
        let states = run(&mut sim, &mut now, 1500);
        assert_eq!(
            distinct(&states),
            [
                SessionState::MonitoringWait,
                SessionState::MonitoringReady,
                SessionState::CommandingWait,
                SessionState::CommandingActive
            ]
        );
        let ready = states
            .iter()
            .filter(|&&s| s == SessionState::MonitoringReady)
            .count();
        // The application starts the overlay 500 ms into MONITORING_READY.
        assert!(
            (500..=502).contains(&ready),
            "{ready} messages in MONITORING_READY"
        );
    }

    #[test]
    fn a_manual_overlay_start_waits_for_the_operator_and_stop_returns_to_ready() {
        let mut config = RobotSimConfig::default();
        config.robot.sim.overlay_start = OverlayStart::Manual;
        let mut sim = RobotSim::new(&config).unwrap();
        let mut now = 1_000_000_000;
        run(&mut sim, &mut now, 2000);
        assert_eq!(sim.session_state(), SessionState::MonitoringReady);
        sim.request(RobotAppRequest::START_OVERLAY);
        activate(&mut sim, &mut now);
        sim.request(RobotAppRequest::STOP_OVERLAY);
        run(&mut sim, &mut now, 2000);
        assert_eq!(sim.session_state(), SessionState::MonitoringReady);
    }

    #[test]
    fn end_session_closes_and_start_overlay_runs_a_new_session() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let mut now = 1_000_000_000;
        activate(&mut sim, &mut now);
        sim.request(RobotAppRequest::END_SESSION);
        let states = run(&mut sim, &mut now, 1000);
        assert!(
            states.iter().all(|&s| s == SessionState::Idle),
            "{states:?}"
        );
        sim.request(RobotAppRequest::START_OVERLAY);
        let (message, _) = sim.tick(now);
        assert_eq!(message.header.sequence_counter, 0);
        activate(&mut sim, &mut now);
    }

    #[test]
    fn ipo_stays_put_while_the_client_commands_an_offset_from_it() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let mut now = 1_000_000_000;
        activate(&mut sim, &mut now);
        let ipo = *sim.ipo_rad();
        // An overlay client commanding ipo + offset, as KUKA's examples do: the offset does
        // not accumulate, because ipo is the application's hold, not the last command.
        for i in 0..200u32 {
            let (message, _) = sim.tick(now);
            let reported = *message
                .ipo_joint_position_rad()
                .expect("ipo while commanding");
            assert_eq!(reported, ipo);
            let mut q = reported;
            q[3] += 0.0001 * f64::from(i.min(50));
            let sequence = message.header.sequence_counter;
            let outcome = sim
                .on_datagram(&command_bytes(sequence, sequence, &q), now + 100_000)
                .unwrap();
            assert_eq!(outcome, CommandOutcome::Applied);
            now += 1_000_000;
        }
        assert!((sim.arm().command_rad()[3] - (ipo[3] + 0.005)).abs() < 1e-12);
        assert!((sim.arm().position_rad()[3] - (ipo[3] + 0.005)).abs() < 1e-4);
    }

    #[test]
    fn monitoring_messages_carry_ipo_only_while_commanding() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let (message, _) = sim.tick(1_000_000);
        assert_eq!(message.session_state(), Some(SessionState::MonitoringWait));
        assert!(message.ipo_data.is_none());
        assert!(message.measured_joint_position_rad().is_some());
        let mut now = 1_000_000_000;
        activate(&mut sim, &mut now);
        let (message, _) = sim.tick(now);
        let ipo = message.ipo_data.expect("ipo while commanding");
        assert!(ipo.joint_position_rad.is_some());
        assert!(ipo.tracking_performance.is_some());
    }

    #[test]
    fn home_pose_holds_the_probe_down_above_the_skin() {
        let sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let tip = sim.tip_in_phantom();
        let probe_z_in_phantom = tip.rotation * Vector3::z();
        assert!(probe_z_in_phantom.z < -0.999, "{probe_z_in_phantom:?}");
        let p = tip.translation.vector;
        let skin = sim
            .phantom()
            .skin_height_m(p.x, p.y)
            .expect("tip over the phantom");
        let gap_m = p.z - skin;
        assert!((0.005..0.02).contains(&gap_m), "gap {gap_m} m");
        assert_eq!(sim.contact().normal_force_n, 0.0);
    }

    #[test]
    fn arm_follows_a_step_with_lag_and_settles() {
        let mut arm = ArmDynamics::new(&[0.0; 7], 0.015);
        arm.set_command(&[0.01; 7]);
        arm.advance(0.005);
        let early = arm.position_rad()[0];
        assert!(early > 0.0 && early < 0.005, "{early}");
        for _ in 0..200 {
            arm.advance(0.001);
        }
        assert!((arm.position_rad()[0] - 0.01).abs() < 1e-5);
        // Critically damped: never overshoots.
        assert!(arm.position_rad()[0] <= 0.01 + 1e-12);
    }

    #[test]
    fn session_reaches_commanding_active_and_applies_commands() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let mut now = 1_000_000_000;
        activate(&mut sim, &mut now);
        let (message, _) = sim.tick(now);
        let mut q = *sim.arm().command_rad();
        q[0] += 0.001;
        let bytes = command_bytes(message.header.sequence_counter, 1000, &q);
        let outcome = sim.on_datagram(&bytes, now + 50_000).unwrap();
        assert_eq!(outcome, CommandOutcome::Applied);
        assert_eq!(sim.arm().command_rad()[0], q[0]);
        assert!(sim.max_step().ratio > 0.5 && sim.max_step().ratio < 1.0);
    }

    #[test]
    fn a_command_jump_causes_a_latched_safety_stop() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let mut now = 1_000_000_000;
        activate(&mut sim, &mut now);
        let (message, _) = sim.tick(now);
        let mut q = *sim.arm().command_rad();
        q[3] += 0.05;
        let bytes = command_bytes(message.header.sequence_counter, 1000, &q);
        let outcome = sim.on_datagram(&bytes, now + 50_000).unwrap();
        assert!(matches!(
            outcome,
            CommandOutcome::SafetyStop(StopReason::VelocityLimit { joint: 3, .. })
        ));
        assert_eq!(sim.session_state(), SessionState::Idle);
        assert_eq!(sim.safety_state(), SafetyState::SafetyStop1);
        now += 1_000_000;
        // Latched: the session stays closed until an operator acknowledges.
        let states = run(&mut sim, &mut now, 3000);
        assert!(states.iter().all(|&s| s == SessionState::Idle));
        let (message, _) = sim.tick(now);
        assert_eq!(message.safety_state(), Some(SafetyState::SafetyStop1));
        assert_eq!(
            sim.request(RobotAppRequest::START_OVERLAY),
            "start-overlay refused: safety stop not acknowledged"
        );
        sim.request(RobotAppRequest::ACKNOWLEDGE);
        assert_eq!(sim.safety_state(), SafetyState::Normal);
        let (message, _) = sim.tick(now);
        assert_eq!(
            message.header.sequence_counter, 0,
            "a new session counts from 0"
        );
        assert_eq!(message.session_state(), Some(SessionState::MonitoringWait));
        let braked = *sim.arm().position_rad();
        activate(&mut sim, &mut now);
        let (message, _) = sim.tick(now);
        assert_eq!(message.ipo_joint_position_rad(), Some(&braked));
    }

    #[test]
    fn a_command_beyond_a_position_limit_stops_the_arm() {
        let mut config = RobotSimConfig::default();
        // Start next to joint 1's limit so one in-speed step crosses it.
        config.robot.sim.home_joint_rad[0] = JOINT_POSITION_LIMITS_RAD[0] - 0.0005;
        let mut sim = RobotSim::new(&config).unwrap();
        let mut now = 1_000_000_000;
        activate(&mut sim, &mut now);
        let (message, _) = sim.tick(now);
        let mut q = *sim.arm().command_rad();
        q[0] += 0.001;
        let bytes = command_bytes(message.header.sequence_counter, 1000, &q);
        let outcome = sim.on_datagram(&bytes, now + 50_000).unwrap();
        assert!(matches!(
            outcome,
            CommandOutcome::SafetyStop(StopReason::PositionLimit { joint: 0, .. })
        ));
    }

    #[test]
    fn pressing_into_the_skin_gives_external_torques_that_explain_the_force() {
        let mut sim = RobotSim::new(&RobotSimConfig::default()).unwrap();
        let target = *sim.tip_in_phantom();
        // Move the probe 12 mm down (into the skin) by IK and let the arm settle.
        let down = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, -0.012),
            UnitQuaternion::identity(),
        ) * target;
        let goal_in_base = sim.phantom_in_base * down;
        let q = sim
            .kinematics
            .solve_ik(sim.arm().position_rad(), &goal_in_base, &Default::default())
            .unwrap();
        // A motion of the robot application's own (no FRI client commands).
        sim.ipo_rad = q;
        for step in 0..300 {
            sim.tick(1_000_000 * step);
        }
        let force = sim.contact().normal_force_n;
        assert!(force > 1.0, "force {force} N");
        let jacobian = sim.kinematics.jacobian(sim.arm().position_rad());
        let wrench =
            Kinematics::tip_wrench_from_external_torque(&jacobian, &sim.external_torque_nm, 1e-6);
        let f_base = sim.phantom_in_base.rotation * sim.contact().force_n;
        assert!((wrench.fixed_rows::<3>(0) - f_base).norm() < 1e-3 * force.max(1.0));
    }
}
