//! The scan controller (`docs/ARCHITECTURE.md`, Control; paper III-C), run once per FRI cycle.
//!
//! Probe frame: x lateral in the image plane, y along the vessel (scan direction), z into the
//! tissue. Each cycle the controller
//!
//! 1. re-seeds its command from the measured joints when the FRI session state changed;
//! 2. estimates the contact force from the external joint torques (`F = pinv(J^T) tau_ext`,
//!    low-passed) and retracts when it exceeds the ceiling;
//! 3. computes a probe-frame twist from the scan phase: centring `v_x = k_x e_x` (toward the target), orientation
//!    `w_y = k_theta atan(d_c / R)` (visual servoing: a rate, not a jump), admittance
//!    `v_z = a (F_set - F)` and the advance `v_y`; without fresh vision x, y and the rotation
//!    are held while the force loop goes on;
//! 4. integrates the Cartesian probe target, keeps it in the workspace box, takes one IK step
//!    toward it and passes the joint step through the velocity and position guards.
//!
//! Nothing in [`Controller::step`] allocates.

mod guards;
mod params;

pub use guards::{GuardCounters, clamp_to_workspace, guard_joint_step};
pub use params::ControlParams;

use crate::fri::SessionState;
use crate::kinematics::{Jacobian, JointArray, Kinematics};
use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3, Vector6};

/// What the controller reads from the newest monitoring message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotMeasurement {
    /// Measured joint positions, rad.
    pub joint_position_rad: JointArray,
    /// External joint torques (robot's estimate), Nm.
    pub external_torque_nm: JointArray,
    /// FRI session state of that message.
    pub session_state: SessionState,
}

/// What the controller uses from the newest vessel mask.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionInput {
    /// CLOCK_MONOTONIC capture time of the frame the mask came from, ns.
    pub capture_ns: u64,
    /// `e_x`: target centroid x minus image centre x, along probe x, m.
    pub lateral_error_m: f64,
    /// `d_c`: confidence-weighted centreline x minus image centre x, along probe x, m.
    pub confidence_offset_m: f64,
}

/// Phase of a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanPhase {
    /// Holding; waits for [`Controller::start`].
    Idle,
    /// Moving along probe +z until the contact force exceeds `contact_force_n`.
    Approach,
    /// In contact, ramping the force set point up to `force_setpoint_n`.
    Contact,
    /// Advancing along probe y under centring, orientation and force control.
    Scan,
    /// Moving along probe -z by `retract_distance_m`.
    Retract,
    /// Retracted; holding.
    Done,
}

impl ScanPhase {
    /// Every phase, in the order of [`ScanPhase::code`].
    pub const ALL: [ScanPhase; 6] = [
        ScanPhase::Idle,
        ScanPhase::Approach,
        ScanPhase::Contact,
        ScanPhase::Scan,
        ScanPhase::Retract,
        ScanPhase::Done,
    ];

    /// The phase as a byte for messages (`RobotState::scan_state`).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The phase of a [`ScanPhase::code`]; `None` for an unknown byte.
    pub fn from_code(code: u8) -> Option<ScanPhase> {
        ScanPhase::ALL.get(usize::from(code)).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            ScanPhase::Idle => "idle",
            ScanPhase::Approach => "approach",
            ScanPhase::Contact => "contact",
            ScanPhase::Scan => "scan",
            ScanPhase::Retract => "retract",
            ScanPhase::Done => "done",
        }
    }
}

/// Why a controller step produced no command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    #[error("measured joint positions or external torques are not finite")]
    NonFiniteMeasurement,
}

/// Low-passed estimate of the wrench on the probe tip from external joint torques.
#[derive(Debug, Clone, Copy)]
pub struct ForceEstimator {
    /// Weight of a new sample in the first-order low-pass.
    alpha: f64,
    damping: f64,
    filtered: Option<Vector6<f64>>,
}

impl ForceEstimator {
    /// A first-order low-pass of cut-off `cutoff_hz` sampled every `cycle_s`.
    pub fn new(cutoff_hz: f64, cycle_s: f64, damping: f64) -> Self {
        let time_constant = 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz);
        ForceEstimator {
            alpha: cycle_s / (cycle_s + time_constant),
            damping,
            filtered: None,
        }
    }

    /// Adds one sample; returns the filtered tip wrench (base frame) the environment applies,
    /// `[F (N); M (Nm)]`. The first sample initialises the filter.
    pub fn update(&mut self, jacobian: &Jacobian, external_torque_nm: &JointArray) -> Vector6<f64> {
        let raw =
            Kinematics::tip_wrench_from_external_torque(jacobian, external_torque_nm, self.damping);
        let filtered = match self.filtered {
            Some(previous) => previous + (raw - previous) * self.alpha,
            None => raw,
        };
        self.filtered = Some(filtered);
        filtered
    }
}

/// Probe-frame velocity of one cycle: linear m/s, rotation rate about probe y rad/s.
#[derive(Debug, Clone, Copy, Default)]
struct ProbeTwist {
    linear: Vector3<f64>,
    rate_about_y: f64,
}

/// The scan controller.
#[derive(Debug, Clone)]
pub struct Controller {
    params: ControlParams,
    kinematics: Kinematics,
    force: ForceEstimator,
    phase: ScanPhase,
    /// Session state of the last measurement; `None` before the first.
    session: Option<SessionState>,
    command_rad: JointArray,
    /// Cartesian probe target, base frame.
    target: Isometry3<f64>,
    /// Current (ramped) force set point, N.
    setpoint_n: f64,
    /// Contact force along probe z from the last cycle, N.
    contact_force_n: f64,
    /// Distance advanced along y in this scan, m.
    scanned_m: f64,
    /// Where a resumed scan goes on from once contact is made again, m.
    resume_from_m: Option<f64>,
    /// Distance retracted so far, m.
    retracted_m: f64,
    counters: GuardCounters,
}

impl Controller {
    /// A controller in [`ScanPhase::Idle`]; `params` should have passed validation.
    pub fn new(params: ControlParams) -> Self {
        let kinematics = Kinematics::new(&params.tool);
        let force = ForceEstimator::new(
            params.force_filter_cutoff_hz,
            params.cycle_s,
            params.wrench_estimate_damping,
        );
        Controller {
            params,
            kinematics,
            force,
            phase: ScanPhase::Idle,
            session: None,
            command_rad: [0.0; 7],
            target: Isometry3::identity(),
            setpoint_n: 0.0,
            contact_force_n: 0.0,
            scanned_m: 0.0,
            resume_from_m: None,
            retracted_m: 0.0,
            counters: GuardCounters::default(),
        }
    }

    /// Starts a scan from Idle (approach first); ignored in other phases.
    pub fn start(&mut self) {
        if self.phase == ScanPhase::Idle {
            self.phase = ScanPhase::Approach;
            self.resume_from_m = None;
        }
    }

    /// Resumes a scan interrupted at `scanned_m` (a controller restart): from Idle, approach
    /// and contact from wherever the probe is, then advance from `scanned_m` instead of 0.
    /// Ignored in other phases.
    pub fn resume(&mut self, scanned_m: f64) {
        if self.phase == ScanPhase::Idle {
            self.phase = ScanPhase::Approach;
            self.resume_from_m = Some(scanned_m.clamp(0.0, self.params.scan_length_m));
        }
    }

    /// Distance advanced along the vessel in this scan, m.
    pub fn scanned_m(&self) -> f64 {
        self.scanned_m
    }

    /// Stops the scan from any phase by retracting.
    pub fn stop(&mut self) {
        self.enter_retract();
    }

    /// After a finished scan ([`ScanPhase::Done`]), back to Idle so that [`Controller::start`]
    /// begins a new one; ignored in other phases.
    pub fn reset(&mut self) {
        if self.phase == ScanPhase::Done {
            self.phase = ScanPhase::Idle;
        }
    }

    pub fn phase(&self) -> ScanPhase {
        self.phase
    }

    pub fn counters(&self) -> &GuardCounters {
        &self.counters
    }

    /// Contact force along probe z estimated in the last step, N (positive: pressing).
    pub fn contact_force_n(&self) -> f64 {
        self.contact_force_n
    }

    /// The force set point of this cycle (ramped during contact), N.
    pub fn force_setpoint_n(&self) -> f64 {
        self.setpoint_n
    }

    /// The Cartesian probe target, base frame.
    pub fn target(&self) -> &Isometry3<f64> {
        &self.target
    }

    pub fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    fn enter_retract(&mut self) {
        if self.phase != ScanPhase::Retract {
            self.phase = ScanPhase::Retract;
            self.retracted_m = 0.0;
        }
    }

    fn reseed(&mut self, measured: &JointArray) {
        self.command_rad = *measured;
        self.target = self.kinematics.tip_pose(measured);
    }

    /// A cycle outside COMMANDING_ACTIVE without the torques a force estimate needs: records
    /// the session state and re-seeds from the measured joints, which it returns as the
    /// command (the robot does not follow commands then).
    pub fn observe(
        &mut self,
        joint_position_rad: &JointArray,
        session_state: SessionState,
    ) -> Result<JointArray, ControlError> {
        if !joint_position_rad.iter().all(|v| v.is_finite()) {
            self.counters.invalid_measurements += 1;
            return Err(ControlError::NonFiniteMeasurement);
        }
        self.note_session(session_state);
        self.reseed(joint_position_rad);
        Ok(*joint_position_rad)
    }

    /// Counts a re-seed when the session state changed (the reseed itself follows).
    fn note_session(&mut self, session_state: SessionState) {
        if self.session != Some(session_state) {
            self.session = Some(session_state);
            self.counters.reseeds += 1;
        }
    }

    /// One control cycle at `now_ns`: returns the joint positions to command, rad. Outside
    /// COMMANDING_ACTIVE it returns the measured joints (the robot does not follow commands
    /// then, and the command stays seeded for the switch to active).
    pub fn step(
        &mut self,
        measured: &RobotMeasurement,
        vision: Option<&VisionInput>,
        now_ns: u64,
    ) -> Result<JointArray, ControlError> {
        let finite = measured
            .joint_position_rad
            .iter()
            .chain(&measured.external_torque_nm)
            .all(|v| v.is_finite());
        if !finite {
            self.counters.invalid_measurements += 1;
            return Err(ControlError::NonFiniteMeasurement);
        }
        let q = &measured.joint_position_rad;
        if self.session != Some(measured.session_state) {
            self.note_session(measured.session_state);
            self.reseed(q);
        }

        let (tip, jacobian) = self.kinematics.tip_pose_and_jacobian(q);
        let wrench = self.force.update(&jacobian, &measured.external_torque_nm);
        // The environment pushes the probe back along -z of the probe.
        let force_in_probe = tip.rotation.inverse() * wrench.fixed_rows::<3>(0).into_owned();
        self.contact_force_n = -force_in_probe.z;

        if measured.session_state != SessionState::CommandingActive {
            self.reseed(q);
            return Ok(*q);
        }

        if self.contact_force_n > self.params.force_ceiling_n && self.phase != ScanPhase::Retract {
            self.counters.force_ceiling_retracts += 1;
            self.enter_retract();
        }
        let fresh = vision.filter(|v| self.vision_is_fresh(v, now_ns));
        let twist = self.phase_twist(fresh);
        self.integrate_target(&twist);

        let mut desired = self
            .kinematics
            .ik_step(&self.command_rad, &self.target, &self.params.ik)
            .joint_position_rad;
        guard_joint_step(
            &self.command_rad,
            &mut desired,
            self.params.cycle_s,
            self.params.velocity_safety_factor,
            &mut self.counters,
        );
        self.command_rad = desired;
        Ok(desired)
    }

    fn vision_is_fresh(&self, vision: &VisionInput, now_ns: u64) -> bool {
        let age_ms = now_ns.saturating_sub(vision.capture_ns) as f64 * 1e-6;
        age_ms <= self.params.vision_max_age_ms
            && vision.lateral_error_m.is_finite()
            && vision.confidence_offset_m.is_finite()
    }

    /// Admittance along probe z toward `setpoint_n`, m/s.
    fn force_speed(&self, setpoint_n: f64) -> f64 {
        let p = &self.params;
        let speed = p.force_admittance_m_per_n_s * (setpoint_n - self.contact_force_n);
        speed.clamp(-p.max_force_speed_m_s, p.max_force_speed_m_s)
    }

    /// The centring law's speed along probe x, m/s. Image columns run along probe +x, so a
    /// target at +x is reached by moving the probe toward +x: `v_x = +k_x e_x` (the opposite
    /// sign drives the vessel out of the image).
    fn lateral_speed(&self, vision: &VisionInput) -> f64 {
        let p = &self.params;
        (p.k_x_per_s * vision.lateral_error_m)
            .clamp(-p.max_lateral_speed_m_s, p.max_lateral_speed_m_s)
    }

    /// The probe twist of this cycle; advances the scan phase.
    fn phase_twist(&mut self, vision: Option<&VisionInput>) -> ProbeTwist {
        let p = &self.params;
        let dt = p.cycle_s;
        let mut twist = ProbeTwist::default();
        match self.phase {
            ScanPhase::Idle | ScanPhase::Done => {}
            ScanPhase::Approach => {
                twist.linear.z = p.approach_speed_m_s;
                if self.contact_force_n >= p.contact_force_n {
                    self.phase = ScanPhase::Contact;
                    self.setpoint_n = p.contact_force_n;
                }
            }
            ScanPhase::Contact => {
                self.setpoint_n =
                    (self.setpoint_n + p.force_ramp_n_per_s * dt).min(p.force_setpoint_n);
                twist.linear.z = self.force_speed(self.setpoint_n);
                // In contact the image shows the vessel: centre it while the force ramps, so
                // the sweep starts on it instead of spending its first seconds getting there.
                if let Some(v) = vision {
                    twist.linear.x = self.lateral_speed(v);
                }
                let settled =
                    (self.contact_force_n - p.force_setpoint_n).abs() <= p.force_settle_tolerance_n;
                if self.setpoint_n >= p.force_setpoint_n && settled {
                    self.phase = ScanPhase::Scan;
                    self.scanned_m = self.resume_from_m.take().unwrap_or(0.0);
                }
            }
            ScanPhase::Scan => {
                twist.linear.z = self.force_speed(p.force_setpoint_n);
                match vision {
                    Some(v) => {
                        twist.linear.x = self.lateral_speed(v);
                        let theta_c = (v.confidence_offset_m / p.confidence_radius_m).atan();
                        twist.rate_about_y = (p.k_theta_per_s * theta_c)
                            .clamp(-p.max_angular_speed_rad_s, p.max_angular_speed_rad_s);
                        twist.linear.y = p.scan_speed_m_s;
                        self.scanned_m += p.scan_speed_m_s * dt;
                        if self.scanned_m >= p.scan_length_m {
                            self.enter_retract();
                        }
                    }
                    None => self.counters.stale_vision_holds += 1,
                }
            }
            ScanPhase::Retract => {
                twist.linear.z = -p.retract_speed_m_s;
                self.retracted_m += p.retract_speed_m_s * dt;
                if self.retracted_m >= p.retract_distance_m {
                    self.phase = ScanPhase::Done;
                }
            }
        }
        twist
    }

    /// Moves the probe target by one cycle of `twist` (expressed in the target's own frame)
    /// and keeps it inside the workspace box.
    fn integrate_target(&mut self, twist: &ProbeTwist) {
        let dt = self.params.cycle_s;
        let rotation = self.target.rotation;
        self.target.translation.vector += rotation * twist.linear * dt;
        if twist.rate_about_y != 0.0 {
            let turn = UnitQuaternion::from_axis_angle(
                &Unit::new_unchecked(Vector3::y()),
                twist.rate_about_y * dt,
            );
            self.target.rotation = rotation * turn;
        }
        if clamp_to_workspace(
            &mut self.target.translation.vector,
            &self.params.workspace_min_m,
            &self.params.workspace_max_m,
        ) {
            self.counters.workspace_clamps += 1;
        }
    }
}
