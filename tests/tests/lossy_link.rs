//! The FRI link between real `russ-controller` and `russ-robot-sim` processes through the test
//! kit's lossy-link proxy (`russ_tests::lossy_link`), the scan autostarted so that the arm is
//! commanded throughout: each fault is applied for a while, then lifted.
//!
//! What FRI defines and the tests hold the two ends to:
//! - a damaged, foreign, duplicated or reordered datagram is refused by its receiver and
//!   counted under its condition, and never acted on;
//! - the robot grades the link from its client's replies (late or missing among the last 64;
//!   this rig's grading: GOOD below 16, FAIR below 32, POOR from 32) and leaves
//!   COMMANDING_ACTIVE when the quality falls below GOOD; faults that leave it at GOOD or better
//!   keep the session commanding (for at least 80 % of the phase: see
//!   `Rig::commanding_through`);
//! - after a fault that ended commanding, the session comes back to COMMANDING_ACTIVE by
//!   itself, and no command the robot receives, in any phase, steps a joint further than the
//!   controller's guard allows (0.9 of the velocity limit per cycle); robot-sim would stop the
//!   arm on one beyond its limits.

use russ_core::messages::{LinkHealth, RobotState};
use russ_ipc::{Domain, Ipc, ValueSubscriber, channels};
use russ_robot::link::{LinkCondition, LinkConditionCounts};
use russ_tests::lossy_link::{Direction, Faults, LossyLink, Tally};
use russ_tests::{Peer, bin, free_udp_port, fri_link_config, unique_domain};
use std::net::SocketAddr;
use std::process::Command;
use std::time::{Duration, Instant};

const ACTIVE: u8 = 4;
/// The rig's FRI send period (see `Rig::start`), and the controller's cycle with it.
const SEND_PERIOD_MS: u32 = 5;
const GOOD: u8 = 2;

/// robot-sim and the controller, each configured to talk to the proxy.
struct Rig {
    _configs: [tempfile::NamedTempFile; 2],
    robot_sim: Peer,
    controller: Peer,
    link: LossyLink,
    ipc: Ipc,
    watch: Watch,
    /// How each end's loop is scheduled, as it said at start (for failure messages).
    scheduling: String,
}

/// The newest robot state the controller published, and the newest link health of each side.
struct Watch {
    states: ValueSubscriber<channels::RobotStates>,
    health: ValueSubscriber<channels::LinkHealths>,
    state: Option<RobotState>,
    client: Option<LinkHealth>,
    robot: Option<LinkHealth>,
    /// Since the last [`Watch::reset_phase`]: the lowest session state and quality, and how
    /// many states were published, how many of them in COMMANDING_ACTIVE.
    lowest_session: u8,
    lowest_quality: u8,
    states_seen: u64,
    states_active: u64,
}

impl Watch {
    fn poll(&mut self) {
        while let Some(state) = self.states.receive().expect("robot states") {
            self.lowest_session = self.lowest_session.min(state.session_state);
            self.lowest_quality = self.lowest_quality.min(state.quality);
            self.states_seen += 1;
            self.states_active += u64::from(state.session_state == ACTIVE);
            self.state = Some(state);
        }
        while let Some(h) = self.health.receive().expect("link health") {
            match h.side {
                LinkHealth::CLIENT => self.client = Some(h),
                LinkHealth::ROBOT => self.robot = Some(h),
                _ => {}
            }
        }
    }

    fn reset_phase(&mut self) {
        self.lowest_session = u8::MAX;
        self.lowest_quality = u8::MAX;
        self.states_seen = 0;
        self.states_active = 0;
    }

    /// The share of the phase's states in COMMANDING_ACTIVE.
    fn active_share(&self) -> f64 {
        self.states_active as f64 / self.states_seen.max(1) as f64
    }

    fn counts(&self, direction: Direction) -> LinkConditionCounts {
        let h = match direction {
            Direction::ToClient => self.client,
            Direction::ToRobot => self.robot,
        };
        h.map(|h| LinkConditionCounts::from_slots(h.counts))
            .unwrap_or_default()
    }

    fn robot_drops(&self) -> u64 {
        self.robot.map_or(0, |h| h.session_drops)
    }

    /// Send periods robot-sim's own loop missed so far.
    fn robot_overruns(&self) -> u64 {
        self.robot.map_or(0, |h| h.schedule_overruns)
    }

    /// Replies the robot graded late or missing so far.
    fn bad_replies(&self) -> u64 {
        self.robot.map_or(0, |h| h.replies_late + h.replies_missing)
    }

    /// The robot's grading of the replies so far, for failure messages.
    fn replies(&self) -> String {
        self.robot.map_or("no robot link health yet".into(), |h| {
            format!(
                "robot graded replies: on time {}, late {}, missing {}; its own overruns {}",
                h.replies_on_time, h.replies_late, h.replies_missing, h.schedule_overruns
            )
        })
    }
}

/// One rig at a time: two on two cores would grade each other's load as link faults.
static ONE_RIG: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl Rig {
    fn start(tag: &str, seed: u64) -> Rig {
        let (client, robot) = (free_udp_port(), free_udp_port());
        let at = |port| SocketAddr::from(([127, 0, 0, 1], port));
        let link = LossyLink::start(at(robot), at(client), seed);
        // The controller on SCHED_FIFO where permitted, as in the running system, and the
        // session at SEND_PERIOD_MS: what is graded here is the link, not how a debug build
        // keeps a 1 ms schedule on a shared 2-core host (on the normal scheduler, where
        // SCHED_FIFO is not permitted, it stalls for 10 to 30 ms every second or so, and at
        // 1 ms each such stall is 10 to 30 missing replies, most of a FAIR window). FRI's
        // grading, refusals and recovery are per message and the same at any send period; the
        // 1 ms schedule under load is what `russ bench` measures.
        let scan = "autostart_scan = true\nrealtime = \"prefer\"";
        let session = format!(
            "send_period_ms = {SEND_PERIOD_MS}\n\n[robot.control]\ncycle_s = {}\n\n[robot.sim]\noverlay_start_delay_ms = 50",
            f64::from(SEND_PERIOD_MS) * 1e-3
        );
        let robot_config = fri_link_config(link.client_face.port(), robot, scan, &session);
        let client_config = fri_link_config(client, link.robot_face.port(), scan, &session);
        let domain = unique_domain(tag);
        let spawn = |config: &tempfile::NamedTempFile, name: &str| {
            let mut cmd = Command::new(bin(name));
            cmd.env("RUSS_CONFIG", config.path())
                .env("RUSS_DOMAIN", &domain);
            Peer::spawn(cmd)
        };
        let robot_sim = spawn(&robot_config, "russ-robot-sim");
        let controller = spawn(&client_config, "russ-controller");
        let ipc =
            Ipc::open("lossy-link-test", &Domain::new(&domain).expect("domain")).expect("node");
        let watch = Watch {
            states: ipc.value_subscriber().expect("robot states"),
            health: ipc.value_subscriber().expect("link health"),
            state: None,
            client: None,
            robot: None,
            lowest_session: u8::MAX,
            lowest_quality: u8::MAX,
            states_seen: 0,
            states_active: 0,
        };
        let mut rig = Rig {
            _configs: [robot_config, client_config],
            robot_sim,
            controller,
            link,
            ipc,
            watch,
            scheduling: String::new(),
        };
        rig.wait_until(Duration::from_secs(20), "COMMANDING_ACTIVE at start", |w| {
            w.state.is_some_and(|s| s.session_state == ACTIVE)
        });
        rig.scheduling = [&rig.robot_sim, &rig.controller]
            .iter()
            .flat_map(|peer| peer.lines_so_far())
            .filter(|l| l.contains("scheduler") || l.contains("SCHED_FIFO"))
            .collect::<Vec<_>>()
            .join("; ");
        rig
    }

    /// Polls for `duration`, failing at once if either process exits.
    fn run_for(&mut self, duration: Duration) {
        let end = Instant::now() + duration;
        while Instant::now() < end {
            self.poll();
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn poll(&mut self) {
        for (name, peer) in [
            ("robot-sim", &mut self.robot_sim),
            ("controller", &mut self.controller),
        ] {
            if let Ok(Some(status)) = peer.child.try_wait() {
                panic!(
                    "{name} exited ({status}) under a link fault:\n{}",
                    peer.lines_so_far().join("\n")
                );
            }
        }
        self.watch.poll();
    }

    fn wait_until(&mut self, timeout: Duration, what: &str, pred: impl Fn(&Watch) -> bool) {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll();
            if pred(&self.watch) {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "not {what} within {timeout:?}; last state {:?}",
                self.watch.state.map(|s| (s.session_state, s.quality))
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Applies `faults` in `direction` for `duration`, then makes the link clean again and lets
    /// one link-health report of each side through (they come once a second). Returns what the
    /// proxy did meanwhile.
    fn fault(&mut self, direction: Direction, faults: Faults, duration: Duration) -> Phase {
        let before = self.link.tally(direction);
        let bad_before = self.watch.bad_replies();
        let overruns_before = self.watch.robot_overruns();
        self.watch.reset_phase();
        self.link.set(direction, faults);
        self.run_for(duration);
        self.link.clear();
        let done = self.link.tally(direction);
        self.run_for(Duration::from_millis(1200));
        Phase {
            tally: done.since(&before),
            bad_replies: self.watch.bad_replies() - bad_before,
            robot_overruns: self.watch.robot_overruns() - overruns_before,
        }
    }

    /// Applies a fault the robot's grading keeps at GOOD or better and checks that commanding
    /// went on through it: COMMANDING_ACTIVE in at least 80 % of the phase, not "never left",
    /// for this host (a shared VM) stalls for tens of ms now and then, which a robot grades as
    /// missing replies whatever the link does (each drop costs about 0.1 s). A phase whose
    /// share is lower counts against the fault when the robot's bad replies are what the fault
    /// explains (one per datagram it touched, and 12 more). When they are more, they are the
    /// host's only if robot-sim (SCHED_FIFO above the controller where permitted) itself missed
    /// its schedule meanwhile; otherwise the client stopped answering, which fails. A host stall
    /// runs the phase again, three times at most; a host that stalls in all three leaves the
    /// share unjudged (said on stderr), for the share is then a measure of the host's
    /// scheduling, which no test here asserts, and the caller's count checks still apply.
    fn commanding_through(
        &mut self,
        what: &str,
        direction: Direction,
        faults: Faults,
        duration: Duration,
    ) -> Tally {
        let mut phases = Vec::new();
        let mut last = None;
        for _ in 0..3 {
            let phase = self.fault(direction, faults, duration);
            let share = self.watch.active_share();
            if share >= 0.8 {
                return phase.tally;
            }
            // Up to 12 bad replies beyond those the fault explains cannot by themselves make
            // a FAIR window (16): the fault had its part in the drop.
            let explained = phase.tally.affected() + 12;
            assert!(
                phase.bad_replies > explained,
                "{what}: COMMANDING_ACTIVE for only {:.0} % of the phase (lowest state {}) with \
                 {} bad replies, which the fault explains; {:?}; {}",
                share * 100.0,
                self.watch.lowest_session,
                phase.bad_replies,
                phase.tally,
                self.watch.replies()
            );
            assert!(
                phase.robot_overruns > 0,
                "{what}: COMMANDING_ACTIVE for only {:.0} % of the phase with {} bad replies \
                 against {} datagrams the fault touched, while robot-sim kept its schedule: the \
                 client stopped answering; {}; {}",
                share * 100.0,
                phase.bad_replies,
                phase.tally.affected(),
                self.watch.replies(),
                self.scheduling
            );
            phases.push((
                share,
                phase.bad_replies,
                phase.tally.affected(),
                phase.robot_overruns,
            ));
            last = Some(phase.tally);
        }
        eprintln!(
            "{what}: the host stalled in each of three tries (share, bad replies, datagrams the \
             fault touched, robot-sim overruns): {phases:?}; the share is not judged; {}; {}",
            self.watch.replies(),
            self.scheduling
        );
        last.expect("three tries")
    }

    /// Stops robot-sim and returns its closing summary; a safety stop fails the test.
    fn finish(self) -> String {
        drop((self.watch, self.ipc));
        self.robot_sim.signal(libc::SIGTERM);
        let summary = self
            .robot_sim
            .expect_line(Duration::from_secs(5), "summary", |l| {
                l.contains("max command step") || l.contains("SAFETY STOP")
            });
        assert!(!summary.contains("SAFETY STOP"), "{summary}");
        let ratio: f64 = summary
            .split(" = ")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no step ratio in {summary:?}"));
        assert!(
            ratio <= 0.9 + 1e-6,
            "a command step of {ratio} of the limit"
        );
        assert!(ratio > 0.0, "the arm was never commanded: {summary}");
        summary
    }
}

/// One fault phase: what the proxy did, and the replies the robot graded bad meanwhile (and
/// in the clean second after).
struct Phase {
    tally: Tally,
    bad_replies: u64,
    /// Send periods robot-sim missed meanwhile: the host stalled it too.
    robot_overruns: u64,
}

/// A fault, the conditions its receiver counts it under, and the proxy's count of it.
type Case = (
    &'static str,
    Faults,
    &'static [LinkCondition],
    fn(&Tally) -> u64,
);

/// Decoding refusals: what random bytes fall under.
const UNDECODABLE: [LinkCondition; 5] = [
    LinkCondition::Truncated,
    LinkCondition::Malformed,
    LinkCondition::WrongMessageIdentifier,
    LinkCondition::WrongValueCount,
    LinkCondition::MissingRequiredField,
];

fn count_of(counts: &LinkConditionCounts, conditions: &[LinkCondition]) -> u64 {
    conditions.iter().map(|&c| counts.get(c)).sum()
}

/// The part of a summary after `key ` up to the next comma or semicolon, as a number.
fn summary_number(summary: &str, key: &str) -> u64 {
    summary
        .split(&format!("{key} "))
        .nth(1)
        .and_then(|rest| rest.split([',', ';']).next())
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no `{key}` in {summary:?}"))
}

#[test]
fn damaged_foreign_duplicated_and_reordered_datagrams_are_refused_and_commanding_goes_on() {
    let _one = ONE_RIG.lock().unwrap_or_else(|e| e.into_inner());
    let mut rig = Rig::start("lossy", 1);
    let p = 0.05;
    let phase = Duration::from_millis(1500);
    let cases: [Case; 7] = [
        (
            "duplicates",
            Faults {
                duplicate: p,
                ..Faults::default()
            },
            &[LinkCondition::Duplicate],
            |t| t.duplicated,
        ),
        (
            "reordering",
            Faults {
                reorder: p,
                ..Faults::default()
            },
            &[LinkCondition::Reordered],
            |t| t.reordered,
        ),
        (
            "truncation",
            Faults {
                truncate: p,
                ..Faults::default()
            },
            &UNDECODABLE,
            |t| t.truncated,
        ),
        (
            "oversize",
            Faults {
                oversize: p,
                ..Faults::default()
            },
            &[LinkCondition::Oversize],
            |t| t.oversized,
        ),
        (
            "wrong message ids",
            Faults {
                wrong_id: p,
                ..Faults::default()
            },
            &[LinkCondition::WrongMessageIdentifier],
            |t| t.wrong_id,
        ),
        (
            "random bytes",
            Faults {
                random: p,
                ..Faults::default()
            },
            &UNDECODABLE,
            |t| t.random,
        ),
        (
            "a second sender",
            Faults {
                foreign_copy: p,
                ..Faults::default()
            },
            &[LinkCondition::ForeignSender],
            |t| t.foreign_copies,
        ),
    ];
    for direction in [Direction::ToClient, Direction::ToRobot] {
        for (name, faults, conditions, done) in &cases {
            // A duplicated or reordered reply is not a condition of the robot's decoder: the
            // robot takes only the reply to its newest message and grades the rest (below).
            if direction == Direction::ToRobot && matches!(*name, "duplicates" | "reordering") {
                continue;
            }
            let what = format!("{name} {direction:?}");
            let before = count_of(&rig.watch.counts(direction), conditions);
            let tally = rig.commanding_through(&what, direction, *faults, phase);
            let after = count_of(&rig.watch.counts(direction), conditions);
            assert!(done(&tally) > 0, "{what}: the proxy did nothing: {tally:?}");
            assert!(
                after > before,
                "{what}: {tally:?} but the receiver counted nothing under {conditions:?}"
            );
        }
    }
    // Duplicated and reordered replies: the robot takes none of them as a reply.
    let replies = rig.commanding_through(
        "duplicated and reordered replies",
        Direction::ToRobot,
        Faults {
            duplicate: p,
            reorder: p,
            ..Faults::default()
        },
        phase,
    );
    assert!(
        replies.duplicated > 0 && replies.reordered > 0,
        "{replies:?}"
    );
    // Bytes flipped at random in the monitoring messages: whatever they turn into, the guard
    // keeps every command within the limits (checked in `finish`).
    let corrupted = rig.fault(
        Direction::ToClient,
        Faults {
            corrupt: p,
            ..Faults::default()
        },
        phase,
    );
    assert!(corrupted.tally.corrupted > 0, "{:?}", corrupted.tally);
    rig.wait_until(
        Duration::from_secs(10),
        "commanding after corruption",
        |w| w.state.is_some_and(|s| s.session_state == ACTIVE),
    );
    let summary = rig.finish();
    assert!(summary_number(&summary, "unexpected") > 0, "{summary}");
}

#[test]
fn loss_bursts_and_late_replies_grade_the_link_as_fri_does_and_commanding_resumes() {
    let _one = ONE_RIG.lock().unwrap_or_else(|e| e.into_inner());
    let mut rig = Rig::start("lossy", 2);
    // 2 % each way: bad replies stay far below the FAIR grade, and commanding goes on.
    for direction in [Direction::ToClient, Direction::ToRobot] {
        let faults = Faults {
            drop: 0.02,
            ..Faults::default()
        };
        let what = format!("2 % loss {direction:?}");
        let tally = rig.commanding_through(&what, direction, faults, Duration::from_secs(3));
        assert!(tally.dropped > 0, "{what}: {tally:?}");
    }
    // 10 % of the replies lost (more than 5 % of those the proxy saw, which a stalled host
    // makes fewer): every lost one is graded bad, and the quality falls from EXCELLENT
    // (whether it reaches FAIR in a 64-reply window is chance at this rate).
    let ten = rig.fault(
        Direction::ToRobot,
        Faults {
            drop: 0.10,
            ..Faults::default()
        },
        Duration::from_secs(3),
    );
    assert!(
        ten.bad_replies >= ten.tally.dropped && ten.tally.dropped > ten.tally.received / 20,
        "10 % reply loss: {} bad replies for {:?}",
        ten.bad_replies,
        ten.tally
    );
    assert!(
        rig.watch.lowest_quality <= GOOD,
        "10 % reply loss left the quality EXCELLENT"
    );
    // A burst of 100 lost monitoring messages, a burst of 100 lost replies, and replies 30 ms
    // late (the rig's deadline is 20 ms): each makes 32 or more of the last 64 replies bad,
    // POOR, and the robot ends commanding; once the link is clean it commands again.
    let bursts = Faults {
        burst_every: 200,
        burst_len: 100,
        ..Faults::default()
    };
    let late = Faults {
        delay_ms: 30.0,
        ..Faults::default()
    };
    for (name, direction, faults) in [
        ("monitoring burst", Direction::ToClient, bursts),
        ("reply burst", Direction::ToRobot, bursts),
        ("late replies", Direction::ToRobot, late),
    ] {
        let drops = rig.watch.robot_drops();
        let tally = rig.fault(direction, faults, Duration::from_secs(2)).tally;
        assert!(tally.forwarded > 0, "{name}: {tally:?}");
        assert!(
            rig.watch.robot_drops() > drops && rig.watch.lowest_session < ACTIVE,
            "{name}: the robot kept commanding ({tally:?})"
        );
        rig.wait_until(Duration::from_secs(10), "commanding again", |w| {
            w.state.is_some_and(|s| s.session_state == ACTIVE)
        });
    }
    rig.finish();
}
