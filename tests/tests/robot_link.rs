//! The FRI link between real `russ-controller` and `russ-robot-sim` processes on loopback UDP:
//! session start-up, force regulation on the phantom, recovery from a stalled client, a
//! restarted robot and a restarted controller.
//! Each test has its own ports and iceoryx2 domain.

use russ_core::Trace;
use russ_core::messages::LinkHealth;
use russ_core::messages::{
    GazePresence, ProbeTruth, RobotState, ScanRequest, TargetVessel, VesselMaskHeader,
};
use russ_ipc::{Domain, Ipc, ValueSubscriber, channels};
use russ_robot::control::ScanPhase;
use russ_robot::fri::{FRI_MAX_MESSAGE_BYTES, FriBuffer, MonitoringMessage, SessionState};
use russ_robot::link::LinkCondition;
use russ_tests::{
    Peer, bin, free_udp_port, fri_link_config, fri_vector, unique_domain, wait_link_health,
};
use std::net::{SocketAddr, UdpSocket};
use std::process::Command;
use std::time::{Duration, Instant};

/// One controller + robot-sim pair with its own config file, ports and domain.
struct Rig {
    config: tempfile::NamedTempFile,
    domain: String,
    robot_sim: Peer,
    controller: Peer,
    /// The controller's FRI address.
    client: SocketAddr,
}

impl Rig {
    fn start(tag: &str, autostart: bool) -> Rig {
        let (client, robot) = (free_udp_port(), free_udp_port());
        let config = fri_link_config(client, robot, &format!("autostart_scan = {autostart}"), "");
        let domain = unique_domain(tag);
        let robot_sim = spawn(&config, &domain, "russ-robot-sim");
        let controller = spawn(&config, &domain, "russ-controller");
        Rig {
            config,
            domain,
            robot_sim,
            controller,
            client: ([127, 0, 0, 1], client).into(),
        }
    }

    fn ipc(&self) -> Ipc {
        Ipc::open(
            "robot-link-test",
            &Domain::new(&self.domain).expect("domain"),
        )
        .expect("node")
    }
}

fn spawn(config: &tempfile::NamedTempFile, domain: &str, name: &str) -> Peer {
    let mut cmd = Command::new(bin(name));
    cmd.env("RUSS_CONFIG", config.path())
        .env("RUSS_DOMAIN", domain);
    Peer::spawn(cmd)
}

/// Reads states until `pred` holds for one, or panics after `timeout` with the last one seen.
fn wait_for_state(
    states: &ValueSubscriber<channels::RobotStates>,
    timeout: Duration,
    what: &str,
    pred: impl Fn(&RobotState) -> bool,
) -> RobotState {
    let deadline = Instant::now() + timeout;
    let mut last = None;
    while Instant::now() < deadline {
        while let Some(state) = states.receive().expect("receive state") {
            if pred(&state) {
                return state;
            }
            last = Some(state);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no robot state with {what} within {timeout:?}; last: {last:?}");
}

/// Stops robot-sim and reads, from its closing summary, the largest command step it received
/// as a fraction of the joint velocity limit per cycle; a safety stop fails the test.
fn largest_command_step(robot_sim: &Peer) -> f64 {
    robot_sim.signal(libc::SIGTERM);
    let summary = robot_sim.expect_line(Duration::from_secs(5), "summary", |l| {
        l.contains("max command step") || l.contains("SAFETY STOP")
    });
    assert!(!summary.contains("SAFETY STOP"), "{summary}");
    summary
        .split(" = ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no step ratio in {summary:?}"))
}

fn phase(state: &RobotState) -> Option<ScanPhase> {
    ScanPhase::from_code(state.scan_state)
}

const ACTIVE: u8 = 4;

#[test]
fn controller_and_robot_sim_reach_commanding_active() {
    let rig = Rig::start("fri", false);
    rig.robot_sim
        .expect_line(Duration::from_secs(10), "active session", |l| {
            l.contains("CommandingWait -> CommandingActive")
        });
    let ipc = rig.ipc();
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    let state = wait_for_state(&states, Duration::from_secs(5), "COMMANDING_ACTIVE", |s| {
        s.session_state == SessionState::CommandingActive.to_wire() as u8
    });
    assert_eq!(phase(&state), Some(ScanPhase::Idle), "no autostart");
    assert_eq!(state.safety_state, 0);
    // Idle and out of contact: the command holds the measured joints.
    for (c, m) in state.commanded_q_rad.iter().zip(&state.measured_q_rad) {
        assert!((c - m).abs() < 1e-6, "{c} vs {m}");
    }
}

#[test]
fn autostart_regulates_the_contact_force_to_the_set_point() {
    let rig = Rig::start("force", true);
    let ipc = rig.ipc();
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    let truths = ipc
        .value_subscriber::<channels::ProbeTruths>()
        .expect("truths");
    // Approach (about 10 mm at 5 mm/s), contact, force ramp to the set point, then the scan
    // (held in place: no vision in this test).
    let first = wait_for_state(&states, Duration::from_secs(15), "phase scan", |s| {
        phase(s) == Some(ScanPhase::Scan)
    });
    let setpoint_n = first.force_setpoint_n;
    assert!(setpoint_n > 1.0, "set point {setpoint_n} N");
    let (mut estimated, mut truth) = (Vec::new(), Vec::<ProbeTruth>::new());
    let end = Instant::now() + Duration::from_secs(1);
    while Instant::now() < end {
        while let Some(s) = states.receive().expect("state") {
            assert_eq!(s.session_state, ACTIVE, "session dropped during contact");
            estimated.push(s.force_z_n);
        }
        while let Some(t) = truths.receive().expect("truth") {
            truth.push(t);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(estimated.len() > 100, "{} states in 1 s", estimated.len());
    assert!(!truth.is_empty());
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let estimated_mean = mean(&estimated);
    let truth_mean = mean(&truth.iter().map(|t| t.contact_force_n).collect::<Vec<_>>());
    eprintln!(
        "mean force over 1 s of contact: estimated {estimated_mean:.3} N, true {truth_mean:.3} N, set point {setpoint_n} N"
    );
    for (what, value) in [("estimated", estimated_mean), ("true", truth_mean)] {
        assert!(
            (value - setpoint_n).abs() <= 0.15 * setpoint_n,
            "{what} mean force {value:.2} N vs set point {setpoint_n} N"
        );
    }
}

#[test]
fn a_robot_sending_every_2_ms_to_a_1_ms_controller_is_kept_still_and_the_mismatch_counted() {
    // One config for both ends: robot-sim sends every 2 ms, the controller's law keeps its
    // default 1 ms cycle.
    let (client, robot) = (free_udp_port(), free_udp_port());
    let config = fri_link_config(client, robot, "autostart_scan = true", "send_period_ms = 2");
    let domain = unique_domain("period");
    let robot_sim = spawn(&config, &domain, "russ-robot-sim");
    let controller = spawn(&config, &domain, "russ-controller");
    let ipc = Ipc::open("robot-link-test", &Domain::new(&domain).expect("domain")).expect("node");
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    let first = wait_for_state(&states, Duration::from_secs(15), "COMMANDING_ACTIVE", |s| {
        s.session_state == ACTIVE
    });
    // Commanding for 2 s, in which the approach alone would move the probe about 10 mm.
    let mut seen = 0;
    let end = Instant::now() + Duration::from_secs(2);
    while Instant::now() < end {
        while let Some(s) = states.receive().expect("state") {
            assert_eq!(s.session_state, ACTIVE, "the session left commanding");
            // Each joint on its own: a NaN fails the comparison instead of vanishing in a max.
            for (j, (q, q0)) in s
                .measured_q_rad
                .iter()
                .zip(&first.measured_q_rad)
                .enumerate()
            {
                assert!(
                    (q - q0).abs() < 1e-9,
                    "joint {j} at {q} rad, was {q0}, while commanding"
                );
            }
            assert_eq!(phase(&s), phase(&first), "the scan advanced");
            seen += 1;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(seen > 500, "{seen} states in 2 s at 2 ms");
    wait_link_health(&domain, LinkHealth::CLIENT, Duration::from_secs(3), |c| {
        c.get(LinkCondition::SendPeriodMismatch) > 500
    });
    controller.expect_line(Duration::from_secs(1), "the mismatch named", |l| {
        l.contains(
            "first send period mismatch (the robot sends every 2 ms, robot.control.cycle_s is 1 ms",
        )
    });
    assert!(largest_command_step(&robot_sim) < 1e-6);
}

#[test]
fn a_stalled_controller_loses_the_session_and_recovers_without_a_command_jump() {
    let mut rig = Rig::start("stall", true);
    let ipc = rig.ipc();
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    // In contact, so the recovery happens while the probe presses on the phantom.
    wait_for_state(&states, Duration::from_secs(15), "phase contact", |s| {
        s.session_state == ACTIVE && matches!(phase(s), Some(ScanPhase::Contact | ScanPhase::Scan))
    });
    rig.controller.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    rig.controller.signal(libc::SIGCONT);
    rig.robot_sim
        .expect_line(Duration::from_secs(5), "session drop", |l| {
            l.contains("CommandingActive -> MonitoringReady")
        });
    rig.robot_sim
        .expect_line(Duration::from_secs(5), "session back", |l| {
            l.contains("CommandingWait -> CommandingActive")
        });
    // The controller re-seeded: it is commanding again and still in contact.
    std::thread::sleep(Duration::from_millis(300));
    let state = wait_for_state(&states, Duration::from_secs(3), "active again", |s| {
        s.session_state == ACTIVE
    });
    assert!(state.lost_packets > 50, "lost {}", state.lost_packets);

    let ratio = largest_command_step(&rig.robot_sim);
    // The controller's guard allows 0.9 of the velocity limit per cycle.
    assert!(
        ratio <= 0.9 + 1e-6,
        "largest command step {ratio} of the limit"
    );
    assert!(ratio > 0.0);
    assert!(rig.robot_sim.wait_exit(Duration::from_secs(5)).is_some());
}

#[test]
fn a_restarted_robot_is_followed_at_once_not_after_its_old_uptime() {
    let mut rig = Rig::start("restart", false);
    let ipc = rig.ipc();
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    wait_for_state(&states, Duration::from_secs(15), "COMMANDING_ACTIVE", |s| {
        s.session_state == ACTIVE
    });
    // Let the first robot's counter run well ahead of where a new one starts.
    std::thread::sleep(Duration::from_secs(8));
    let before = wait_for_state(&states, Duration::from_secs(2), "active", |s| {
        s.session_state == ACTIVE
    });
    assert!(
        before.fri_sequence > 5000,
        "counter {}",
        before.fri_sequence
    );
    rig.robot_sim.signal(libc::SIGKILL);
    assert!(rig.robot_sim.wait_exit(Duration::from_secs(5)).is_some());
    let restarted = Instant::now();
    rig.robot_sim = spawn(&rig.config, &rig.domain, "russ-robot-sim");
    // The new robot counts from 0: the controller must take it as a new session, through
    // MONITORING_WAIT to COMMANDING_ACTIVE, not as "reordered" until it passes the old count.
    let state = wait_for_state(
        &states,
        Duration::from_secs(6),
        "the new session active",
        |s| s.session_state == ACTIVE && s.fri_sequence < before.fri_sequence,
    );
    let recovery = restarted.elapsed();
    eprintln!(
        "robot restarted at counter {} -> followed again at counter {} after {recovery:?}",
        before.fri_sequence, state.fri_sequence
    );
    let counts = wait_link_health(
        &rig.domain,
        LinkHealth::CLIENT,
        Duration::from_secs(3),
        |c| c.get(LinkCondition::RobotSessionRestart) >= 1,
    );
    assert_eq!(
        counts.get(LinkCondition::RobotSessionRestart),
        1,
        "{}",
        counts.summary()
    );
    // Fewer than a handful of the new robot's messages were taken for reordered ones.
    assert!(
        counts.get(LinkCondition::Reordered) < 5,
        "{}",
        counts.summary()
    );
}

/// Valid monitoring messages with fake joints and a counter far ahead of the robot's reach the
/// controller from another local socket at 1 kHz for a second: neither the joints nor the counter
/// is ever taken, every one is counted as a foreign sender, and the session stays in
/// COMMANDING_ACTIVE. A controller that lets the stranger in loses the session in every attack;
/// this shared host can also stall both processes for tens of ms now and then, which the robot
/// grades as missing replies whatever the stranger does. So the attack runs up to three times,
/// the joints and the counter are checked in each, and one attack the session stays active
/// through is required.
#[test]
fn a_stranger_ahead_of_the_robot_cannot_take_over_the_link() {
    let rig = Rig::start("spoof", false);
    let ipc = rig.ipc();
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    let fake = MonitoringMessage::decode(&fri_vector("commanding_active.bin")).unwrap();
    let fake_joints = *fake.measured_joint_position_rad().unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut buffer: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
    let mut sent = 0u64;
    // (states active, states seen) of each attack.
    let mut attacks = Vec::new();
    for _ in 0..3 {
        let genuine = wait_for_state(&states, Duration::from_secs(15), "COMMANDING_ACTIVE", |s| {
            s.session_state == ACTIVE
        });
        let attack_end = Instant::now() + Duration::from_secs(1);
        let mut seen = Vec::new();
        while Instant::now() < attack_end {
            let mut message = fake;
            message.header.sequence_counter =
                genuine.fri_sequence.wrapping_add(1_000_000 + sent as u32);
            let len = message.encode(&mut buffer).unwrap();
            stranger.send_to(&buffer[..len], rig.client).unwrap();
            sent += 1;
            while let Some(state) = states.receive().expect("state") {
                seen.push(state);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_millis(100));
        while let Some(state) = states.receive().expect("state") {
            seen.push(state);
        }
        assert!(seen.len() > 100, "{} states during the attack", seen.len());
        for state in &seen {
            assert_ne!(
                state.measured_q_rad, fake_joints,
                "the stranger's joints were taken"
            );
            assert!(
                state.fri_sequence < genuine.fri_sequence.wrapping_add(1_000_000),
                "the stranger's counter was taken"
            );
        }
        let active = seen.iter().filter(|s| s.session_state == ACTIVE).count();
        attacks.push((active, seen.len()));
        if active == seen.len() {
            break;
        }
    }
    eprintln!("attacks (states active, states seen): {attacks:?}");
    assert!(
        attacks.iter().any(|&(active, seen)| active == seen),
        "the session left COMMANDING_ACTIVE in every attack: {attacks:?}"
    );
    let counts = wait_link_health(
        &rig.domain,
        LinkHealth::CLIENT,
        Duration::from_secs(3),
        |c| c.get(LinkCondition::ForeignSender) >= sent,
    );
    eprintln!(
        "{sent} spoofed datagrams; controller link conditions: {}",
        counts.summary()
    );
}

/// Publishes a mask with a centred target, captured now, about every 30 ms until dropped: the
/// vision a scan needs to advance. Its gaze presence says silent while `set_silent(true)`.
struct CentredMasks {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    silent: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl CentredMasks {
    fn set_silent(&self, silent: bool) {
        self.silent
            .store(silent, std::sync::atomic::Ordering::Relaxed);
    }

    fn start(domain: &str) -> CentredMasks {
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&stop);
        let silent = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let silent_flag = std::sync::Arc::clone(&silent);
        let domain = domain.to_string();
        let thread = std::thread::spawn(move || {
            let ipc = Ipc::open("mask-feeder", &Domain::new(&domain).unwrap()).unwrap();
            let masks = ipc
                .publisher::<channels::Masks>(russ_ipc::Shape::image(128, 128))
                .unwrap();
            let mut seq = 0;
            let started = Instant::now();
            while !flag.load(Ordering::Relaxed) {
                let silent = silent_flag.load(Ordering::Relaxed);
                let gaze = GazePresence {
                    silent_for_ns: if silent {
                        started.elapsed().as_nanos() as u64
                    } else {
                        10_000_000
                    },
                    silent: u8::from(silent),
                };
                masks
                    .publish(|header, mask| {
                        mask.fill(0);
                        *header = VesselMaskHeader {
                            trace: Trace::new(seq, russ_core::monotonic_ns()),
                            width: 128,
                            height: 128,
                            target: TargetVessel {
                                found: 1,
                                ..TargetVessel::default()
                            },
                            gaze,
                            ..VesselMaskHeader::default()
                        };
                    })
                    .unwrap();
                seq += 1;
                std::thread::sleep(Duration::from_millis(30));
            }
        });
        CentredMasks {
            stop,
            silent,
            thread: Some(thread),
        }
    }
}

impl Drop for CentredMasks {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[test]
fn a_scan_interrupted_by_a_controller_restart_resumes_where_it_was_without_a_jump() {
    let run_dir = tempfile::tempdir().unwrap();
    let (client, robot) = (free_udp_port(), free_udp_port());
    let config = fri_link_config(
        client,
        robot,
        "autostart_scan = false",
        &format!(
            "[system]\nrun_dir = {:?}",
            run_dir.path().display().to_string()
        ),
    );
    let domain = unique_domain("resume");
    let robot_sim = spawn(&config, &domain, "russ-robot-sim");
    let mut controller = spawn(&config, &domain, "russ-controller");
    let _masks = CentredMasks::start(&domain);
    let ipc = Ipc::open("robot-link-test", &Domain::new(&domain).unwrap()).unwrap();
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .expect("states");
    let requests = ipc
        .value_publisher::<channels::ScanRequests>()
        .expect("requests");
    wait_for_state(&states, Duration::from_secs(15), "COMMANDING_ACTIVE", |s| {
        s.session_state == ACTIVE
    });
    let send = |kind| {
        requests
            .send(ScanRequest {
                t_ns: russ_core::monotonic_ns(),
                kind,
            })
            .unwrap()
    };
    send(ScanRequest::START);
    let before = wait_for_state(&states, Duration::from_secs(20), "10 mm scanned", |s| {
        phase(s) == Some(ScanPhase::Scan) && s.scanned_m > 0.010
    });
    controller.signal(libc::SIGKILL);
    assert!(controller.wait_exit(Duration::from_secs(5)).is_some());
    let controller = spawn(&config, &domain, "russ-controller");
    controller.expect_line(Duration::from_secs(10), "the interrupted scan found", |l| {
        l.contains("found a scan interrupted in phase scan")
    });
    wait_for_state(
        &states,
        Duration::from_secs(10),
        "the new controller active",
        |s| s.session_state == ACTIVE && phase(s) == Some(ScanPhase::Idle),
    );
    send(ScanRequest::RESUME);
    let resumed = wait_for_state(&states, Duration::from_secs(20), "scanning again", |s| {
        phase(s) == Some(ScanPhase::Scan)
    });
    eprintln!(
        "interrupted at {:.1} mm, resumed at {:.1} mm",
        before.scanned_m * 1e3,
        resumed.scanned_m * 1e3
    );
    // The record is written every 100 ms while scanning (0.5 mm at 5 mm/s): the scan goes on
    // from within that of where it was, not from 0.
    assert!(
        resumed.scanned_m >= before.scanned_m - 0.0015,
        "resumed at {} m, interrupted at {} m",
        resumed.scanned_m,
        before.scanned_m
    );
    let later = wait_for_state(&states, Duration::from_secs(5), "advancing", |s| {
        phase(s) == Some(ScanPhase::Scan) && s.scanned_m > resumed.scanned_m + 0.002
    });
    assert!(later.scanned_m > before.scanned_m);

    let ratio = largest_command_step(&robot_sim);
    assert!(
        ratio <= 0.9 + 1e-6,
        "largest command step {ratio} of the limit across the restart"
    );
    controller.signal(libc::SIGTERM);
    Domain::new(&domain).unwrap().remove_leftover_files();
}

/// Every state published within `duration`.
fn states_for(
    states: &ValueSubscriber<channels::RobotStates>,
    duration: Duration,
) -> Vec<RobotState> {
    let end = Instant::now() + duration;
    let mut seen = Vec::new();
    while Instant::now() < end {
        while let Some(state) = states.receive().expect("receive state") {
            seen.push(state);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

/// robot-sim, a controller with `controller` lines in its config, centred masks and a node
/// on the rig's domain (the config file must live as long as the processes).
fn scanning_rig(
    tag: &str,
    controller: &str,
) -> (Peer, Peer, CentredMasks, Ipc, tempfile::NamedTempFile) {
    let (client, robot) = (free_udp_port(), free_udp_port());
    let config = fri_link_config(client, robot, controller, "");
    let domain = unique_domain(tag);
    let robot_sim = spawn(&config, &domain, "russ-robot-sim");
    let controller = spawn(&config, &domain, "russ-controller");
    let masks = CentredMasks::start(&domain);
    let ipc = Ipc::open("robot-link-test", &Domain::new(&domain).unwrap()).unwrap();
    (robot_sim, controller, masks, ipc, config)
}

#[test]
fn gaze_silence_pauses_the_scan_holding_x_y_and_rotation_with_the_force_kept() {
    let (robot_sim, _controller, masks, ipc, _config) =
        scanning_rig("silence", "autostart_scan = true");
    let states = ipc.value_subscriber::<channels::RobotStates>().unwrap();
    wait_for_state(&states, Duration::from_secs(30), "3 mm scanned", |s| {
        phase(s) == Some(ScanPhase::Scan) && s.scanned_m > 0.003
    });
    masks.set_silent(true);
    let first = wait_for_state(&states, Duration::from_secs(5), "gaze silent", |s| {
        s.gaze_silent == 1
    });
    // What was moving when the silence reached the controller has stopped within a cycle or
    // two; from then on nothing but the force moves.
    std::thread::sleep(Duration::from_millis(100));
    let held = states_for(&states, Duration::from_millis(1500));
    assert!(held.len() > 100, "{} states in 1.5 s", held.len());
    let start = held[0];
    for s in &held {
        assert_eq!(s.gaze_silent, 1);
        assert_eq!(phase(s), Some(ScanPhase::Scan));
        assert!(
            (s.scanned_m - start.scanned_m).abs() < 1e-5,
            "scanned {} -> {} m while paused",
            start.scanned_m,
            s.scanned_m
        );
        for axis in 0..2 {
            let moved = s.probe_pose.position_m[axis] - start.probe_pose.position_m[axis];
            assert!(
                moved.abs() < 2e-4,
                "probe moved {moved} m along axis {axis} while paused"
            );
        }
        let q = (
            s.probe_pose.orientation_xyzw,
            start.probe_pose.orientation_xyzw,
        );
        let dot: f64 = (0..4).map(|i| q.0[i] * q.1[i]).sum();
        assert!(
            dot.abs() > (0.5f64.to_radians() / 2.0).cos(),
            "probe turned while paused"
        );
    }
    let mean_force = held.iter().map(|s| s.force_z_n).sum::<f64>() / held.len() as f64;
    assert!(
        (mean_force - start.force_setpoint_n).abs() <= 0.15 * start.force_setpoint_n,
        "force {mean_force:.2} N while paused, set point {} N",
        start.force_setpoint_n
    );
    eprintln!(
        "paused at {:.2} mm ({:.2} mm when the silence arrived), force {mean_force:.2} N",
        start.scanned_m * 1e3,
        first.scanned_m * 1e3
    );
    masks.set_silent(false);
    wait_for_state(&states, Duration::from_secs(10), "scanning again", |s| {
        s.gaze_silent == 0 && s.scanned_m > start.scanned_m + 0.002
    });
    let ratio = largest_command_step(&robot_sim);
    assert!(
        ratio <= 0.9 + 1e-6,
        "largest command step {ratio} of the limit"
    );
}

#[test]
fn with_keep_target_the_scan_goes_on_through_gaze_silence() {
    let (robot_sim, _controller, masks, ipc, _config) = scanning_rig(
        "keeptgt",
        "autostart_scan = true\non_gaze_silence = \"keep-target\"",
    );
    masks.set_silent(true);
    let states = ipc.value_subscriber::<channels::RobotStates>().unwrap();
    let scanning = wait_for_state(&states, Duration::from_secs(30), "scanning", |s| {
        phase(s) == Some(ScanPhase::Scan) && s.gaze_silent == 1
    });
    wait_for_state(
        &states,
        Duration::from_secs(10),
        "3 mm more in silence",
        |s| s.gaze_silent == 1 && s.scanned_m > scanning.scanned_m + 0.003,
    );
    let ratio = largest_command_step(&robot_sim);
    assert!(
        ratio <= 0.9 + 1e-6,
        "largest command step {ratio} of the limit"
    );
}
