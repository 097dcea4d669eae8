//! `[robot]`: the FRI link, the iiwa's tool and IK, control laws and guards, the controller
//! service and the simulated robot.

use crate::control::ControlParams;
use crate::kinematics::JOINT_POSITION_LIMITS_RAD;
use crate::session::RobotSessionParams;
pub use russ_config::RealtimeMode;
use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;
use std::net::SocketAddr;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSection {
    /// Control laws, guards, and the tool and IK they use (`[robot.control.tool]`, `[robot.control.ik]`).
    pub control: ControlParams,
    /// The simulated robot's FRI session behaviour (robot-sim only).
    pub session: RobotSessionParams,
    /// UDP addresses of both ends of the FRI link.
    pub link: FriLinkParams,
    /// The controller service (`russ-controller`).
    pub controller: ControllerServiceParams,
    /// The simulated arm (`russ-robot-sim`).
    pub sim: RobotSimParams,
}

impl Validate for RobotSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.control.validate(&key(at, "control"), p);
        self.session.validate(&key(at, "session"), p);
        self.link.validate(&key(at, "link"), p);
        self.controller.validate(&key(at, "controller"), p);
        self.sim.validate(&key(at, "sim"), p);
        if self.sim.realtime != RealtimeMode::Off
            && self.controller.realtime != RealtimeMode::Off
            && self.sim.realtime_priority <= self.controller.realtime_priority
        {
            p.push(
                key(&key(at, "sim"), "realtime_priority"),
                self.sim.realtime_priority,
                format!(
                    "above robot.controller.realtime_priority ({}): the simulated robot's \
                     schedule must not be graded as the client's late replies",
                    self.controller.realtime_priority
                ),
            );
        }
    }
}

/// Both ends of the FRI link (UDP). The robot sends monitoring messages from its address to
/// the client's; each end takes datagrams only from the other's configured address (anything
/// else is dropped and counted) and sends only there (`docs/ARCHITECTURE.md`, FRI section).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FriLinkParams {
    /// Address the FRI client (the controller) binds, `ip:port` (KUKA's port is 30200).
    pub controller_address: String,
    /// The robot controller's FRI address, `ip:port`: the only sender the controller takes
    /// monitoring messages from, and where it replies. With a real iiwa this is the KONI
    /// address of the cabinet and the FRI port it sends from (Sunrise `FRIConfiguration`,
    /// `setPortOnController`, 30200 by default); robot-sim binds it.
    pub robot_address: String,
    /// Longest the controller waits for a monitoring message before it checks for shutdown
    /// and counts a receive timeout, ms.
    pub receive_timeout_ms: u64,
}

impl Default for FriLinkParams {
    fn default() -> Self {
        FriLinkParams {
            controller_address: "127.0.0.1:30200".into(),
            robot_address: "127.0.0.1:30201".into(),
            receive_timeout_ms: 50,
        }
    }
}

/// Both ends of the FRI link, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkEndpoints {
    pub controller: SocketAddr,
    pub robot: SocketAddr,
}

/// A link address that is not `ip:port` (refused by validation already; this is for a
/// section built in code).
#[derive(Debug, thiserror::Error)]
#[error("robot.link.{key}: {source}")]
pub struct LinkAddressError {
    pub key: &'static str,
    pub source: std::net::AddrParseError,
}

impl FriLinkParams {
    /// Both addresses.
    pub fn endpoints(&self) -> Result<LinkEndpoints, LinkAddressError> {
        let parse = |key: &'static str, value: &str| {
            value
                .parse()
                .map_err(|source| LinkAddressError { key, source })
        };
        Ok(LinkEndpoints {
            controller: parse("controller_address", &self.controller_address)?,
            robot: parse("robot_address", &self.robot_address)?,
        })
    }
}

impl Validate for FriLinkParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        for (name, value) in [
            ("controller_address", &self.controller_address),
            ("robot_address", &self.robot_address),
        ] {
            if value.parse::<SocketAddr>().is_err() {
                p.push(key(at, name), format!("{value:?}"), "an `ip:port` address");
            }
        }
        if self.controller_address == self.robot_address {
            p.push(
                key(at, "robot_address"),
                format!("{:?}", self.robot_address),
                "an address other than controller_address",
            );
        }
        p.range(
            key(at, "receive_timeout_ms"),
            self.receive_timeout_ms,
            1,
            1000,
        );
    }
}

/// The controller service around the library controller.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerServiceParams {
    /// Start a scan as soon as the robot is commandable, without `russ scan start`.
    pub autostart_scan: bool,
    /// SCHED_FIFO for the 1 kHz thread and locked memory (mlockall), so that neither other
    /// processes nor page faults delay a reply: `require` refuses to start without them,
    /// `prefer` warns and runs on the normal scheduler, `off` does not ask.
    pub realtime: RealtimeMode,
    /// SCHED_FIFO priority of the 1 kHz thread (1-99), below robot-sim's.
    pub realtime_priority: i32,
    /// Entries of the queue from the 1 kHz thread to the telemetry thread; when it is full
    /// the newest entry is dropped and counted, the loop never waits.
    pub telemetry_queue_len: usize,
    /// What the scan does while the operator's gaze is silent (`gaze.silence_ms` without a
    /// usable sample): `pause` holds x, y and the rotation and keeps the force until the gaze
    /// is back; `keep-target` goes on along the vessel being followed.
    pub on_gaze_silence: GazeSilenceAction,
}

/// See [`ControllerServiceParams::on_gaze_silence`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GazeSilenceAction {
    Pause,
    KeepTarget,
}

impl Default for ControllerServiceParams {
    fn default() -> Self {
        ControllerServiceParams {
            autostart_scan: false,
            realtime: RealtimeMode::Prefer,
            realtime_priority: 80,
            telemetry_queue_len: 512,
            on_gaze_silence: GazeSilenceAction::Pause,
        }
    }
}

impl Validate for ControllerServiceParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "realtime_priority"), self.realtime_priority, 1, 99);
        p.range(
            key(at, "telemetry_queue_len"),
            self.telemetry_queue_len,
            16,
            65_536,
        );
    }
}

/// The simulated position-controlled arm and where the phantom lies.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSimParams {
    /// Joint positions the arm starts at, rad. The default holds the probe pointing straight
    /// down, 10 mm above the phantom's skin crest.
    pub home_joint_rad: [f64; 7],
    /// Origin of the phantom frame in the robot base frame, m.
    pub phantom_position_m: [f64; 3],
    /// Orientation of the phantom frame in the base frame, roll, pitch, yaw (about x, y, z), rad.
    pub phantom_rotation_rpy_rad: [f64; 3],
    /// Time constant of each joint's position loop (critically damped second order), s.
    pub joint_time_constant_s: f64,
    /// A command step above this fraction of a joint's velocity limit times the send period
    /// triggers a safety stop (the real robot refuses such jumps).
    pub max_command_speed_fraction: f64,
    /// SCHED_FIFO and locked memory for the send loop: robot-sim stands for a hard real-time
    /// controller, so its own scheduling must not be graded as the client's late replies.
    pub realtime: RealtimeMode,
    /// SCHED_FIFO priority of the send loop (1-99), above the controller's.
    pub realtime_priority: i32,
    /// How the robot application starts its motion with the FRI overlay once the session is
    /// MONITORING_READY: `auto` after `overlay_start_delay_ms`, `manual` on
    /// `russ robot start-overlay` (an operator's act on the real robot).
    pub overlay_start: OverlayStart,
    /// Time in MONITORING_READY before an `auto` start, ms.
    pub overlay_start_delay_ms: u64,
    /// When the session falls out of commanding (the link's quality dropped), the application
    /// starts the overlay motion again as above (`true`, an application that retries) or
    /// waits for `russ robot start-overlay` (`false`).
    pub overlay_restart_after_drop: bool,
}

/// How the simulated robot application starts the overlay motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OverlayStart {
    Auto,
    Manual,
}

impl RobotSimParams {
    /// The phantom frame in the robot base frame.
    pub fn phantom_in_base(&self) -> nalgebra::Isometry3<f64> {
        let [x, y, z] = self.phantom_position_m;
        let [roll, pitch, yaw] = self.phantom_rotation_rpy_rad;
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(x, y, z),
            nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }
}

impl Default for RobotSimParams {
    fn default() -> Self {
        RobotSimParams {
            home_joint_rad: DEFAULT_HOME_JOINT_RAD,
            phantom_position_m: DEFAULT_PHANTOM_POSITION_M,
            phantom_rotation_rpy_rad: [0.0, 0.0, 0.0],
            joint_time_constant_s: 0.015,
            max_command_speed_fraction: 1.0,
            realtime: RealtimeMode::Prefer,
            realtime_priority: 90,
            overlay_start: OverlayStart::Auto,
            overlay_start_delay_ms: 500,
            overlay_restart_after_drop: true,
        }
    }
}

/// Home pose: elbow up, flange (and probe) pointing straight down, the tip 0.546 m in front of
/// the base at 0.210 m height with the default tool (q2 = 30 deg, q4 = -90 deg, q6 = 60 deg).
pub const DEFAULT_HOME_JOINT_RAD: [f64; 7] = [
    0.0,
    std::f64::consts::FRAC_PI_6,
    0.0,
    -std::f64::consts::FRAC_PI_2,
    0.0,
    std::f64::consts::FRAC_PI_3,
    0.0,
];

/// The phantom's origin (skin crest at its elbow end) sits so that the probe tip of the home
/// pose is 10 mm above the skin crest 40 mm along the arm, probe x against phantom x and probe
/// y along the arm (the phantom's upright probe pose).
pub const DEFAULT_PHANTOM_POSITION_M: [f64; 3] = [0.5464, -0.04, 0.2006];

impl Validate for RobotSimParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        for (i, &q) in self.home_joint_rad.iter().enumerate() {
            let limit = JOINT_POSITION_LIMITS_RAD[i];
            p.range(key(at, &format!("home_joint_rad[{i}]")), q, -limit, limit);
        }
        for (i, &v) in self.phantom_position_m.iter().enumerate() {
            p.range(key(at, &format!("phantom_position_m[{i}]")), v, -1.5, 1.5);
        }
        let pi = std::f64::consts::PI;
        for (i, &v) in self.phantom_rotation_rpy_rad.iter().enumerate() {
            p.range(
                key(at, &format!("phantom_rotation_rpy_rad[{i}]")),
                v,
                -pi,
                pi,
            );
        }
        p.range(
            key(at, "joint_time_constant_s"),
            self.joint_time_constant_s,
            0.002,
            0.5,
        );
        p.range(
            key(at, "max_command_speed_fraction"),
            self.max_command_speed_fraction,
            0.1,
            2.0,
        );
        p.range(key(at, "realtime_priority"), self.realtime_priority, 1, 99);
        p.range(
            key(at, "overlay_start_delay_ms"),
            self.overlay_start_delay_ms,
            0,
            600_000,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problems(section: &RobotSection) -> Vec<String> {
        let mut p = Problems::default();
        section.validate("robot", &mut p);
        p.0.iter().map(|p| p.key.clone()).collect()
    }

    #[test]
    fn robot_sim_must_be_scheduled_above_the_controller_when_both_are_real_time() {
        let mut section = RobotSection::default();
        assert!(problems(&section).is_empty());
        section.sim.realtime_priority = section.controller.realtime_priority;
        assert_eq!(problems(&section), ["robot.sim.realtime_priority"]);
        section.controller.realtime = RealtimeMode::Off;
        assert!(
            problems(&section).is_empty(),
            "no order without a real-time controller"
        );
    }
}
