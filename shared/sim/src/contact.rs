//! Probe face / skin contact: per-scan-line contact fraction and the contact wrench.
//!
//! The probe face is a rectangle `aperture x elevation` in the probe `z = 0` plane, sampled on a
//! grid (scan lines x elevation samples). At each sample the *penetration* is how far the face
//! point lies below the undeformed skin, `h(x, y) - z` (vertical, in the phantom frame). Tissue
//! deformation is not simulated: the image and the forces use the undeformed geometry, which
//! is accurate for the 1-3 mm indentations of a scan.
//!
//! Both the renderer (dark scan lines) and the robot simulator (external force) use
//! [`for_each_face_sample`], so what the image shows and what the robot feels agree.
//!
//! # Soft-tissue model
//! Each sample carries an equal share `1/N` of the face. Its normal force is
//! `f_i = (k d_i (1 + d_i / d_s) + c d'_i) / N`, clamped at zero (tissue pushes, never pulls),
//! where `d_i > 0` is the normal penetration, `d'_i` its rate from the probe velocity, `k` the
//! small-strain stiffness (N/m, for the whole face), `d_s` the stiffening depth (soft tissue
//! stiffens as it compresses) and `c` the damping (N s/m). With the defaults, 2 mm of uniform
//! indentation (the default sweep's press) gives about 5.4 N. Friction is Coulomb, regularised by the sliding speed:
//! `f_t = -mu f_i v_t / sqrt(|v_t|^2 + v_0^2)`, so it is smooth at rest and saturates at
//! `mu f_i` when sliding faster than `v_0`.

use nalgebra::{Isometry3, Point3, Vector3};
use russ_core::validate::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};
use crate::phantom::Phantom;
use crate::probe::ProbeParams;

/// Visits every face sample: `visit(scan_line, point_m, penetration_m)`, where `point_m` is in
/// the phantom frame and `penetration_m` is `None` beyond the ends of the phantom segment
/// (no tissue there). `lines` scan lines are spread evenly over the aperture.
#[inline]
pub fn for_each_face_sample(
    phantom: &Phantom,
    probe: &ProbeParams,
    pose: &Isometry3<f64>,
    lines: usize,
    mut visit: impl FnMut(usize, Point3<f64>, Option<f64>),
) {
    for line in 0..lines {
        let x = probe.line_x_m(line, lines);
        for k in 0..probe.elevation_samples {
            let p = pose * Point3::new(x, probe.elevation_y_m(k), 0.0);
            let pen = phantom.skin_height_m(p.x, p.y).map(|h| h - p.z);
            visit(line, p, pen);
        }
    }
}

/// Fraction of each scan line's face samples that touch the skin (penetration >= 0), written to
/// `out` (one value in [0, 1] per scan line; `out.len()` scan lines over the aperture).
pub fn contact_profile(
    phantom: &Phantom,
    probe: &ProbeParams,
    pose: &Isometry3<f64>,
    out: &mut [f32],
) {
    out.fill(0.0);
    let share = 1.0 / probe.elevation_samples as f32;
    let lines = out.len();
    for_each_face_sample(phantom, probe, pose, lines, |line, _, pen| {
        if pen.is_some_and(|d| d >= 0.0) {
            out[line] += share;
        }
    });
}

/// Parameters of the soft-tissue contact model (see the module doc for the law).
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ContactParams {
    /// Small-strain normal stiffness of the tissue under the whole face, N/m.
    pub stiffness_n_per_m: f64,
    /// Indentation at which the stiffness has doubled, mm.
    pub stiffening_depth_mm: f64,
    /// Normal damping for the whole face, N s/m.
    pub damping_n_s_per_m: f64,
    /// Coulomb friction coefficient probe/skin, 1.
    pub friction_coefficient: f64,
    /// Sliding speed below which friction is viscous (regularisation), mm/s.
    pub friction_velocity_mm_s: f64,
    /// Scan lines sampled across the aperture for the wrench, 1.
    pub lateral_samples: usize,
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            stiffness_n_per_m: 1800.0,
            stiffening_depth_mm: 4.0,
            damping_n_s_per_m: 30.0,
            friction_coefficient: 0.3,
            friction_velocity_mm_s: 2.0,
            lateral_samples: 32,
        }
    }
}

impl Validate for ContactParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(
            key(at, "stiffness_n_per_m"),
            self.stiffness_n_per_m,
            100.0,
            50_000.0,
        );
        p.range(
            key(at, "stiffening_depth_mm"),
            self.stiffening_depth_mm,
            0.5,
            50.0,
        );
        p.range(
            key(at, "damping_n_s_per_m"),
            self.damping_n_s_per_m,
            0.0,
            1000.0,
        );
        p.range(
            key(at, "friction_coefficient"),
            self.friction_coefficient,
            0.0,
            2.0,
        );
        p.range(
            key(at, "friction_velocity_mm_s"),
            self.friction_velocity_mm_s,
            0.01,
            100.0,
        );
        p.range(key(at, "lateral_samples"), self.lateral_samples, 2, 1024);
    }
}

/// Velocity of the probe tip in the phantom frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Twist {
    /// Linear velocity of the tip, m/s.
    pub linear_m_s: Vector3<f64>,
    /// Angular velocity, rad/s.
    pub angular_rad_s: Vector3<f64>,
}

/// Result of one contact evaluation: the wrench the skin applies to the probe.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactState {
    /// Total force on the probe, phantom frame, N.
    pub force_n: Vector3<f64>,
    /// Torque on the probe about the tip, phantom frame, N m.
    pub torque_nm: Vector3<f64>,
    /// Sum of the normal (pressure) forces, N (>= 0).
    pub normal_force_n: f64,
    /// Largest penetration over the face, m (negative: the nearest face point is this far above
    /// the skin).
    pub max_penetration_m: f64,
    /// Fraction of the face samples touching the skin, 1.
    pub contact_fraction: f64,
}

/// Contact model of one probe on the phantom; validated once, then evaluated every cycle
/// without allocation.
#[derive(Debug, Clone)]
pub struct ContactModel {
    probe: ProbeParams,
    params: ContactParams,
}

impl ContactModel {
    /// Validates both parameter sets.
    pub fn new(probe: &ProbeParams, params: &ContactParams) -> Result<ContactModel, SimError> {
        let mut problems = Problems::default();
        probe.validate("sim.probe", &mut problems);
        params.validate("sim.contact", &mut problems);
        check(problems)?;
        Ok(ContactModel {
            probe: *probe,
            params: params.clone(),
        })
    }

    /// Wrench at the tip for the probe at `pose` (probe -> phantom) moving with `twist`.
    pub fn wrench(&self, phantom: &Phantom, pose: &Isometry3<f64>, twist: &Twist) -> ContactState {
        let p = &self.params;
        let n = (p.lateral_samples * self.probe.elevation_samples) as f64;
        let k = p.stiffness_n_per_m / n;
        let c = p.damping_n_s_per_m / n;
        let d_s = p.stiffening_depth_mm * 1e-3;
        let v0 = p.friction_velocity_mm_s * 1e-3;
        let tip = pose.translation.vector;
        let mut state = ContactState {
            max_penetration_m: f64::NEG_INFINITY,
            ..ContactState::default()
        };
        let mut touching = 0usize;
        for_each_face_sample(
            phantom,
            &self.probe,
            pose,
            p.lateral_samples,
            |_, point, pen| {
                let Some(vertical) = pen else { return };
                let Some(normal) = phantom.skin_normal(point.x, point.y) else {
                    return;
                };
                let depth = vertical * normal.z;
                state.max_penetration_m = state.max_penetration_m.max(depth);
                if depth < 0.0 {
                    return;
                }
                touching += 1;
                let lever = point.coords - tip;
                let velocity = twist.linear_m_s + twist.angular_rad_s.cross(&lever);
                let normal_speed = velocity.dot(&normal);
                let pressure = (k * depth * (1.0 + depth / d_s) - c * normal_speed).max(0.0);
                let sliding = velocity - normal.into_inner() * normal_speed;
                let friction = -sliding * (p.friction_coefficient * pressure)
                    / (sliding.norm_squared() + v0 * v0).sqrt();
                let f = normal.into_inner() * pressure + friction;
                state.force_n += f;
                state.torque_nm += lever.cross(&f);
                state.normal_force_n += pressure;
            },
        );
        state.contact_fraction = touching as f64 / n;
        state
    }
}
