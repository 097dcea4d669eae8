use super::*;
use russ_core::messages::{ConfidenceSummary, TargetVessel};
use russ_robot::fri::{
    ClientCommandMode, ConnectionInfo, ConnectionQuality, ControlMode, DriveState, IpoData,
    MONITORING_MESSAGE_ID, MessageHeader, MonitorData, OperationMode, OverlayType, RobotInfo,
    SafetyState, TimeStamp,
};

/// The default home pose of robot-sim.
const HOME: [f64; 7] = russ_robot::config::DEFAULT_HOME_JOINT_RAD;

/// A monitoring message with every field a robot sends while commanding.
fn full_message(sequence: u32, state: SessionState, q: &[f64; 7]) -> MonitoringMessage {
    MonitoringMessage {
        header: MessageHeader {
            message_identifier: MONITORING_MESSAGE_ID,
            sequence_counter: sequence,
            reflected_sequence_counter: 0,
        },
        robot_info: Some(RobotInfo {
            safety_state: Some(SafetyState::Normal),
            drive_state: Some([DriveState::Active; 7]),
            operation_mode: Some(OperationMode::Automatic),
            control_mode: Some(ControlMode::Position),
        }),
        monitor_data: Some(MonitorData {
            measured_joint_position_rad: Some(*q),
            measured_torque_nm: Some([0.0; 7]),
            commanded_joint_position_rad: Some(*q),
            commanded_torque_nm: Some([0.0; 7]),
            external_torque_nm: Some([0.0; 7]),
            timestamp: Some(TimeStamp::default()),
        }),
        connection_info: Some(ConnectionInfo {
            session_state: state,
            quality: ConnectionQuality::Excellent,
            send_period_ms: Some(1),
            receive_multiplier: Some(1),
        }),
        ipo_data: Some(IpoData {
            joint_position_rad: Some(*q),
            client_command_mode: Some(ClientCommandMode::Position),
            overlay_type: Some(OverlayType::Joint),
            tracking_performance: Some(1.0),
        }),
    }
}

fn encode(message: &MonitoringMessage) -> Vec<u8> {
    let mut buffer: FriBuffer = [0; 1500];
    let len = message.encode(&mut buffer).unwrap();
    buffer[..len].to_vec()
}

fn monitoring(sequence: u32, state: SessionState, q: &[f64; 7]) -> Vec<u8> {
    encode(&full_message(sequence, state, q))
}

/// The joint positions of the reply in `out`, if a reply was due.
fn reply_joints(output: &CycleOutput, out: &FriBuffer) -> Option<Option<[f64; 7]>> {
    let len = output.reply_len?;
    let reply = CommandMessage::decode(&out[..len]).unwrap();
    Some(reply.joint_position_rad().copied())
}

fn mask(capture_ns: u64, lateral_mm: f32) -> VesselMaskHeader {
    VesselMaskHeader {
        trace: Trace::new(7, capture_ns),
        target: TargetVessel {
            found: 1,
            centroid_mm: [lateral_mm, 5.0],
            ..TargetVessel::default()
        },
        confidence: ConfidenceSummary {
            d_c_mm: 0.5,
            ..ConfidenceSummary::default()
        },
        ..VesselMaskHeader::default()
    }
}

const MS: u64 = 1_000_000;

#[test]
fn replies_reflect_the_monitoring_sequence_and_hold_the_measured_joints() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let output = cycle
        .on_datagram(
            &monitoring(41, SessionState::MonitoringReady, &HOME),
            MS,
            &mut out,
        )
        .unwrap();
    let len = output.reply_len.expect("a reply is due for every message");
    let reply = CommandMessage::decode(&out[..len]).unwrap();
    assert_eq!(reply.header.reflected_sequence_counter, 41);
    assert_eq!(reply.joint_position_rad(), Some(&HOME));
    assert_eq!(output.state.fri_sequence, 41);
    assert_eq!(output.state.vision_age_ns, u64::MAX);
}

#[test]
fn no_reply_in_idle_or_without_a_session_state() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let output = cycle
        .on_datagram(&monitoring(1, SessionState::Idle, &HOME), MS, &mut out)
        .unwrap();
    assert!(output.reply_len.is_none(), "IDLE is not answered");
    let mut message = full_message(2, SessionState::MonitoringReady, &HOME);
    message.connection_info = None;
    let output = cycle
        .on_datagram(&encode(&message), 2 * MS, &mut out)
        .unwrap();
    assert!(output.reply_len.is_none(), "no session state, no reply");
    assert_eq!(cycle.conditions().get(LinkCondition::NoConnectionInfo), 1);
}

#[test]
fn monitoring_without_ipo_or_torques_is_answered_with_the_measured_joints() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let mut message = full_message(1, SessionState::MonitoringReady, &HOME);
    message.ipo_data = None;
    let data = message.monitor_data.as_mut().unwrap();
    data.external_torque_nm = None;
    data.measured_torque_nm = None;
    let output = cycle.on_datagram(&encode(&message), MS, &mut out).unwrap();
    assert_eq!(reply_joints(&output, &out), Some(Some(HOME)));
    assert_eq!(cycle.conditions().summary(), "none");
}

#[test]
fn commanding_without_measured_joints_or_torques_holds_the_last_command_and_counts() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let output = cycle
        .on_datagram(
            &monitoring(1, SessionState::CommandingActive, &HOME),
            MS,
            &mut out,
        )
        .unwrap();
    let first = reply_joints(&output, &out)
        .expect("a reply")
        .expect("joints");
    // The arm moved, but this message has no measured joints: the reply repeats the last
    // command instead of following anything.
    let mut moved = HOME;
    moved[0] += 0.01;
    let mut message = full_message(2, SessionState::CommandingActive, &moved);
    message
        .monitor_data
        .as_mut()
        .unwrap()
        .measured_joint_position_rad = None;
    let output = cycle
        .on_datagram(&encode(&message), 2 * MS, &mut out)
        .unwrap();
    assert_eq!(reply_joints(&output, &out), Some(Some(first)));
    let mut message = full_message(3, SessionState::CommandingActive, &moved);
    message.monitor_data.as_mut().unwrap().external_torque_nm = None;
    let output = cycle
        .on_datagram(&encode(&message), 3 * MS, &mut out)
        .unwrap();
    assert_eq!(reply_joints(&output, &out), Some(Some(first)));
    let mut nan = HOME;
    nan[2] = f64::NAN;
    let output = cycle
        .on_datagram(
            &monitoring(4, SessionState::CommandingActive, &nan),
            4 * MS,
            &mut out,
        )
        .unwrap();
    assert_eq!(reply_joints(&output, &out), Some(Some(first)));
    let c = cycle.conditions();
    assert_eq!(c.get(LinkCondition::NoMeasuredJoints), 1);
    assert_eq!(c.get(LinkCondition::NoExternalTorque), 1);
    assert_eq!(c.get(LinkCondition::NonFiniteMeasurement), 1);
    assert_eq!(cycle.counters().holds, 3);
}

#[test]
fn a_client_that_never_saw_joints_answers_without_joint_positions() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let mut message = full_message(1, SessionState::MonitoringWait, &HOME);
    message.monitor_data = None;
    let output = cycle.on_datagram(&encode(&message), MS, &mut out).unwrap();
    assert_eq!(reply_joints(&output, &out), Some(None));
}

#[test]
fn bad_and_repeated_datagrams_give_no_reply_and_are_counted_by_reason() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let bytes = monitoring(5, SessionState::MonitoringReady, &HOME);
    assert!(matches!(
        cycle.on_datagram(&bytes[..bytes.len() / 2], MS, &mut out),
        Err(CycleError::Decode(_))
    ));
    cycle.on_datagram(&bytes, MS, &mut out).unwrap();
    assert_eq!(
        cycle.on_datagram(&bytes, 2 * MS, &mut out).unwrap_err(),
        CycleError::NotFresh
    );
    let older = monitoring(4, SessionState::MonitoringReady, &HOME);
    assert_eq!(
        cycle.on_datagram(&older, 3 * MS, &mut out).unwrap_err(),
        CycleError::NotFresh
    );
    let c = cycle.conditions();
    assert_eq!(c.get(LinkCondition::Truncated), 1);
    assert_eq!(c.get(LinkCondition::Duplicate), 1);
    assert_eq!(c.get(LinkCondition::Reordered), 1);
    assert!(matches!(
        cycle.first_error(LinkCondition::Truncated),
        Some(FriError::Truncated { .. })
    ));
}

/// Ten COMMANDING_ACTIVE cycles at HOME with counters far from where a new session starts.
fn command_a_long_running_session(cycle: &mut ControlCycle, out: &mut FriBuffer) {
    for sequence in 20_000..20_010 {
        cycle
            .on_datagram(
                &monitoring(sequence, SessionState::CommandingActive, &HOME),
                u64::from(sequence) * MS,
                out,
            )
            .unwrap();
    }
}

#[test]
fn a_restarted_robot_is_followed_within_a_few_cycles_and_reseeds_the_command() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    command_a_long_running_session(&mut cycle, &mut out);
    // The new robot session counts from 0 again and stands elsewhere.
    let mut moved = HOME;
    moved[1] += 0.2;
    let mut answered = None;
    for sequence in 0..russ_robot::session::RESTART_RUN + 2 {
        let result = cycle.on_datagram(
            &monitoring(sequence, SessionState::MonitoringWait, &moved),
            (30_000 + u64::from(sequence)) * MS,
            &mut out,
        );
        if let Ok(output) = result
            && answered.is_none()
        {
            answered = Some((sequence, reply_joints(&output, &out)));
        }
    }
    let (sequence, joints) = answered.expect("the new session is answered");
    assert!(sequence < russ_robot::session::RESTART_RUN, "{sequence}");
    assert_eq!(
        joints,
        Some(Some(moved)),
        "re-seeded from the new measurement"
    );
    assert_eq!(
        cycle.conditions().get(LinkCondition::RobotSessionRestart),
        1
    );
}

#[test]
fn a_hold_in_a_new_robot_session_never_repeats_the_old_sessions_command() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    command_a_long_running_session(&mut cycle, &mut out);
    // The new session's messages carry no measured joints: each cycle is a hold.
    let mut replies = Vec::new();
    for sequence in 0..russ_robot::session::RESTART_RUN + 2 {
        let mut message = full_message(sequence, SessionState::MonitoringWait, &HOME);
        message.monitor_data = None;
        if let Ok(output) = cycle.on_datagram(
            &encode(&message),
            (30_000 + u64::from(sequence)) * MS,
            &mut out,
        ) {
            replies.push(reply_joints(&output, &out));
        }
    }
    assert_eq!(
        cycle.conditions().get(LinkCondition::RobotSessionRestart),
        1
    );
    assert!(!replies.is_empty(), "the new session is answered");
    assert!(
        replies.iter().all(|r| *r == Some(None)),
        "a hold repeated a command of the old session: {replies:?}"
    );
}

#[test]
fn a_fresh_mask_is_traced_once_with_its_first_active_command() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    cycle.request(ScanRequest::START);
    let now = 1_000 * MS;
    cycle.set_mask(MaskInput::from_header(&mask(now - 10 * MS, 2.0)));
    // Not commanding yet: the mask waits.
    let output = cycle
        .on_datagram(
            &monitoring(1, SessionState::CommandingWait, &HOME),
            now,
            &mut out,
        )
        .unwrap();
    assert!(output.first_command_of.is_none());
    let output = cycle
        .on_datagram(
            &monitoring(2, SessionState::CommandingActive, &HOME),
            now + MS,
            &mut out,
        )
        .unwrap();
    let trace = output.first_command_of.expect("first command of the mask");
    assert_eq!(trace.seq, 7);
    assert_eq!(trace.stamp(Stage::Controller).received_ns, now + MS);
    assert_eq!(output.state.vision_age_ns, 11 * MS);
    let output = cycle
        .on_datagram(
            &monitoring(3, SessionState::CommandingActive, &HOME),
            now + 2 * MS,
            &mut out,
        )
        .unwrap();
    assert!(output.first_command_of.is_none(), "only the first command");
}

#[test]
fn a_mask_older_than_the_budget_is_traced_so_it_counts_as_a_budget_miss() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let now = 1_000 * MS;
    cycle.set_mask(MaskInput::from_header(&mask(now - 50 * MS, 2.0)));
    let output = cycle
        .on_datagram(
            &monitoring(1, SessionState::CommandingActive, &HOME),
            now,
            &mut out,
        )
        .unwrap();
    let trace = output.first_command_of.expect("the late mask is traced");
    let mut recorder = russ_core::latency::LatencyRecorder::new(36 * MS);
    assert_eq!(recorder.record_trace(&trace, now + MS), Some(51 * MS));
    let snapshot = recorder.snapshot("controller", 1, now);
    let end_to_end = snapshot
        .rows()
        .iter()
        .find(|r| russ_core::latency::name_str(&r.name) == "end-to-end")
        .copied()
        .expect("an end-to-end row");
    assert_eq!((end_to_end.count, end_to_end.misses), (1, 1));
}

#[test]
fn a_mask_replaced_before_it_gave_a_command_is_counted_by_the_session_state() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let now = 1_000 * MS;
    let fresh = |at: u64| MaskInput::from_header(&mask(at - 5 * MS, 2.0));
    cycle.set_mask(fresh(now));
    cycle
        .on_datagram(
            &monitoring(1, SessionState::MonitoringReady, &HOME),
            now,
            &mut out,
        )
        .unwrap();
    cycle.set_mask(fresh(now + 30 * MS));
    assert_eq!(cycle.counters().masks_not_commanding, 1);
    let output = cycle
        .on_datagram(
            &monitoring(2, SessionState::CommandingActive, &HOME),
            now + 31 * MS,
            &mut out,
        )
        .unwrap();
    assert!(
        output.first_command_of.is_some(),
        "the second mask commands"
    );
    // Two masks within one cycle while commanding: the first never gives a command.
    cycle.set_mask(fresh(now + 60 * MS));
    cycle.set_mask(fresh(now + 61 * MS));
    cycle.set_mask(None);
    let c = cycle.counters();
    assert_eq!((c.masks_superseded, c.masks_not_commanding), (2, 1));
}

#[test]
fn a_mask_without_target_or_with_nan_gives_no_vision() {
    let mut header = mask(5, 1.0);
    header.target.found = 0;
    assert!(MaskInput::from_header(&header).is_none());
    let mut header = mask(5, f32::NAN);
    header.target.found = 1;
    assert!(MaskInput::from_header(&header).is_none());
    let input = MaskInput::from_header(&mask(5, 2.5)).unwrap();
    assert!((input.vision.lateral_error_m - 0.0025).abs() < 1e-12);
    assert!((input.vision.confidence_offset_m - 0.0005).abs() < 1e-12);
}

#[test]
fn scan_requests_start_and_stop_a_scan() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    assert_eq!(cycle.controller().phase(), ScanPhase::Idle);
    cycle.request(ScanRequest::NONE);
    assert_eq!(cycle.controller().phase(), ScanPhase::Idle);
    cycle.request(ScanRequest::START);
    assert_eq!(cycle.controller().phase(), ScanPhase::Approach);
    cycle.request(ScanRequest::STOP);
    assert_eq!(cycle.controller().phase(), ScanPhase::Retract);
}

#[test]
fn a_robot_sending_at_another_period_than_the_control_cycle_is_held_still_and_counted() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let active_at = |sequence: u32, period_ms: u32| {
        let mut message = full_message(sequence, SessionState::CommandingActive, &HOME);
        message.connection_info.as_mut().unwrap().send_period_ms = Some(period_ms);
        encode(&message)
    };
    cycle.request(ScanRequest::START);
    for sequence in 1..=50 {
        let bytes = active_at(sequence, 2);
        let output = cycle
            .on_datagram(&bytes, u64::from(sequence) * MS, &mut out)
            .unwrap();
        assert_eq!(reply_joints(&output, &out), Some(Some(HOME)));
        assert!(!cycle.is_commanding());
    }
    assert_eq!(
        cycle.conditions().get(LinkCondition::SendPeriodMismatch),
        50
    );
    // At the control cycle's period (1 ms) the approach moves the probe towards the skin.
    let mut commands = Vec::new();
    for sequence in 51..=100 {
        let bytes = active_at(sequence, 1);
        let output = cycle
            .on_datagram(&bytes, u64::from(sequence) * MS, &mut out)
            .unwrap();
        assert!(cycle.is_commanding());
        commands.push(reply_joints(&output, &out).flatten().unwrap());
    }
    assert_ne!(commands.last(), Some(&HOME));
    assert_eq!(
        cycle.conditions().get(LinkCondition::SendPeriodMismatch),
        50
    );
}

#[test]
fn loop_stats_report_receive_to_send_period_and_jitter() {
    let mut stats = LoopStats::new(MS);
    for i in 0..100 {
        stats.record_receive_to_send(20_000 + i);
        stats.record_period(MS + 10_000 * (i % 3));
    }
    let snapshot = stats.snapshot("controller-loop", 1, 2);
    let rows = snapshot.rows();
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[0].count, 100);
    assert!(rows[0].p50_ns >= 20_000 && rows[0].max_ns <= 20_200);
    assert!(rows[1].max_ns >= MS + 20_000 - 100);
    // Jitter of the 1.00 / 1.01 / 1.02 ms periods: 0, 10 and 20 us.
    assert!(rows[2].max_ns <= 20_100 && rows[2].max_ns >= 19_900);
}

#[test]
fn the_link_returns_the_robots_queued_datagrams_in_arrival_order_up_to_its_batch() {
    let robot = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut link =
        FriLink::bind("127.0.0.1:0".parse().unwrap(), robot.local_addr().unwrap()).unwrap();
    let to = link.local_address().unwrap();
    assert!(link.receive_batch(1).unwrap().is_empty());
    let sent = BATCH_DATAGRAMS as u8 + 3;
    for i in 0..sent {
        robot.send_to(&[i; 3], to).unwrap();
    }
    stranger.send_to(&[99; 3], to).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    let got: Vec<u8> = link
        .receive_batch(100)
        .unwrap()
        .iter()
        .map(|d| d[0])
        .collect();
    let newest: Vec<u8> = (3..sent).collect();
    assert_eq!(got, newest, "the newest {BATCH_DATAGRAMS}, oldest first");
    assert_eq!(link.overflow(), 3);
    assert_eq!(link.foreign(), 1);
    assert_eq!(link.first_foreign(), stranger.local_addr().ok());
    stranger.send_to(&[8; 3], to).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    assert!(
        link.receive_batch(100).unwrap().is_empty(),
        "a stranger only"
    );
    link.reply(b"ok").unwrap();
    let mut buffer = [0u8; 8];
    robot
        .set_read_timeout(Some(std::time::Duration::from_secs(1)))
        .unwrap();
    let (n, _) = robot.recv_from(&mut buffer).unwrap();
    assert_eq!(&buffer[..n], b"ok");
}

#[test]
fn a_receive_answers_its_newest_fresh_message_whatever_the_arrival_order() {
    let mut cycle = ControlCycle::new(ControlParams::default());
    let mut out: FriBuffer = [0; 1500];
    let state = SessionState::MonitoringReady;
    cycle
        .on_datagram(&monitoring(10, state, &HOME), MS, &mut out)
        .unwrap();
    let reflected = |output: &CycleOutput, out: &FriBuffer| {
        let len = output.reply_len.expect("a reply");
        CommandMessage::decode(&out[..len])
            .unwrap()
            .header
            .reflected_sequence_counter
    };
    // 12 overtook 11: 12 is answered, 11 is counted as reordered.
    let (m11, m12) = (monitoring(11, state, &HOME), monitoring(12, state, &HOME));
    let output = cycle
        .on_datagrams([m12.as_slice(), m11.as_slice()], 2 * MS, &mut out)
        .unwrap();
    assert_eq!(reflected(&output, &out), 12);
    assert_eq!(cycle.conditions().get(LinkCondition::Reordered), 1);
    // A backlog of 13 and 14 behind a damaged datagram: 14 is answered, 13 superseded.
    let lost = cycle.session().counters().lost;
    let (m13, m14) = (monitoring(13, state, &HOME), monitoring(14, state, &HOME));
    let output = cycle
        .on_datagrams(
            [&m13[..m13.len() / 2], m13.as_slice(), m14.as_slice()],
            3 * MS,
            &mut out,
        )
        .unwrap();
    assert_eq!(reflected(&output, &out), 14);
    assert_eq!(cycle.counters().superseded, 1);
    assert_eq!(cycle.conditions().get(LinkCondition::Truncated), 1);
    assert_eq!(
        cycle.session().counters().lost,
        lost,
        "13 was received, not lost"
    );
    // Only outdated datagrams: no reply, the error of the last.
    assert_eq!(
        cycle
            .on_datagrams([m14.as_slice(), m12.as_slice()], 4 * MS, &mut out)
            .unwrap_err(),
        CycleError::NotFresh
    );
}
