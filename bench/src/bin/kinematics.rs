//! iiwa 7 R800 kinematics: tip pose + Jacobian, one IK step, a full IK solve.
//!
//! `cargo run --release -p russ-bench --bin kinematics`

use russ_robot::kinematics::{IkParams, Kinematics};
use russ_robot::nalgebra::Translation3;
use std::hint::black_box;

fn main() {
    let kinematics = Kinematics::default();
    let params = IkParams::default();
    let q = [0.1, 0.6, -0.2, -1.4, 0.3, 1.1, 0.2];
    russ_bench::measure("tip pose + jacobian", 10_000, 200_000, || {
        black_box(kinematics.tip_pose_and_jacobian(black_box(&q)));
    });
    // A 1 kHz cycle's worth of motion: 10 um.
    let target = kinematics.tip_pose(&q) * Translation3::new(1e-5, 0.0, 0.0);
    russ_bench::measure("ik step (10 um target)", 10_000, 200_000, || {
        black_box(kinematics.ik_step(black_box(&q), &target, &params));
    });
    let far = kinematics.tip_pose(&q) * Translation3::new(0.05, -0.03, 0.02);
    russ_bench::measure("solve_ik (5 cm target)", 100, 5_000, || {
        black_box(kinematics.solve_ik(black_box(&q), &far, &params).ok());
    });
}
