//! The scan controller in closed loop with an ideal position-controlled arm (measured = last
//! command) pressing on a linear-spring tissue model, plus its guards one by one.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use russ_robot::control::{
    ControlError, ControlParams, Controller, GuardCounters, RobotMeasurement, ScanPhase,
    VisionInput, guard_joint_step,
};
use russ_robot::fri::SessionState;
use russ_robot::kinematics::{
    IkParams, JOINT_POSITION_LIMITS_RAD, JOINT_VELOCITY_LIMITS_RAD_S, JointArray, Kinematics,
};

/// Closed-loop tests run the controller at 250 Hz: the laws are the same, the test is four
/// times faster than at 1 kHz (this crate's tests build without optimisation).
const CYCLE_S: f64 = 0.004;
const CYCLE_NS: u64 = 4_000_000;

/// Default parameters at the test cycle, with a short ramp, scan and retract.
fn test_params() -> ControlParams {
    ControlParams {
        cycle_s: CYCLE_S,
        force_ramp_n_per_s: 10.0,
        approach_speed_m_s: 0.01,
        scan_length_m: 0.01,
        retract_speed_m_s: 0.02,
        retract_distance_m: 0.01,
        ..ControlParams::default()
    }
}

/// Tissue: a horizontal skin plane at `surface_z_m` acting as a spring of `stiffness_n_m`.
struct Tissue {
    surface_z_m: f64,
    stiffness_n_m: f64,
}

impl Tissue {
    /// Force the tissue applies on the probe tip, base frame, N.
    fn wrench(&self, tip: &Isometry3<f64>) -> Vector6<f64> {
        let depth = (self.surface_z_m - tip.translation.z).max(0.0);
        Vector6::new(0.0, 0.0, self.stiffness_n_m * depth, 0.0, 0.0, 0.0)
    }
}

/// Joint positions with the probe pointing straight down, tip at (0.55, 0, height).
fn probe_down_at(kinematics: &Kinematics, height_m: f64) -> JointArray {
    let target = Isometry3::from_parts(
        Translation3::new(0.55, 0.0, height_m),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    kinematics
        .solve_ik(
            &[0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0],
            &target,
            &IkParams::default(),
        )
        .expect("probe-down pose reachable")
}

struct Loop {
    controller: Controller,
    kinematics: Kinematics,
    tissue: Tissue,
    q: JointArray,
    now_ns: u64,
    session: SessionState,
}

impl Loop {
    fn new(params: ControlParams, stiffness_n_m: f64) -> Self {
        let kinematics = Kinematics::new(&params.tool);
        let q = probe_down_at(&kinematics, 0.26);
        Loop {
            controller: Controller::new(params),
            kinematics,
            tissue: Tissue {
                surface_z_m: 0.25,
                stiffness_n_m,
            },
            q,
            now_ns: 1_000_000_000,
            session: SessionState::CommandingActive,
        }
    }

    fn measurement(&self) -> RobotMeasurement {
        let wrench = self.tissue.wrench(&self.kinematics.tip_pose(&self.q));
        RobotMeasurement {
            joint_position_rad: self.q,
            external_torque_nm: self
                .kinematics
                .external_torque_from_tip_wrench(&self.q, &wrench),
            session_state: self.session,
        }
    }

    fn force_n(&self) -> f64 {
        self.tissue.wrench(&self.kinematics.tip_pose(&self.q)).z
    }

    fn tip(&self) -> Isometry3<f64> {
        self.kinematics.tip_pose(&self.q)
    }

    /// One cycle; `vision_age_ns` None means no vision at all.
    fn cycle(&mut self, vision: Option<(u64, f64, f64)>) -> JointArray {
        let vision = vision.map(|(age, lateral, confidence)| VisionInput {
            capture_ns: self.now_ns - age,
            lateral_error_m: lateral,
            confidence_offset_m: confidence,
        });
        let measurement = self.measurement();
        let command = self
            .controller
            .step(&measurement, vision.as_ref(), self.now_ns)
            .unwrap();
        let previous = self.q;
        self.q = command;
        for i in 0..7 {
            let step = (command[i] - previous[i]).abs();
            assert!(
                step <= JOINT_VELOCITY_LIMITS_RAD_S[i] * CYCLE_S + 1e-12,
                "joint {i}: {step}"
            );
            assert!(command[i].abs() < JOINT_POSITION_LIMITS_RAD[i]);
        }
        self.now_ns += CYCLE_NS;
        command
    }

    /// Runs until the phase is `phase` (or panics after `max_cycles`).
    fn run_until(&mut self, phase: ScanPhase, max_cycles: usize, vision: Option<(u64, f64, f64)>) {
        for _ in 0..max_cycles {
            if self.controller.phase() == phase {
                return;
            }
            self.cycle(vision);
        }
        panic!(
            "phase {phase:?} not reached, still {:?}",
            self.controller.phase()
        );
    }
}

const CENTRED: Option<(u64, f64, f64)> = Some((10_000_000, 0.0, 0.0));

#[test]
fn scan_runs_through_every_phase_and_holds_the_force() {
    for stiffness in [500.0, 2000.0] {
        let mut sim = Loop::new(test_params(), stiffness);
        sim.cycle(CENTRED);
        assert_eq!(sim.controller.phase(), ScanPhase::Idle);
        sim.controller.start();
        sim.run_until(ScanPhase::Contact, 500, CENTRED);
        sim.run_until(ScanPhase::Scan, 2_000, CENTRED);
        let start = sim.tip();
        let mut worst_error: f64 = 0.0;
        for _ in 0..400 {
            sim.cycle(CENTRED);
            worst_error = worst_error.max((sim.force_n() - 5.0).abs());
        }
        assert!(
            worst_error < 0.3,
            "k = {stiffness}: force error {worst_error} N"
        );
        // The probe advanced 400 cycles * 4 ms * 5 mm/s = 8 mm along its y (base -y for a
        // probe pointing down) and not sideways.
        let moved = sim.tip().translation.vector - start.translation.vector;
        assert!((moved.y + 0.008).abs() < 5e-4, "k = {stiffness}: {moved}");
        assert!(moved.x.abs() < 1e-4);
        sim.run_until(ScanPhase::Retract, 200, CENTRED);
        sim.run_until(ScanPhase::Done, 1_000, CENTRED);
        assert!(sim.force_n() == 0.0, "retracted off the surface");
        assert_eq!(sim.controller.counters().force_ceiling_retracts, 0);
    }
}

#[test]
fn centring_and_confidence_correction_move_the_probe_the_right_way() {
    let mut sim = Loop::new(test_params(), 1000.0);
    sim.controller.start();
    sim.run_until(ScanPhase::Scan, 2_000, CENTRED);
    let start = sim.tip();
    // Target 5 mm to +x in the image, confidence centreline 10 mm to +x.
    for _ in 0..50 {
        sim.cycle(Some((5_000_000, 0.005, 0.01)));
    }
    let end = sim.tip();
    let moved_in_probe =
        start.rotation.inverse() * (end.translation.vector - start.translation.vector);
    // The probe moves toward the target (image x runs along probe +x).
    assert!(moved_in_probe.x > 5e-4, "v_x = k_x e_x: {moved_in_probe}");
    // Rotation about probe +y by a positive angle.
    let turn = (start.rotation.inverse() * end.rotation).scaled_axis();
    assert!(turn.y > 0.005, "{turn}");
    assert!(turn.x.abs() < 1e-3 && turn.z.abs() < 1e-3, "{turn}");
}

#[test]
fn contact_centres_the_target_while_the_force_ramps_without_advancing_or_turning() {
    let mut sim = Loop::new(test_params(), 1000.0);
    sim.controller.start();
    sim.run_until(ScanPhase::Contact, 500, None);
    let start = sim.tip();
    // Target 5 mm to +x in the image (and a confidence offset, which contact leaves alone).
    for _ in 0..50 {
        sim.cycle(Some((5_000_000, 0.005, 0.01)));
        assert_eq!(sim.controller.phase(), ScanPhase::Contact);
    }
    let end = sim.tip();
    let moved_in_probe =
        start.rotation.inverse() * (end.translation.vector - start.translation.vector);
    assert!(moved_in_probe.x > 5e-4, "v_x = k_x e_x: {moved_in_probe}");
    assert!(
        moved_in_probe.y.abs() < 1e-5,
        "advanced in contact: {moved_in_probe}"
    );
    assert_eq!(sim.controller.scanned_m(), 0.0);
    let turn = (start.rotation.inverse() * end.rotation).scaled_axis();
    assert!(turn.norm() < 1e-6, "turned in contact: {turn}");
    // Without vision, contact only presses.
    let before = sim.tip();
    for _ in 0..20 {
        sim.cycle(None);
    }
    let moved =
        before.rotation.inverse() * (sim.tip().translation.vector - before.translation.vector);
    assert!(moved.x.abs() < 1e-6 && moved.y.abs() < 1e-6, "{moved}");
}

#[test]
fn stale_or_missing_vision_holds_x_y_and_rotation_but_keeps_force() {
    let mut sim = Loop::new(test_params(), 1000.0);
    sim.controller.start();
    sim.run_until(ScanPhase::Scan, 2_000, CENTRED);
    let before = sim.tip();
    let holds = sim.controller.counters().stale_vision_holds;
    // Push the surface 2 mm deeper: the force loop must follow while x and y stay.
    sim.tissue.surface_z_m -= 0.002;
    let too_old_ns = ((test_params().vision_max_age_ms + 5.0) * 1e6) as u64;
    for cycle in 0..500 {
        // Older than the controller uses, with a large error, or nothing at all.
        let vision = if cycle % 2 == 0 {
            Some((too_old_ns, 0.01, 0.02))
        } else {
            None
        };
        sim.cycle(vision);
    }
    let after = sim.tip();
    let moved = after.translation.vector - before.translation.vector;
    assert!(moved.x.abs() < 1e-5 && moved.y.abs() < 1e-5, "{moved}");
    assert!((before.rotation.inverse() * after.rotation).angle() < 1e-5);
    assert!(
        moved.z < -0.0015,
        "force control followed the surface: {moved}"
    );
    assert!((sim.force_n() - 5.0).abs() < 0.3);
    assert_eq!(sim.controller.counters().stale_vision_holds - holds, 500);
    assert_eq!(sim.controller.phase(), ScanPhase::Scan);
}

#[test]
fn force_ceiling_retracts() {
    let mut sim = Loop::new(test_params(), 1000.0);
    sim.controller.start();
    sim.run_until(ScanPhase::Scan, 2_000, CENTRED);
    // The tissue suddenly rises by 2 cm (a patient moving): 25 N on the probe.
    sim.tissue.surface_z_m += 0.02;
    let height = sim.tip().translation.z;
    sim.run_until(ScanPhase::Retract, 100, CENTRED);
    assert_eq!(sim.controller.counters().force_ceiling_retracts, 1);
    sim.run_until(ScanPhase::Done, 1_000, CENTRED);
    assert!(sim.tip().translation.z > height + 0.009);
}

#[test]
fn stop_retracts_from_any_phase() {
    let mut sim = Loop::new(test_params(), 1000.0);
    sim.controller.start();
    sim.run_until(ScanPhase::Contact, 500, CENTRED);
    sim.controller.stop();
    assert_eq!(sim.controller.phase(), ScanPhase::Retract);
    sim.run_until(ScanPhase::Done, 1_000, CENTRED);
    // start only leaves Idle.
    sim.controller.start();
    assert_eq!(sim.controller.phase(), ScanPhase::Done);
}

#[test]
fn session_change_reseeds_without_a_jump() {
    let mut sim = Loop::new(test_params(), 1000.0);
    sim.session = SessionState::MonitoringReady;
    // Not commanding: the command follows the measurement.
    assert_eq!(sim.cycle(None), sim.q);
    sim.controller.start();
    // The robot was moved by hand while not commanding (3 cm along y), then commanding starts.
    let moved = sim.kinematics.tip_pose(&sim.q) * Translation3::new(0.0, 0.03, 0.0);
    sim.q = sim
        .kinematics
        .solve_ik(&sim.q, &moved, &IkParams::default())
        .unwrap();
    sim.session = SessionState::CommandingActive;
    let before = sim.q;
    let reseeds = sim.controller.counters().reseeds;
    let command = sim.cycle(CENTRED);
    assert_eq!(sim.controller.counters().reseeds, reseeds + 1);
    // `f64::max` drops NaN: a non-finite command must fail here, not vanish in the fold.
    assert!(command.iter().all(|c| c.is_finite()), "{command:?}");
    let largest = command
        .iter()
        .zip(before)
        .map(|(c, b)| (c - b).abs())
        .fold(0.0, f64::max);
    // One cycle of approach at 10 mm/s: 40 um, not the 3 cm jump back.
    assert!(largest < 1e-4, "{largest}");
}

#[test]
fn non_finite_measurements_are_refused() {
    let mut controller = Controller::new(ControlParams::default());
    let measurement = RobotMeasurement {
        joint_position_rad: [f64::NAN; 7],
        external_torque_nm: [0.0; 7],
        session_state: SessionState::CommandingActive,
    };
    assert_eq!(
        controller.step(&measurement, None, 0),
        Err(ControlError::NonFiniteMeasurement)
    );
    assert_eq!(controller.counters().invalid_measurements, 1);
}

#[test]
fn a_huge_target_step_is_clamped_to_the_velocity_limit() {
    let previous = [0.1, 0.2, 0.3, -0.4, 0.5, 0.6, 0.7];
    let mut desired = [1.0, -1.0, 2.0, 1.0, -2.0, 1.5, -2.0];
    let mut counters = GuardCounters::default();
    guard_joint_step(&previous, &mut desired, 0.001, 0.9, &mut counters);
    let steps: Vec<f64> = desired.iter().zip(previous).map(|(d, p)| d - p).collect();
    for (i, step) in steps.iter().enumerate() {
        assert!(step.abs() <= 0.9 * JOINT_VELOCITY_LIMITS_RAD_S[i] * 0.001 + 1e-15);
    }
    // Scaled as a whole: the direction of the step is kept.
    let ratio = steps[0] / (1.0 - 0.1);
    assert!((steps[3] / (1.0 + 0.4) - ratio).abs() < 1e-12);
    assert_eq!(counters.velocity_clamps, 1);
    assert_eq!(counters.position_limit_clamps, 0);
}

#[test]
fn joints_stay_a_velocity_step_inside_their_limits() {
    let limit = JOINT_POSITION_LIMITS_RAD[1];
    let margin = JOINT_VELOCITY_LIMITS_RAD_S[1] * 0.001;
    let previous = [0.0, limit - margin - 0.0005, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut desired = previous;
    desired[1] += 0.001;
    let mut counters = GuardCounters::default();
    guard_joint_step(&previous, &mut desired, 0.001, 1.0, &mut counters);
    assert!((desired[1] - (limit - margin)).abs() < 1e-12);
    assert_eq!(counters.position_limit_clamps, 1);
}

#[test]
fn workspace_box_holds_the_target() {
    let mut params = test_params();
    // A floor 2 mm below the start: the approach cannot reach the tissue 1 cm below.
    params.workspace_min_m[2] = 0.258;
    let mut sim = Loop::new(params, 1000.0);
    sim.controller.start();
    for _ in 0..500 {
        sim.cycle(CENTRED);
    }
    assert!(sim.tip().translation.z > 0.258 - 1e-4);
    assert!(sim.controller.counters().workspace_clamps > 0);
    assert_eq!(sim.controller.phase(), ScanPhase::Approach);
}

#[test]
fn control_params_parse_and_validate() {
    use russ_core::validate::{Problems, Validate};
    let params: ControlParams = toml::from_str(
        "k_x_per_s = 2.0\nforce_setpoint_n = 4.0\n[tool]\ntranslation_m = [0.0, 0.0, 0.2]",
    )
    .unwrap();
    assert_eq!(params.k_x_per_s, 2.0);
    let mut problems = Problems::default();
    params.validate("robot.control", &mut problems);
    assert!(problems.is_empty(), "{problems:?}");
    let bad = ControlParams {
        force_ceiling_n: 3.0,
        workspace_max_m: [0.8, -0.9, 1.2],
        cycle_s: f64::NAN,
        ..ControlParams::default()
    };
    bad.validate("robot.control", &mut problems);
    let keys: Vec<&str> = problems.0.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "robot.control.cycle_s",
            "robot.control.force_ceiling_n",
            "robot.control.workspace_max_m[1]"
        ]
    );
    assert!(toml::from_str::<ControlParams>("k_y = 1.0").is_err());
}
