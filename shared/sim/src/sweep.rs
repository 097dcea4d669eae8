//! Scripted sweeps: the probe pose at time `t`, resting on the skin, with no robot.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use russ_core::validate::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};
use crate::phantom::Phantom;

const MM: f64 = 1e-3;

/// A straight sweep over the skin at constant speed.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SweepParams {
    /// Start point on the skin, phantom `(x, y)`, mm.
    pub start_mm: [f64; 2],
    /// End point on the skin, phantom `(x, y)`, mm.
    pub end_mm: [f64; 2],
    /// Probe speed along the skin (in `x, y`), mm/s.
    pub speed_mm_s: f64,
    /// How far the face centre is pressed below the undeformed skin, mm.
    pub press_depth_mm: f64,
    /// Rotation about the probe `y` axis away from the skin normal, degrees. Positive lifts the
    /// probe's `+x` edge (the high image columns) off the skin.
    pub tilt_deg: f64,
}

impl Default for SweepParams {
    fn default() -> Self {
        SweepParams {
            start_mm: [-1.0, 30.0],
            end_mm: [-1.0, 160.0],
            speed_mm_s: 10.0,
            press_depth_mm: 2.0,
            tilt_deg: 0.0,
        }
    }
}

impl Validate for SweepParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        for (name, point) in [("start_mm", self.start_mm), ("end_mm", self.end_mm)] {
            p.range(key(at, &format!("{name}[0]")), point[0], -40.0, 40.0);
            p.range(key(at, &format!("{name}[1]")), point[1], 0.0, 400.0);
        }
        let length = (self.end_mm[0] - self.start_mm[0]).hypot(self.end_mm[1] - self.start_mm[1]);
        if length < 1.0 {
            p.push(
                key(at, "end_mm"),
                length,
                "at least 1 mm away from start_mm",
            );
        }
        p.range(key(at, "speed_mm_s"), self.speed_mm_s, 0.1, 200.0);
        p.range(key(at, "press_depth_mm"), self.press_depth_mm, 0.0, 8.0);
        p.range(key(at, "tilt_deg"), self.tilt_deg, -45.0, 45.0);
    }
}

/// Pose (probe -> phantom) of a probe resting at skin point `(x, y)` (m): `z` along the inward
/// smooth-skin normal, `y` along `heading` (phantom `x, y` direction) projected onto the skin,
/// the face centre `press_m` below the skin, then rotated by `tilt_rad` about probe `y`.
/// `None` beyond the ends of the phantom.
pub fn resting_pose(
    phantom: &Phantom,
    x: f64,
    y: f64,
    heading: [f64; 2],
    press_m: f64,
    tilt_rad: f64,
) -> Option<Isometry3<f64>> {
    let height = phantom.skin_height_m(x, y)?;
    let z_axis = -phantom.skin().smooth_normal(x, y).into_inner();
    let h = Vector3::new(heading[0], heading[1], 0.0);
    let y_axis = (h - z_axis * z_axis.dot(&h)).try_normalize(1e-12)?;
    let x_axis = y_axis.cross(&z_axis);
    let frame = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_axis, y_axis, z_axis]));
    let rotation = UnitQuaternion::from_rotation_matrix(&frame)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt_rad);
    let tip = Vector3::new(x, y, height) + z_axis * press_m;
    Some(Isometry3::from_parts(Translation3::from(tip), rotation))
}

/// A validated sweep over one phantom.
#[derive(Debug, Clone)]
pub struct Sweep {
    params: SweepParams,
    length_m: f64,
}

impl Sweep {
    /// Validates the parameters and checks both ends lie on the phantom's skin.
    pub fn new(params: &SweepParams, phantom: &Phantom) -> Result<Sweep, SimError> {
        let mut problems = Problems::default();
        params.validate("sweep", &mut problems);
        check(problems)?;
        for [x_mm, y_mm] in [params.start_mm, params.end_mm] {
            if phantom.skin_height_m(x_mm * MM, y_mm * MM).is_none() {
                return Err(SimError::OffPhantom { x_mm, y_mm });
            }
        }
        let length_m = (params.end_mm[0] - params.start_mm[0])
            .hypot(params.end_mm[1] - params.start_mm[1])
            * MM;
        Ok(Sweep {
            params: params.clone(),
            length_m,
        })
    }

    /// Time from start to end, s.
    pub fn duration_s(&self) -> f64 {
        self.length_m / (self.params.speed_mm_s * MM)
    }

    /// Probe pose at time `t_s` (clamped to the sweep), resting on the skin.
    pub fn pose_at(&self, phantom: &Phantom, t_s: f64) -> Isometry3<f64> {
        let s = (t_s / self.duration_s()).clamp(0.0, 1.0);
        let [x0, y0] = self.params.start_mm;
        let [x1, y1] = self.params.end_mm;
        let x = (x0 + (x1 - x0) * s) * MM;
        let y = (y0 + (y1 - y0) * s) * MM;
        resting_pose(
            phantom,
            x,
            y,
            [x1 - x0, y1 - y0],
            self.params.press_depth_mm * MM,
            self.params.tilt_deg.to_radians(),
        )
        // Both ends were checked to lie on the segment, and the segment is convex in y, so
        // every point between them does; the heading is non-zero (length >= 1 mm).
        .expect("sweep points lie on the phantom")
    }

    /// The parameters.
    pub fn params(&self) -> &SweepParams {
        &self.params
    }
}
