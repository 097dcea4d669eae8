//! The codec against the FRI 1.15 reference messages written by KUKA's SDK code
//! (`tests/fixtures/fri/README.md` lists the values checked here).

use russ_robot::fri::{
    COMMAND_MESSAGE_ID, ClientCommandMode, CommandMessage, ConnectionQuality, ControlMode,
    DriveState, FRI_MAX_MESSAGE_BYTES, FriBuffer, MONITORING_MESSAGE_ID, MonitoringMessage,
    OperationMode, OverlayType, SafetyState, SessionState,
};

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/fri/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"))
}

const MONITORING: [(&str, u32, SessionState, ConnectionQuality); 4] = [
    (
        "monitoring_wait.bin",
        0,
        SessionState::MonitoringWait,
        ConnectionQuality::Fair,
    ),
    (
        "monitoring_ready.bin",
        1,
        SessionState::MonitoringReady,
        ConnectionQuality::Excellent,
    ),
    (
        "commanding_wait.bin",
        2,
        SessionState::CommandingWait,
        ConnectionQuality::Excellent,
    ),
    (
        "commanding_active.bin",
        3,
        SessionState::CommandingActive,
        ConnectionQuality::Excellent,
    ),
];

const POSITION: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];

fn tenths(scale: f64) -> [f64; 7] {
    std::array::from_fn(|i| scale * i as f64)
}

fn check_monitoring(
    message: &MonitoringMessage,
    index: u32,
    session: SessionState,
    quality: ConnectionQuality,
) {
    let header = message.header;
    assert_eq!(header.message_identifier, MONITORING_MESSAGE_ID);
    assert_eq!(header.sequence_counter, 1000 + index);
    assert_eq!(header.reflected_sequence_counter, 0);

    let info = message.robot_info;
    assert_eq!(info.safety_state, SafetyState::Normal);
    assert_eq!(info.drive_state, [DriveState::Active; 7]);
    assert_eq!(info.operation_mode, OperationMode::Automatic);
    assert_eq!(info.control_mode, ControlMode::Position);

    let data = message.monitor_data;
    assert_eq!(data.measured_joint_position_rad, POSITION);
    assert_eq!(data.commanded_joint_position_rad, POSITION);
    assert_eq!(data.measured_torque_nm, tenths(0.1));
    assert_eq!(data.commanded_torque_nm, tenths(0.1));
    assert_eq!(data.external_torque_nm, tenths(0.01));
    assert_eq!(data.timestamp.sec, 1_700_000_000 + index);
    assert_eq!(data.timestamp.nanosec, 123_456_789);

    let connection = message.connection_info;
    assert_eq!(connection.session_state, session);
    assert_eq!(connection.quality, quality);
    assert_eq!(connection.send_period_ms, 1);
    assert_eq!(connection.receive_multiplier, 1);

    let ipo = message.ipo_data;
    assert_eq!(ipo.joint_position_rad, POSITION);
    assert_eq!(ipo.client_command_mode, ClientCommandMode::Position);
    assert_eq!(ipo.overlay_type, OverlayType::Joint);
    assert_eq!(ipo.tracking_performance, 1.0);
}

#[test]
fn monitoring_vectors_decode_to_the_listed_values() {
    for (name, index, session, quality) in MONITORING {
        let bytes = fixture(name);
        assert_eq!(bytes.len(), 467, "{name}");
        let message = MonitoringMessage::decode(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        check_monitoring(&message, index, session, quality);
    }
}

#[test]
fn monitoring_reencoding_reproduces_the_sdk_bytes() {
    for (name, ..) in MONITORING {
        let bytes = fixture(name);
        let message = MonitoringMessage::decode(&bytes).unwrap();
        let mut buffer: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
        let length = message.encode(&mut buffer).unwrap();
        assert_eq!(
            MonitoringMessage::decode(&buffer[..length]).unwrap(),
            message,
            "{name}"
        );
        // Same field order and unpacked layout as the SDK: even the bytes agree.
        assert_eq!(&buffer[..length], &bytes[..], "{name}");
    }
}

const COMMAND_JOINT_4: [f64; 5] = [
    -1.2,
    -1.1999993716817277,
    -1.199998121329916,
    -1.199996255168001,
    -1.1999937793587347,
];

#[test]
fn command_vectors_decode_to_the_listed_values() {
    for (index, joint_4) in COMMAND_JOINT_4.iter().enumerate() {
        let bytes = fixture(&format!("command_active_{index}.bin"));
        assert_eq!(bytes.len(), 79);
        let message = CommandMessage::decode(&bytes).unwrap();
        assert_eq!(message.header.message_identifier, COMMAND_MESSAGE_ID);
        assert_eq!(message.header.sequence_counter, 900 + index as u32);
        assert_eq!(
            message.header.reflected_sequence_counter,
            901 + index as u32
        );
        // The README writes joint 6 as 0.90000000000000002, the shortest form of the double 0.9.
        let expected = [0.0, 0.5, 0.0, *joint_4, 0.0, 0.9, 0.0];
        assert_eq!(message.command_data.joint_position_rad, expected);
        assert_eq!(message.command_data.cartesian_wrench_feed_forward, None);
        assert_eq!(message.command_data.joint_torque_nm, None);

        let mut buffer: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
        let length = message.encode(&mut buffer).unwrap();
        assert_eq!(CommandMessage::decode(&buffer[..length]).unwrap(), message);
        assert_eq!(&buffer[..length], &bytes[..]);
    }
}

#[test]
fn command_with_wrench_and_torque_round_trips() {
    let mut message = CommandMessage::decode(&fixture("command_active_2.bin")).unwrap();
    message.command_data.cartesian_wrench_feed_forward = Some([1.0, -2.0, 3.5, 0.1, 0.2, -0.3]);
    message.command_data.joint_torque_nm = Some([0.5, -0.5, 1.0, -1.0, 2.0, -2.0, 0.25]);
    let mut buffer: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
    let length = message.encode(&mut buffer).unwrap();
    assert_eq!(CommandMessage::decode(&buffer[..length]).unwrap(), message);
}

#[test]
fn a_monitoring_message_is_not_a_command_and_vice_versa() {
    use russ_robot::fri::FriError;
    let monitoring = fixture("commanding_active.bin");
    let command = fixture("command_active_0.bin");
    assert_eq!(
        CommandMessage::decode(&monitoring),
        Err(FriError::WrongMessageIdentifier {
            expected: COMMAND_MESSAGE_ID,
            found: MONITORING_MESSAGE_ID
        })
    );
    assert_eq!(
        MonitoringMessage::decode(&command),
        Err(FriError::WrongMessageIdentifier {
            expected: MONITORING_MESSAGE_ID,
            found: COMMAND_MESSAGE_ID
        })
    );
}
