//! Gains, limits and scan settings of the controller (config section `robot.control`).

use crate::kinematics::{IkParams, ToolParams};
use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;

/// Every gain and limit of the scan controller.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlParams {
    /// Control period: the FRI send period times the receive multiplier, s.
    pub cycle_s: f64,
    /// Centring gain `k_x` of `v_x = k_x e_x` (probe moves toward the target), 1/s.
    pub k_x_per_s: f64,
    /// Largest centring speed, m/s.
    pub max_lateral_speed_m_s: f64,
    /// Radius `R` of `theta_c = atan(d_c / R)`, m (the paper: 0.10 m).
    pub confidence_radius_m: f64,
    /// Visual-servoing gain of the orientation correction, `w_y = k_theta theta_c`, 1/s.
    pub k_theta_per_s: f64,
    /// Largest rotation rate about probe y, rad/s.
    pub max_angular_speed_rad_s: f64,
    /// Contact force set point during the scan, N.
    pub force_setpoint_n: f64,
    /// Force that ends the approach (contact detected), N.
    pub contact_force_n: f64,
    /// Rate at which the set point ramps from contact to scan force, N/s.
    pub force_ramp_n_per_s: f64,
    /// The scan starts once the force is within this of the set point, N.
    pub force_settle_tolerance_n: f64,
    /// Admittance along probe z, `v_z = a (F_set - F)`, m/(N s).
    pub force_admittance_m_per_n_s: f64,
    /// Largest speed along probe z under force control, m/s.
    pub max_force_speed_m_s: f64,
    /// Measured force above which the probe retracts at once, N.
    pub force_ceiling_n: f64,
    /// Cut-off of the first-order low-pass on the estimated tip wrench, Hz.
    pub force_filter_cutoff_hz: f64,
    /// Damping of `pinv(J^T)` in the wrench estimate (see `tip_wrench_from_external_torque`).
    pub wrench_estimate_damping: f64,
    /// Speed toward the surface along probe +z while approaching, m/s.
    pub approach_speed_m_s: f64,
    /// Advance speed along probe y while scanning, m/s.
    pub scan_speed_m_s: f64,
    /// Scan length along probe y, m (the paper's scans: 0.129 m).
    pub scan_length_m: f64,
    /// Retract speed along probe -z, m/s.
    pub retract_speed_m_s: f64,
    /// Retract distance, m.
    pub retract_distance_m: f64,
    /// Vision older than this (since its frame's capture) is not used for motion, ms. The
    /// newest mask is the one in use until the next arrives, so this is the frame-to-command
    /// budget (36 ms) plus one frame interval (33 ms at 30 Hz): with the budget alone, a mask
    /// that came in time would be dropped before the next one is due, and the scan would
    /// advance and centre only part of each frame interval.
    pub vision_max_age_ms: f64,
    /// Fraction of each joint's velocity limit a command step may use.
    pub velocity_safety_factor: f64,
    /// Lower corner of the box the probe tip must stay in, base frame, m.
    pub workspace_min_m: [f64; 3],
    /// Upper corner of that box, m.
    pub workspace_max_m: [f64; 3],
    /// The probe on the flange.
    pub tool: ToolParams,
    /// The per-cycle IK step. Its null-space gain acts every cycle, so it is small by default
    /// (1e-4 per cycle, about 0.05 rad/s of joint-limit avoidance at most).
    pub ik: IkParams,
}

impl Default for ControlParams {
    fn default() -> Self {
        ControlParams {
            cycle_s: 0.001,
            k_x_per_s: 1.0,
            max_lateral_speed_m_s: 0.01,
            confidence_radius_m: 0.10,
            k_theta_per_s: 0.5,
            max_angular_speed_rad_s: 0.2,
            force_setpoint_n: 5.0,
            contact_force_n: 1.0,
            force_ramp_n_per_s: 2.0,
            force_settle_tolerance_n: 0.3,
            force_admittance_m_per_n_s: 0.002,
            max_force_speed_m_s: 0.01,
            force_ceiling_n: 20.0,
            force_filter_cutoff_hz: 20.0,
            wrench_estimate_damping: 0.01,
            approach_speed_m_s: 0.005,
            scan_speed_m_s: 0.005,
            scan_length_m: 0.129,
            retract_speed_m_s: 0.01,
            retract_distance_m: 0.03,
            vision_max_age_ms: 70.0,
            velocity_safety_factor: 0.9,
            workspace_min_m: [-0.8, -0.8, 0.05],
            workspace_max_m: [0.8, 0.8, 1.2],
            tool: ToolParams::default(),
            ik: IkParams {
                null_space_gain: 1e-4,
                ..IkParams::default()
            },
        }
    }
}

impl Validate for ControlParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        let k = |field: &str| key(at, field);
        p.range(k("cycle_s"), self.cycle_s, 1e-4, 0.1);
        p.range(k("k_x_per_s"), self.k_x_per_s, 0.0, 20.0);
        p.range(
            k("max_lateral_speed_m_s"),
            self.max_lateral_speed_m_s,
            0.0,
            0.1,
        );
        p.range(
            k("confidence_radius_m"),
            self.confidence_radius_m,
            0.01,
            1.0,
        );
        p.range(k("k_theta_per_s"), self.k_theta_per_s, 0.0, 10.0);
        p.range(
            k("max_angular_speed_rad_s"),
            self.max_angular_speed_rad_s,
            0.0,
            1.0,
        );
        p.range(k("force_setpoint_n"), self.force_setpoint_n, 0.5, 30.0);
        p.range(k("contact_force_n"), self.contact_force_n, 0.05, 10.0);
        p.range(k("force_ramp_n_per_s"), self.force_ramp_n_per_s, 0.1, 50.0);
        p.range(
            k("force_settle_tolerance_n"),
            self.force_settle_tolerance_n,
            0.01,
            5.0,
        );
        p.range(
            k("force_admittance_m_per_n_s"),
            self.force_admittance_m_per_n_s,
            1e-5,
            0.05,
        );
        p.range(
            k("max_force_speed_m_s"),
            self.max_force_speed_m_s,
            1e-4,
            0.1,
        );
        p.range(k("force_ceiling_n"), self.force_ceiling_n, 1.0, 60.0);
        p.range(
            k("force_filter_cutoff_hz"),
            self.force_filter_cutoff_hz,
            0.1,
            500.0,
        );
        p.range(
            k("wrench_estimate_damping"),
            self.wrench_estimate_damping,
            1e-6,
            1.0,
        );
        p.range(k("approach_speed_m_s"), self.approach_speed_m_s, 1e-4, 0.05);
        p.range(k("scan_speed_m_s"), self.scan_speed_m_s, 0.0, 0.05);
        p.range(k("scan_length_m"), self.scan_length_m, 0.0, 0.5);
        p.range(k("retract_speed_m_s"), self.retract_speed_m_s, 1e-3, 0.1);
        p.range(k("retract_distance_m"), self.retract_distance_m, 0.0, 0.3);
        p.range(k("vision_max_age_ms"), self.vision_max_age_ms, 1.0, 1000.0);
        p.range(
            k("velocity_safety_factor"),
            self.velocity_safety_factor,
            0.01,
            1.0,
        );
        if self.contact_force_n >= self.force_setpoint_n {
            p.push(
                k("contact_force_n"),
                self.contact_force_n,
                format!("less than force_setpoint_n ({})", self.force_setpoint_n),
            );
        }
        if self.force_setpoint_n >= self.force_ceiling_n {
            p.push(
                k("force_ceiling_n"),
                self.force_ceiling_n,
                format!("more than force_setpoint_n ({})", self.force_setpoint_n),
            );
        }
        for axis in 0..3 {
            let (lo, hi) = (self.workspace_min_m[axis], self.workspace_max_m[axis]);
            p.range(k(&format!("workspace_min_m[{axis}]")), lo, -1.5, 1.5);
            p.range(k(&format!("workspace_max_m[{axis}]")), hi, -1.5, 1.5);
            if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                p.push(
                    k(&format!("workspace_max_m[{axis}]")),
                    hi,
                    format!("more than workspace_min_m[{axis}] ({lo})"),
                );
            }
        }
        self.tool.validate(&k("tool"), p);
        self.ik.validate(&k("ik"), p);
    }
}
