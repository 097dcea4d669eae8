//! `[robot]`: the FRI link, the iiwa's tool and IK, control laws and guards.

use russ_core::validate::{Problems, Validate, key};
use russ_robot::control::ControlParams;
use russ_robot::kinematics::{IkParams, ToolParams};
use russ_robot::session::RobotSessionParams;
use serde::Deserialize;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSection {
    pub tool: ToolParams,
    pub ik: IkParams,
    pub control: ControlParams,
    /// The simulated robot's FRI session behaviour (robot-sim only).
    pub session: RobotSessionParams,
}

impl Validate for RobotSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.tool.validate(&key(at, "tool"), p);
        self.ik.validate(&key(at, "ik"), p);
        self.control.validate(&key(at, "control"), p);
        self.session.validate(&key(at, "session"), p);
    }
}
