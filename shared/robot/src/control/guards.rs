//! Guards every outgoing joint command passes, and the counters of their interventions.

use crate::kinematics::{JOINT_POSITION_LIMITS_RAD, JOINT_VELOCITY_LIMITS_RAD_S, JointArray};
use nalgebra::Vector3;

/// How often each guard intervened (plain counters, read by telemetry).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GuardCounters {
    /// Cycles whose joint step was scaled down to the velocity limit.
    pub velocity_clamps: u64,
    /// Cycles in which a joint was held off its position limit.
    pub position_limit_clamps: u64,
    /// Cycles in which the probe target was pulled back into the workspace box.
    pub workspace_clamps: u64,
    /// Retracts triggered by the force ceiling.
    pub force_ceiling_retracts: u64,
    /// Scan cycles without fresh vision (x, y and rotation held).
    pub stale_vision_holds: u64,
    /// Re-seeds of the command from the measured joints (session changes).
    pub reseeds: u64,
    /// Measurements refused as non-finite.
    pub invalid_measurements: u64,
}

/// Limits one joint command step: first the velocity limit, then the position limits.
///
/// * velocity: the step from `previous` is scaled as a whole so that no joint moves more than
///   `safety * v_max * dt` (scaling keeps the Cartesian direction of the step);
/// * position: each joint stays `v_max * dt` inside its limit, so that even a full-speed step
///   of the next cycle cannot cross it.
pub fn guard_joint_step(
    previous: &JointArray,
    desired: &mut JointArray,
    cycle_s: f64,
    safety: f64,
    counters: &mut GuardCounters,
) {
    let mut scale: f64 = 1.0;
    for i in 0..7 {
        let allowed = safety * JOINT_VELOCITY_LIMITS_RAD_S[i] * cycle_s;
        let step = (desired[i] - previous[i]).abs();
        if step > allowed {
            scale = scale.min(allowed / step);
        }
    }
    if scale < 1.0 {
        counters.velocity_clamps += 1;
        for i in 0..7 {
            desired[i] = previous[i] + (desired[i] - previous[i]) * scale;
        }
    }
    let mut clamped = false;
    for i in 0..7 {
        let limit = JOINT_POSITION_LIMITS_RAD[i] - JOINT_VELOCITY_LIMITS_RAD_S[i] * cycle_s;
        if desired[i].abs() > limit {
            desired[i] = desired[i].clamp(-limit, limit);
            clamped = true;
        }
    }
    if clamped {
        counters.position_limit_clamps += 1;
    }
}

/// Clamps `position` into the box `[min, max]`; true when it had to.
pub fn clamp_to_workspace(position: &mut Vector3<f64>, min: &[f64; 3], max: &[f64; 3]) -> bool {
    let mut clamped = false;
    for axis in 0..3 {
        let value = position[axis].clamp(min[axis], max[axis]);
        clamped |= value != position[axis];
        position[axis] = value;
    }
    clamped
}
