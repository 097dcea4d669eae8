//! Any byte string gives a message or an error, never a panic; whatever decodes re-encodes
//! into the 1500-byte buffer and decodes again.
//!
//! Run: `fuzz/README.md`; seeded with `shared/robot/tests/fixtures/fri/*.bin`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use russ_robot::fri::{CommandMessage, FRI_MAX_MESSAGE_BYTES, FriBuffer, MonitoringMessage};

fuzz_target!(|bytes: &[u8]| {
    let mut buffer: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
    if let Ok(message) = MonitoringMessage::decode(bytes) {
        let length = message.encode(&mut buffer).expect("a decoded message fits");
        let again = MonitoringMessage::decode(&buffer[..length]).expect("re-encoding decodes");
        assert_eq!(again.header, message.header);
    }
    if let Ok(message) = CommandMessage::decode(bytes) {
        let length = message.encode(&mut buffer).expect("a decoded message fits");
        let again = CommandMessage::decode(&buffer[..length]).expect("re-encoding decodes");
        assert_eq!(again.header, message.header);
    }
});
