//! One full scan-controller step (force estimate, scan laws, target, IK step, guards) in the
//! Scan phase, with fresh vision.
//!
//! `cargo run --release -p russ-bench --bin control_step`

use russ_robot::control::{ControlParams, Controller, RobotMeasurement, ScanPhase, VisionInput};
use russ_robot::fri::SessionState;
use russ_robot::kinematics::{IkParams, Kinematics};
use russ_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use std::hint::black_box;

fn main() {
    let params = ControlParams::default();
    let kinematics = Kinematics::new(&params.tool);
    let probe_down = Isometry3::from_parts(
        Translation3::new(0.55, 0.0, 0.25),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let seed = [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0];
    let mut q = kinematics
        .solve_ik(&seed, &probe_down, &IkParams::default())
        .expect("probe-down pose reachable");
    // Tissue plane 2 mm below the tip start, 1000 N/m; ideal position control.
    let surface_z = 0.248;
    let mut controller = Controller::new(params);
    controller.start();
    let mut now_ns = 1_000_000_000u64;
    let measure = |q: &[f64; 7]| {
        let depth = (surface_z - kinematics.tip_pose(q).translation.z).max(0.0);
        let wrench = Vector6::new(0.0, 0.0, 1000.0 * depth, 0.0, 0.0, 0.0);
        RobotMeasurement {
            joint_position_rad: *q,
            external_torque_nm: kinematics.external_torque_from_tip_wrench(q, &wrench),
            session_state: SessionState::CommandingActive,
        }
    };
    let vision = |now_ns: u64| VisionInput {
        capture_ns: now_ns - 10_000_000,
        lateral_error_m: 0.001,
        confidence_offset_m: 0.002,
    };
    while controller.phase() != ScanPhase::Scan {
        let m = measure(&q);
        q = controller
            .step(&m, Some(&vision(now_ns)), now_ns)
            .expect("finite");
        now_ns += 1_000_000;
        assert!(now_ns < 60_000_000_000, "scan phase not reached");
    }
    let measurement = measure(&q);
    let input = vision(now_ns);
    russ_bench::measure("controller step (scan phase)", 1_000, 20_000, || {
        black_box(
            controller
                .step(black_box(&measurement), Some(&input), now_ns)
                .expect("finite"),
        );
    });
}
