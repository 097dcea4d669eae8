//! The whole simulated system (`config/sim.toml` under `russ up`, its own domain, ports and run
//! folder, scanning from the start), and each service in turn killed with SIGKILL, then each
//! stopped with SIGSTOP: the supervisor brings the service back (a SIGSTOPped one when its
//! heartbeats stop), every other service keeps its pid, and across the whole run no two
//! consecutive commands to the robot differ by more than the guard allows. Recovery times and
//! the largest joint step are printed (`--nocapture`) for the README's fault table; no time is
//! asserted beyond "it came back".

use russ_core::messages::RobotState;
use russ_ipc::graph::SERVICES;

/// The services hit: all but the operator display, which this system runs without (no X
/// server here); `tests/tests/display.rs` kills that one.
fn victims() -> impl Iterator<Item = &'static str> {
    SERVICES.into_iter().filter(|&s| s != "display")
}
use russ_ipc::{Domain, Ipc, ValueSubscriber, channels};
use russ_robot::control::ScanPhase;
use russ_robot::kinematics::JOINT_VELOCITY_LIMITS_RAD_S;
use russ_tests::{Peer, bin, pid_alive, sim_config, supervisor_status as status, unique_domain};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// `config/sim.toml` with this run's domain, run folder and ports, and the scan autostarted.
fn config(dir: &Path, domain: &str) -> PathBuf {
    sim_config(dir, domain, &[("autostart_scan", "true")])
}

/// Running, with a pid and a recent heartbeat.
fn running_pid(service: &Value) -> Option<u32> {
    let fresh = service["heartbeat_age_ms"]
        .as_u64()
        .is_some_and(|a| a < 1000);
    (service["state"] == "running" && fresh)
        .then(|| service["pid"].as_u64().map(|p| p as u32))
        .flatten()
}

/// Follows the robot states: the phase, the largest step of the commanded joints between two
/// consecutive FRI cycles, as a fraction of each joint's velocity limit per cycle, and what
/// moved while vision was stale in the scan phase.
struct Commands {
    states: ValueSubscriber<channels::RobotStates>,
    last: Option<RobotState>,
    largest_step: f64,
    phase: Option<ScanPhase>,
    /// The first state of the current stretch of stale vision while scanning, commanding.
    stale_from: Option<RobotState>,
    stale: Stale,
    /// Vision older than this the controller does not move on (`robot.control.vision_max_age_ms`).
    vision_max_age_ns: u64,
}

/// What the probe did while vision was stale in the scan phase (the controller must hold x, y
/// and the rotation, and keep the force).
#[derive(Debug, Default)]
struct Stale {
    states: u64,
    /// Largest advance along the scan and largest x or y movement within one stretch, m.
    advanced_m: f64,
    moved_m: f64,
    /// Largest turn within one stretch, rad.
    turned_rad: f64,
    /// Largest distance of the force from its set point, as a fraction of the set point.
    force_off: f64,
}

impl Commands {
    fn follow_stale(&mut self, state: &RobotState) {
        let stale = state.vision_age_ns > self.vision_max_age_ns
            && state.session_state == 4
            && ScanPhase::from_code(state.scan_state) == Some(ScanPhase::Scan);
        if !stale {
            self.stale_from = None;
            return;
        }
        let from = *self.stale_from.get_or_insert(*state);
        let s = &mut self.stale;
        s.states += 1;
        s.advanced_m = s.advanced_m.max((state.scanned_m - from.scanned_m).abs());
        for axis in 0..2 {
            let moved = state.probe_pose.position_m[axis] - from.probe_pose.position_m[axis];
            s.moved_m = s.moved_m.max(moved.abs());
        }
        let (a, b) = (
            state.probe_pose.orientation_xyzw,
            from.probe_pose.orientation_xyzw,
        );
        let dot: f64 = (0..4).map(|i| a[i] * b[i]).sum();
        s.turned_rad = s.turned_rad.max(2.0 * dot.abs().min(1.0).acos());
        let setpoint = state.force_setpoint_n.max(1e-9);
        s.force_off = s
            .force_off
            .max((state.force_z_n - setpoint).abs() / setpoint);
    }

    fn poll(&mut self) {
        while let Some(state) = self.states.receive().expect("robot states") {
            let consecutive = self.last.as_ref().is_some_and(|last| {
                state.fri_sequence == last.fri_sequence.wrapping_add(1)
                    && state.session_state == last.session_state
            });
            // States this test did not read (its queue overflows while it waits on the
            // supervisor) may have had fresh vision: a stretch of stale vision is only followed
            // across states it saw one after another.
            if !consecutive {
                self.stale_from = None;
            }
            if let Some(last) = self.last.as_ref().filter(|_| consecutive) {
                for ((now, before), limit) in state
                    .commanded_q_rad
                    .iter()
                    .zip(&last.commanded_q_rad)
                    .zip(JOINT_VELOCITY_LIMITS_RAD_S)
                {
                    let step = (now - before).abs() / (limit * 1e-3);
                    self.largest_step = self.largest_step.max(step);
                }
            }
            self.phase = ScanPhase::from_code(state.scan_state);
            self.follow_stale(&state);
            self.last = Some(state);
        }
    }
}

#[test]
fn every_service_killed_or_stopped_in_turn_is_brought_back_without_touching_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain("faults");
    let config = config(dir.path(), &domain);
    let status_path = dir.path().join(&domain).join("status.json");
    let mut cmd = Command::new(bin("russ"));
    cmd.args(["up", "--config"])
        .arg(&config)
        .env_remove("RUSS_DOMAIN");
    let mut up = Peer::spawn(cmd);
    // `during` runs between two looks at the status (the robot states are read while waiting).
    let wait_all = |timeout: Duration, during: &mut dyn FnMut()| -> BTreeMap<String, u32> {
        let deadline = Instant::now() + timeout;
        loop {
            let st = status(&status_path);
            let pids: BTreeMap<String, u32> = victims()
                .filter_map(|s| Some((s.to_string(), running_pid(st.get(s)?)?)))
                .collect();
            if pids.len() == victims().count() {
                return pids;
            }
            assert!(
                Instant::now() < deadline,
                "not every service running after {timeout:?}: {st:?}"
            );
            during();
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    let mut pids = wait_all(Duration::from_secs(60), &mut || {});
    let ipc = Ipc::open("fault-matrix-test", &Domain::new(&domain).unwrap()).unwrap();
    let mut commands = Commands {
        states: ipc.value_subscriber::<channels::RobotStates>().unwrap(),
        last: None,
        largest_step: 0.0,
        phase: None,
        stale_from: None,
        stale: Stale::default(),
        vision_max_age_ns: (russ_system::SystemConfig::load(&config)
            .unwrap()
            .robot
            .control
            .vision_max_age_ms
            * 1e6) as u64,
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while !matches!(commands.phase, Some(ScanPhase::Contact | ScanPhase::Scan)) {
        assert!(Instant::now() < deadline, "the scan never reached contact");
        commands.poll();
        std::thread::sleep(Duration::from_millis(5));
    }

    let mut recoveries = Vec::new();
    for signal in [libc::SIGKILL, libc::SIGSTOP] {
        for victim in victims() {
            let old = pids[victim];
            // SAFETY: signalling a child of the supervisor by pid.
            unsafe { libc::kill(old as i32, signal) };
            let hit = Instant::now();
            let deadline = hit + Duration::from_secs(30);
            let back = loop {
                commands.poll();
                let st = status(&status_path);
                if let Some(pid) = st.get(victim).and_then(running_pid)
                    && pid != old
                {
                    break pid;
                }
                assert!(
                    Instant::now() < deadline,
                    "{victim} not back 30 s after signal {signal}: {:?}",
                    st.get(victim)
                );
                std::thread::sleep(Duration::from_millis(10));
            };
            let recovery = hit.elapsed();
            assert!(!pid_alive(old) || signal == libc::SIGSTOP, "{victim} {old}");
            // Everyone else is untouched.
            let now = wait_all(Duration::from_secs(30), &mut || commands.poll());
            for (name, pid) in &now {
                if name != victim && pid != &pids[name] {
                    panic!(
                        "{name} was restarted when {victim} was hit ({} -> {pid}); the \
                         supervisor said:\n{}",
                        pids[name],
                        up.lines_so_far().join("\n")
                    );
                }
            }
            pids = now;
            assert_eq!(pids[victim], back);
            recoveries.push((
                if signal == libc::SIGKILL {
                    "SIGKILL"
                } else {
                    "SIGSTOP"
                },
                victim,
                recovery,
            ));
            // Let the link and the pipeline settle before the next fault.
            let settle = Instant::now() + Duration::from_millis(1500);
            while Instant::now() < settle {
                commands.poll();
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
    for (signal, victim, recovery) in &recoveries {
        eprintln!("{signal} {victim}: back after {recovery:?}");
    }
    eprintln!(
        "largest commanded joint step between consecutive cycles: {:.3} of the velocity limit",
        commands.largest_step
    );
    let stale = &commands.stale;
    eprintln!("while vision was stale in the scan: {stale:?}");
    // Killing the grabber or the segmenter stops the masks for longer than that.
    assert!(
        stale.states > 100,
        "vision was never stale while scanning: {stale:?}"
    );
    assert!(
        stale.advanced_m < 1e-6,
        "the scan advanced on stale vision: {stale:?}"
    );
    assert!(
        stale.moved_m < 5e-4,
        "the probe moved in x or y on stale vision: {stale:?}"
    );
    assert!(
        stale.turned_rad < 1f64.to_radians(),
        "the probe turned on stale vision: {stale:?}"
    );
    assert!(
        stale.force_off < 0.5,
        "the force was not kept on stale vision: {stale:?}"
    );
    // The controller's guard allows 0.9 of each joint's velocity limit per cycle.
    assert!(
        commands.largest_step <= 0.9 + 1e-6,
        "a command step of {} of the limit",
        commands.largest_step
    );
    assert!(commands.largest_step > 0.0, "the robot never moved");
    // This test's ports go first: stopping, the supervisor removes the domain's files.
    drop((commands, ipc));
    up.signal(libc::SIGTERM);
    up.wait_exit(Duration::from_secs(20))
        .expect("russ up stops");
    let left = Domain::new(&domain).unwrap().leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
}
