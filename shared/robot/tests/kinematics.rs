//! Forward kinematics, Jacobian and IK of the iiwa 7 R800.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_robot::kinematics::{
    IkError, IkParams, JOINT_POSITION_LIMITS_RAD, JointArray, Kinematics, ToolParams, flange_pose,
    pose_error,
};

fn random_joints(rng: &mut ChaCha8Rng, fraction_of_range: f64) -> JointArray {
    std::array::from_fn(|i| {
        let limit = JOINT_POSITION_LIMITS_RAD[i] * fraction_of_range;
        rng.random_range(-limit..limit)
    })
}

fn within_limits(q: &JointArray) -> bool {
    q.iter()
        .zip(JOINT_POSITION_LIMITS_RAD)
        .all(|(q, limit)| q.abs() <= limit)
}

#[test]
fn zero_pose_puts_the_flange_straight_up_at_1_266_m() {
    let flange = flange_pose(&[0.0; 7]);
    let p = flange.translation.vector;
    assert!((p - Vector3::new(0.0, 0.0, 1.266)).norm() < 1e-12, "{p}");
    // Flange z points up, so the default probe tip is 0.15 m higher still.
    let tip = Kinematics::default().tip_pose(&[0.0; 7]);
    assert!((tip.translation.z - 1.416).abs() < 1e-12);
    assert!((tip.rotation * Vector3::z() - Vector3::z()).norm() < 1e-12);
}

#[test]
fn elbow_bent_by_90_deg_moves_the_wrist_sideways() {
    // Joint 4 at -90 deg folds the forearm (0.40 m + 0.126 m flange) horizontal at 0.74 m height.
    let mut q = [0.0; 7];
    q[3] = -std::f64::consts::FRAC_PI_2;
    let p = flange_pose(&q).translation.vector;
    assert!((p.z - 0.74).abs() < 1e-12, "{p}");
    assert!(
        ((p.x * p.x + p.y * p.y).sqrt() - 0.526).abs() < 1e-12,
        "{p}"
    );
}

#[test]
fn jacobian_matches_finite_differences() {
    let kinematics = Kinematics::new(&ToolParams {
        translation_m: [0.01, -0.02, 0.15],
        rotation_rpy_rad: [0.1, -0.2, 0.3],
    });
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let h = 1e-6;
    for _ in 0..50 {
        let q = random_joints(&mut rng, 0.9);
        let (pose, jacobian) = kinematics.tip_pose_and_jacobian(&q);
        for joint in 0..7 {
            let mut q_plus = q;
            q_plus[joint] += h;
            let numeric = pose_error(&pose, &kinematics.tip_pose(&q_plus)) / h;
            let analytic = jacobian.column(joint);
            assert!(
                (numeric - analytic).norm() < 1e-5,
                "joint {joint}: {numeric} vs {analytic}"
            );
        }
    }
}

#[test]
fn ik_round_trips_random_reachable_poses() {
    let kinematics = Kinematics::default();
    let params = IkParams::default();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for case in 0..200 {
        let q_true = random_joints(&mut rng, 0.8);
        let target = kinematics.tip_pose(&q_true);
        let seed: JointArray = std::array::from_fn(|i| q_true[i] + rng.random_range(-0.3..0.3));
        let q = kinematics
            .solve_ik(&seed, &target, &params)
            .unwrap_or_else(|e| panic!("case {case}: {q_true:?} {seed:?} {e}"));
        let error = pose_error(&kinematics.tip_pose(&q), &target);
        assert!(error.fixed_rows::<3>(0).norm() < 1e-5, "case {case}");
        assert!(error.fixed_rows::<3>(3).norm() < 1e-4, "case {case}");
        assert!(within_limits(&q), "case {case}");
    }
}

#[test]
fn ik_toward_an_unreachable_target_stays_within_limits() {
    let kinematics = Kinematics::default();
    let params = IkParams {
        max_iterations: 100,
        ..IkParams::default()
    };
    let far = Isometry3::from_parts(Translation3::new(3.0, 0.0, 0.5), UnitQuaternion::identity());
    match kinematics.solve_ik(&[0.3; 7], &far, &params) {
        Err(IkError::NotConverged {
            joint_position_rad,
            position_error_m,
            ..
        }) => {
            // The arm reaches at most about 1.4 m from the shoulder.
            assert!(position_error_m > 1.0);
            assert!(within_limits(&joint_position_rad));
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
    assert_eq!(
        kinematics.solve_ik(&[f64::NAN; 7], &far, &params),
        Err(IkError::NonFiniteInput)
    );
}

#[test]
fn ik_step_is_bounded_and_null_space_moves_away_from_limits() {
    let kinematics = Kinematics::default();
    let params = IkParams::default();
    let q: JointArray = [0.2, 0.4, 2.8, -1.0, 0.3, 0.8, 0.1];
    // Target = current pose: the task part is zero, only the limit gradient acts.
    let target = kinematics.tip_pose(&q);
    let step = kinematics.ik_step(&q, &target, &params);
    let next = step.joint_position_rad;
    // Joint 3 sits at 2.8 rad of its 2.97 rad limit and is pulled back.
    assert!(next[2] < q[2]);
    // ... without moving the tip (to first order).
    let error = pose_error(&kinematics.tip_pose(&next), &target);
    assert!(error.norm() < 1e-3, "{error}");
    // A far target gives a step no larger than max_joint_step_rad.
    let far = target * Translation3::new(0.0, 0.0, 0.5);
    let step = kinematics.ik_step(&q, &far, &params);
    for (next, now) in step.joint_position_rad.iter().zip(q) {
        assert!((next - now).abs() <= params.max_joint_step_rad + 1e-12);
    }
}

#[test]
fn wrench_to_torque_and_back() {
    let kinematics = Kinematics::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        let q = random_joints(&mut rng, 0.7);
        let wrench = Vector6::from_fn(|_, _| rng.random_range(-10.0..10.0));
        let torque = kinematics.external_torque_from_tip_wrench(&q, &wrench);
        // Virtual work: tau . dq == w . (J dq).
        let jacobian = kinematics.jacobian(&q);
        let dq = nalgebra::SMatrix::<f64, 7, 1>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let tau = nalgebra::SMatrix::<f64, 7, 1>::from(torque);
        assert!((tau.dot(&dq) - wrench.dot(&(jacobian * dq))).abs() < 1e-9);
        let estimated = Kinematics::tip_wrench_from_external_torque(&jacobian, &torque, 1e-6);
        // Away from singularities the estimate recovers the wrench.
        if (jacobian * jacobian.transpose()).determinant() > 1e-6 {
            assert!(
                (estimated - wrench).norm() < 1e-4,
                "{estimated} vs {wrench}"
            );
        }
    }
}

#[test]
fn tool_params_validate_and_parse() {
    use russ_core::validate::{Problems, Validate};
    let tool: ToolParams = toml::from_str("translation_m = [0.0, 0.0, 0.2]").unwrap();
    assert_eq!(tool.translation_m, [0.0, 0.0, 0.2]);
    let mut problems = Problems::default();
    ToolParams {
        translation_m: [0.0, 0.0, 2.0],
        ..ToolParams::default()
    }
    .validate("robot.tool", &mut problems);
    assert_eq!(problems.0.len(), 1);
    assert_eq!(problems.0[0].key, "robot.tool.translation_m[2]");
    assert!(toml::from_str::<ToolParams>("length = 1.0").is_err());
}
