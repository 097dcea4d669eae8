//! FRI 1.15 monitoring and command messages: types, decoding and encoding.
//!
//! Field numbers (DESIGN.md section 5):
//!
//! ```text
//! FRIMonitoringMessage { 1 header, 2 robotInfo, 3 monitorData, 4 connectionInfo, 5 ipoData,
//!                        6 requestedTransformations (skipped), 15 endOfMessageData (skipped) }
//! MessageHeader        { 1 messageIdentifier, 2 sequenceCounter, 3 reflectedSequenceCounter }
//! RobotInfo            { 1 numberOfJoints, 2 safetyState, 5 repeated driveState,
//!                        6 operationMode, 7 controlMode }
//! MessageMonitorData   { 1 measuredJointPosition, 2 measuredTorque, 3 commandedJointPosition,
//!                        4 commandedTorque, 5 externalTorque, 15 timestamp }
//! ConnectionInfo       { 1 sessionState, 2 quality, 3 sendPeriod, 4 receiveMultiplier }
//! MessageIpoData       { 1 jointPosition, 10 clientCommandMode, 11 overlayType,
//!                        12 trackingPerformance }
//! FRICommandMessage    { 1 header, 2 commandData, 15 endOfMessageData (skipped) }
//! MessageCommandData   { 1 jointPosition, 2 cartesianWrenchFeedForward, 3 jointTorque }
//! JointValues          { repeated double value = 1 }
//! CartesianVector      { repeated double element = 1 }
//! TimeStamp            { 1 sec, 2 nanosec }
//! ```
//!
//! The robot sends every field of the monitoring message in every cycle (the SDK's reference
//! messages show it), so decoding requires all of them: a message cut short at a field boundary
//! is then refused as incomplete instead of being read as a shorter valid one. Unknown fields
//! are skipped, as protobuf prescribes, so additions by newer controllers do not break the link.

use super::wire::{Reader, WireType, Writer};
use super::{
    COMMAND_MESSAGE_ID, ClientCommandMode, ConnectionQuality, ControlMode, DriveState,
    FRI_MAX_MESSAGE_BYTES, FriBuffer, FriError, MONITORING_MESSAGE_ID, NUM_JOINTS, OperationMode,
    OverlayType, SafetyState, SessionState,
};

/// Header of every FRI message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageHeader {
    /// [`MONITORING_MESSAGE_ID`] or [`COMMAND_MESSAGE_ID`].
    pub message_identifier: u32,
    /// The sender's own counter, incremented by one per message (wrapping).
    pub sequence_counter: u32,
    /// The last sequence counter received from the other side.
    pub reflected_sequence_counter: u32,
}

/// Robot controller time of a monitoring message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TimeStamp {
    /// Seconds.
    pub sec: u32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl TimeStamp {
    /// The time in nanoseconds.
    pub fn as_ns(self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `robotInfo` of a monitoring message (`numberOfJoints` is checked to be [`NUM_JOINTS`] on
/// decoding and written as such on encoding, so it is not stored).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotInfo {
    pub safety_state: SafetyState,
    pub drive_state: [DriveState; NUM_JOINTS],
    pub operation_mode: OperationMode,
    pub control_mode: ControlMode,
}

/// `monitorData` of a monitoring message. Positions in rad, torques in Nm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorData {
    pub measured_joint_position_rad: [f64; NUM_JOINTS],
    pub measured_torque_nm: [f64; NUM_JOINTS],
    pub commanded_joint_position_rad: [f64; NUM_JOINTS],
    pub commanded_torque_nm: [f64; NUM_JOINTS],
    /// Torque caused by external forces (KUKA's estimate), Nm.
    pub external_torque_nm: [f64; NUM_JOINTS],
    pub timestamp: TimeStamp,
}

/// `connectionInfo` of a monitoring message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionInfo {
    pub session_state: SessionState,
    pub quality: ConnectionQuality,
    /// Period of monitoring messages, ms.
    pub send_period_ms: u32,
    /// The client replies to every `receive_multiplier`-th monitoring message.
    pub receive_multiplier: u32,
}

/// `ipoData` of a monitoring message: the robot's interpolator state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpoData {
    /// Joint positions the robot program's interpolator commands, rad.
    pub joint_position_rad: [f64; NUM_JOINTS],
    pub client_command_mode: ClientCommandMode,
    pub overlay_type: OverlayType,
    /// How well the robot follows the commands, 0..1.
    pub tracking_performance: f64,
}

/// One monitoring message (robot -> client).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitoringMessage {
    pub header: MessageHeader,
    pub robot_info: RobotInfo,
    pub monitor_data: MonitorData,
    pub connection_info: ConnectionInfo,
    pub ipo_data: IpoData,
}

/// `commandData` of a command message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandData {
    /// Commanded joint positions, rad (sent in every commanding mode).
    pub joint_position_rad: [f64; NUM_JOINTS],
    /// Cartesian wrench feed-forward [Fx, Fy, Fz (N), Tx, Ty, Tz (Nm)], WRENCH mode only.
    pub cartesian_wrench_feed_forward: Option<[f64; 6]>,
    /// Commanded joint torques, Nm, TORQUE mode only.
    pub joint_torque_nm: Option<[f64; NUM_JOINTS]>,
}

/// One command message (client -> robot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandMessage {
    pub header: MessageHeader,
    pub command_data: CommandData,
}

fn check_size(bytes: &[u8]) -> Result<(), FriError> {
    if bytes.len() > FRI_MAX_MESSAGE_BYTES {
        Err(FriError::TooLong {
            length: bytes.len(),
            max: FRI_MAX_MESSAGE_BYTES,
        })
    } else {
        Ok(())
    }
}

fn decode_header(bytes: &[u8], expected_id: u32) -> Result<MessageHeader, FriError> {
    let mut reader = Reader::new(bytes, "header");
    let (mut id, mut sequence, mut reflected) = (None, None, None);
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1..=3 => {
                reader.expect(wire_type, WireType::Varint)?;
                let value = Some(reader.uint32()?);
                match field {
                    1 => id = value,
                    2 => sequence = value,
                    _ => reflected = value,
                }
            }
            _ => reader.skip(wire_type)?,
        }
    }
    let found = id.ok_or(FriError::MissingField("header.messageIdentifier"))?;
    if found != expected_id {
        return Err(FriError::WrongMessageIdentifier {
            expected: expected_id,
            found,
        });
    }
    Ok(MessageHeader {
        message_identifier: found,
        sequence_counter: sequence.ok_or(FriError::MissingField("header.sequenceCounter"))?,
        reflected_sequence_counter: reflected
            .ok_or(FriError::MissingField("header.reflectedSequenceCounter"))?,
    })
}

/// Reads `repeated double (value|element) = 1` (packed or unpacked) into exactly `N` values.
/// A wrong count is reported through `wrong_count(found)`.
fn decode_doubles<const N: usize>(
    bytes: &[u8],
    context: &'static str,
    wrong_count: impl Fn(usize) -> FriError,
) -> Result<[f64; N], FriError> {
    let mut values = [0.0; N];
    let mut count = 0usize;
    let mut store = |value: f64| {
        if let Some(slot) = values.get_mut(count) {
            *slot = value;
        }
        count += 1;
    };
    let mut reader = Reader::new(bytes, context);
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        if field != 1 {
            reader.skip(wire_type)?;
            continue;
        }
        match wire_type {
            WireType::Fixed64 => store(reader.double()?),
            WireType::LengthDelimited => {
                let packed = reader.length_delimited()?;
                if packed.len() % 8 != 0 {
                    return Err(reader.malformed("packed doubles not a multiple of 8 bytes"));
                }
                let mut packed_reader = Reader::new(packed, context);
                while !packed_reader.is_empty() {
                    store(packed_reader.double()?);
                }
            }
            _ => return Err(reader.malformed("field has the wrong wire type")),
        }
    }
    if count == N {
        Ok(values)
    } else {
        Err(wrong_count(count))
    }
}

fn decode_joint_values(bytes: &[u8], field: &'static str) -> Result<[f64; NUM_JOINTS], FriError> {
    decode_doubles(bytes, field, |found| FriError::WrongJointCount {
        field,
        expected: NUM_JOINTS,
        found,
    })
}

/// Reads an enum field, unpacked (one value) or packed (every value goes to `store`).
fn decode_enum_values(
    reader: &mut Reader<'_>,
    wire_type: WireType,
    context: &'static str,
    mut store: impl FnMut(i32),
) -> Result<(), FriError> {
    match wire_type {
        WireType::Varint => store(reader.int32()?),
        WireType::LengthDelimited => {
            let mut packed = Reader::new(reader.length_delimited()?, context);
            while !packed.is_empty() {
                store(packed.int32()?);
            }
        }
        _ => return Err(reader.malformed("field has the wrong wire type")),
    }
    Ok(())
}

fn decode_robot_info(bytes: &[u8]) -> Result<RobotInfo, FriError> {
    let mut reader = Reader::new(bytes, "robotInfo");
    let (mut joints, mut safety, mut operation, mut control) = (None, None, None, None);
    let mut drives = [DriveState::Off; NUM_JOINTS];
    let mut drive_count = 0usize;
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1 | 2 | 6 | 7 => {
                reader.expect(wire_type, WireType::Varint)?;
                let value = reader.int32()?;
                match field {
                    1 => joints = Some(value),
                    2 => safety = Some(SafetyState::from_wire(value)),
                    6 => operation = Some(OperationMode::from_wire(value)),
                    _ => control = Some(ControlMode::from_wire(value)),
                }
            }
            5 => decode_enum_values(&mut reader, wire_type, "robotInfo.driveState", |value| {
                if let Some(slot) = drives.get_mut(drive_count) {
                    *slot = DriveState::from_wire(value);
                }
                drive_count += 1;
            })?,
            _ => reader.skip(wire_type)?,
        }
    }
    let joints = joints.ok_or(FriError::MissingField("robotInfo.numberOfJoints"))?;
    if usize::try_from(joints) != Ok(NUM_JOINTS) {
        return Err(FriError::WrongJointCount {
            field: "robotInfo.numberOfJoints",
            expected: NUM_JOINTS,
            found: usize::try_from(joints).unwrap_or(0),
        });
    }
    if drive_count != NUM_JOINTS {
        return Err(FriError::WrongJointCount {
            field: "robotInfo.driveState",
            expected: NUM_JOINTS,
            found: drive_count,
        });
    }
    Ok(RobotInfo {
        safety_state: safety.ok_or(FriError::MissingField("robotInfo.safetyState"))?,
        drive_state: drives,
        operation_mode: operation.ok_or(FriError::MissingField("robotInfo.operationMode"))?,
        control_mode: control.ok_or(FriError::MissingField("robotInfo.controlMode"))?,
    })
}

fn decode_timestamp(bytes: &[u8]) -> Result<TimeStamp, FriError> {
    let mut reader = Reader::new(bytes, "monitorData.timestamp");
    let (mut sec, mut nanosec) = (None, None);
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1 | 2 => {
                reader.expect(wire_type, WireType::Varint)?;
                let value = Some(reader.uint32()?);
                if field == 1 {
                    sec = value;
                } else {
                    nanosec = value;
                }
            }
            _ => reader.skip(wire_type)?,
        }
    }
    Ok(TimeStamp {
        sec: sec.ok_or(FriError::MissingField("monitorData.timestamp.sec"))?,
        nanosec: nanosec.ok_or(FriError::MissingField("monitorData.timestamp.nanosec"))?,
    })
}

fn decode_monitor_data(bytes: &[u8]) -> Result<MonitorData, FriError> {
    const NAMES: [&str; 5] = [
        "monitorData.measuredJointPosition",
        "monitorData.measuredTorque",
        "monitorData.commandedJointPosition",
        "monitorData.commandedTorque",
        "monitorData.externalTorque",
    ];
    let mut reader = Reader::new(bytes, "monitorData");
    let mut arrays: [Option<[f64; NUM_JOINTS]>; 5] = [None; 5];
    let mut timestamp = None;
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1..=5 => {
                reader.expect(wire_type, WireType::LengthDelimited)?;
                let index = field as usize - 1;
                arrays[index] = Some(decode_joint_values(
                    reader.length_delimited()?,
                    NAMES[index],
                )?);
            }
            15 => {
                reader.expect(wire_type, WireType::LengthDelimited)?;
                timestamp = Some(decode_timestamp(reader.length_delimited()?)?);
            }
            _ => reader.skip(wire_type)?,
        }
    }
    let array = |index: usize| arrays[index].ok_or(FriError::MissingField(NAMES[index]));
    Ok(MonitorData {
        measured_joint_position_rad: array(0)?,
        measured_torque_nm: array(1)?,
        commanded_joint_position_rad: array(2)?,
        commanded_torque_nm: array(3)?,
        external_torque_nm: array(4)?,
        timestamp: timestamp.ok_or(FriError::MissingField("monitorData.timestamp"))?,
    })
}

fn decode_connection_info(bytes: &[u8]) -> Result<ConnectionInfo, FriError> {
    let mut reader = Reader::new(bytes, "connectionInfo");
    let (mut session, mut quality, mut period, mut multiplier) = (None, None, None, None);
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1 | 2 => {
                reader.expect(wire_type, WireType::Varint)?;
                let value = reader.int32()?;
                if field == 1 {
                    session = Some(SessionState::from_wire(value));
                } else {
                    quality = Some(ConnectionQuality::from_wire(value));
                }
            }
            3 | 4 => {
                reader.expect(wire_type, WireType::Varint)?;
                let value = Some(reader.uint32()?);
                if field == 3 {
                    period = value;
                } else {
                    multiplier = value;
                }
            }
            _ => reader.skip(wire_type)?,
        }
    }
    Ok(ConnectionInfo {
        session_state: session.ok_or(FriError::MissingField("connectionInfo.sessionState"))?,
        quality: quality.ok_or(FriError::MissingField("connectionInfo.quality"))?,
        send_period_ms: period.ok_or(FriError::MissingField("connectionInfo.sendPeriod"))?,
        receive_multiplier: multiplier
            .ok_or(FriError::MissingField("connectionInfo.receiveMultiplier"))?,
    })
}

fn decode_ipo_data(bytes: &[u8]) -> Result<IpoData, FriError> {
    let mut reader = Reader::new(bytes, "ipoData");
    let (mut position, mut command_mode, mut overlay, mut tracking) = (None, None, None, None);
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1 => {
                reader.expect(wire_type, WireType::LengthDelimited)?;
                position = Some(decode_joint_values(
                    reader.length_delimited()?,
                    "ipoData.jointPosition",
                )?);
            }
            10 | 11 => {
                reader.expect(wire_type, WireType::Varint)?;
                let value = reader.int32()?;
                if field == 10 {
                    command_mode = Some(ClientCommandMode::from_wire(value));
                } else {
                    overlay = Some(OverlayType::from_wire(value));
                }
            }
            12 => {
                reader.expect(wire_type, WireType::Fixed64)?;
                tracking = Some(reader.double()?);
            }
            _ => reader.skip(wire_type)?,
        }
    }
    Ok(IpoData {
        joint_position_rad: position.ok_or(FriError::MissingField("ipoData.jointPosition"))?,
        client_command_mode: command_mode
            .ok_or(FriError::MissingField("ipoData.clientCommandMode"))?,
        overlay_type: overlay.ok_or(FriError::MissingField("ipoData.overlayType"))?,
        tracking_performance: tracking
            .ok_or(FriError::MissingField("ipoData.trackingPerformance"))?,
    })
}

/// Reads a length-delimited field of a top-level message with `decode`.
fn sub_message<T>(
    reader: &mut Reader<'_>,
    wire_type: WireType,
    decode: impl FnOnce(&[u8]) -> Result<T, FriError>,
) -> Result<Option<T>, FriError> {
    reader.expect(wire_type, WireType::LengthDelimited)?;
    decode(reader.length_delimited()?).map(Some)
}

impl MonitoringMessage {
    /// Decodes one monitoring datagram. Refuses oversized, truncated, malformed or incomplete
    /// messages, a wrong message identifier and joint counts other than [`NUM_JOINTS`].
    pub fn decode(bytes: &[u8]) -> Result<Self, FriError> {
        check_size(bytes)?;
        let mut reader = Reader::new(bytes, "monitoring message");
        let (mut header, mut robot_info, mut monitor_data) = (None, None, None);
        let (mut connection_info, mut ipo_data) = (None, None);
        while !reader.is_empty() {
            let (field, wire_type) = reader.tag()?;
            match field {
                1 => {
                    header = sub_message(&mut reader, wire_type, |bytes| {
                        decode_header(bytes, MONITORING_MESSAGE_ID)
                    })?
                }
                2 => robot_info = sub_message(&mut reader, wire_type, decode_robot_info)?,
                3 => monitor_data = sub_message(&mut reader, wire_type, decode_monitor_data)?,
                4 => connection_info = sub_message(&mut reader, wire_type, decode_connection_info)?,
                5 => ipo_data = sub_message(&mut reader, wire_type, decode_ipo_data)?,
                _ => reader.skip(wire_type)?,
            }
        }
        Ok(MonitoringMessage {
            header: header.ok_or(FriError::MissingField("header"))?,
            robot_info: robot_info.ok_or(FriError::MissingField("robotInfo"))?,
            monitor_data: monitor_data.ok_or(FriError::MissingField("monitorData"))?,
            connection_info: connection_info.ok_or(FriError::MissingField("connectionInfo"))?,
            ipo_data: ipo_data.ok_or(FriError::MissingField("ipoData"))?,
        })
    }

    /// Encodes into `buffer` with KUKA's field order and unpacked repeated values (the bytes
    /// of the SDK's reference messages); returns the message length in bytes.
    pub fn encode(&self, buffer: &mut FriBuffer) -> Result<usize, FriError> {
        let mut writer = Writer::new(buffer);
        writer.message(1, |w| encode_header(w, &self.header))?;
        let info = &self.robot_info;
        writer.message(2, |w| {
            w.int32(1, NUM_JOINTS as i32)?;
            w.int32(2, info.safety_state.to_wire())?;
            for drive in info.drive_state {
                w.int32(5, drive.to_wire())?;
            }
            w.int32(6, info.operation_mode.to_wire())?;
            w.int32(7, info.control_mode.to_wire())
        })?;
        let data = &self.monitor_data;
        writer.message(3, |w| {
            encode_doubles(w, 1, &data.measured_joint_position_rad)?;
            encode_doubles(w, 2, &data.measured_torque_nm)?;
            encode_doubles(w, 3, &data.commanded_joint_position_rad)?;
            encode_doubles(w, 4, &data.commanded_torque_nm)?;
            encode_doubles(w, 5, &data.external_torque_nm)?;
            w.message(15, |t| {
                t.uint32(1, data.timestamp.sec)?;
                t.uint32(2, data.timestamp.nanosec)
            })
        })?;
        let connection = &self.connection_info;
        writer.message(4, |w| {
            w.int32(1, connection.session_state.to_wire())?;
            w.int32(2, connection.quality.to_wire())?;
            w.uint32(3, connection.send_period_ms)?;
            w.uint32(4, connection.receive_multiplier)
        })?;
        let ipo = &self.ipo_data;
        writer.message(5, |w| {
            encode_doubles(w, 1, &ipo.joint_position_rad)?;
            w.int32(10, ipo.client_command_mode.to_wire())?;
            w.int32(11, ipo.overlay_type.to_wire())?;
            w.double(12, ipo.tracking_performance)
        })?;
        Ok(writer.len())
    }
}

impl CommandMessage {
    /// Decodes one command datagram (what the robot side receives). `commandData` with its
    /// `jointPosition` is required: the SDK's client sends it in every session state.
    pub fn decode(bytes: &[u8]) -> Result<Self, FriError> {
        check_size(bytes)?;
        let mut reader = Reader::new(bytes, "command message");
        let (mut header, mut command_data) = (None, None);
        while !reader.is_empty() {
            let (field, wire_type) = reader.tag()?;
            match field {
                1 => {
                    header = sub_message(&mut reader, wire_type, |bytes| {
                        decode_header(bytes, COMMAND_MESSAGE_ID)
                    })?
                }
                2 => command_data = sub_message(&mut reader, wire_type, decode_command_data)?,
                _ => reader.skip(wire_type)?,
            }
        }
        Ok(CommandMessage {
            header: header.ok_or(FriError::MissingField("header"))?,
            command_data: command_data.ok_or(FriError::MissingField("commandData"))?,
        })
    }

    /// Encodes into `buffer` (unpacked doubles, as the SDK writes them); returns the length.
    pub fn encode(&self, buffer: &mut FriBuffer) -> Result<usize, FriError> {
        let mut writer = Writer::new(buffer);
        writer.message(1, |w| encode_header(w, &self.header))?;
        let data = &self.command_data;
        writer.message(2, |w| {
            encode_doubles(w, 1, &data.joint_position_rad)?;
            if let Some(wrench) = &data.cartesian_wrench_feed_forward {
                encode_doubles(w, 2, wrench)?;
            }
            if let Some(torque) = &data.joint_torque_nm {
                encode_doubles(w, 3, torque)?;
            }
            Ok(())
        })?;
        Ok(writer.len())
    }
}

fn decode_command_data(bytes: &[u8]) -> Result<CommandData, FriError> {
    let mut reader = Reader::new(bytes, "commandData");
    let (mut position, mut wrench, mut torque) = (None, None, None);
    while !reader.is_empty() {
        let (field, wire_type) = reader.tag()?;
        match field {
            1 | 3 => {
                reader.expect(wire_type, WireType::LengthDelimited)?;
                let name = if field == 1 {
                    "commandData.jointPosition"
                } else {
                    "commandData.jointTorque"
                };
                let values = Some(decode_joint_values(reader.length_delimited()?, name)?);
                if field == 1 {
                    position = values;
                } else {
                    torque = values;
                }
            }
            2 => {
                reader.expect(wire_type, WireType::LengthDelimited)?;
                wrench = Some(decode_doubles(
                    reader.length_delimited()?,
                    "commandData.cartesianWrenchFeedForward",
                    |found| FriError::WrongValueCount {
                        field: "commandData.cartesianWrenchFeedForward",
                        expected: 6,
                        found,
                    },
                )?);
            }
            _ => reader.skip(wire_type)?,
        }
    }
    Ok(CommandData {
        joint_position_rad: position.ok_or(FriError::MissingField("commandData.jointPosition"))?,
        cartesian_wrench_feed_forward: wrench,
        joint_torque_nm: torque,
    })
}

fn encode_header(writer: &mut Writer<'_>, header: &MessageHeader) -> Result<(), FriError> {
    writer.uint32(1, header.message_identifier)?;
    writer.uint32(2, header.sequence_counter)?;
    writer.uint32(3, header.reflected_sequence_counter)
}

/// Writes `values` as a `JointValues`/`CartesianVector` sub-message with unpacked elements.
fn encode_doubles(writer: &mut Writer<'_>, field: u32, values: &[f64]) -> Result<(), FriError> {
    writer.message(field, |w| values.iter().try_for_each(|&v| w.double(1, v)))
}
