//! Property tests of the FRI codec (proptest, so the normal test suite and CI on the stable
//! toolchain exercise what the cargo-fuzz target `fri_decode` does on nightly): any bytes, and
//! any mutation of KUKA's reference messages, decode to a message or an error, never a panic;
//! whatever decodes re-encodes into the 1500-byte buffer and decodes to the same message.

use proptest::prelude::*;
use russ_robot::fri::{CommandMessage, FRI_MAX_MESSAGE_BYTES, FriBuffer, MonitoringMessage};

fn reference_messages() -> Vec<Vec<u8>> {
    let dir = format!("{}/tests/fixtures/fri", env!("CARGO_MANIFEST_DIR"));
    let mut messages: Vec<Vec<u8>> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            (path.extension()? == "bin").then(|| std::fs::read(&path).unwrap())
        })
        .collect();
    messages.sort();
    assert!(messages.len() >= 8, "reference messages in {dir}");
    messages
}

/// Decoding `bytes` either fails or gives a message that survives its own round trip.
fn decodes_safely(bytes: &[u8]) -> Result<(), TestCaseError> {
    let mut buffer: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
    if let Ok(message) = MonitoringMessage::decode(bytes) {
        let len = message.encode(&mut buffer).expect("a decoded message fits");
        let again = MonitoringMessage::decode(&buffer[..len]).expect("its encoding decodes");
        prop_assert_eq!(format!("{again:?}"), format!("{message:?}"));
    }
    if let Ok(message) = CommandMessage::decode(bytes) {
        let len = message.encode(&mut buffer).expect("a decoded message fits");
        let again = CommandMessage::decode(&buffer[..len]).expect("its encoding decodes");
        prop_assert_eq!(format!("{again:?}"), format!("{message:?}"));
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_bytes_decode_or_fail_without_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1600)) {
        decodes_safely(&bytes)?;
    }

    #[test]
    fn mutated_reference_messages_decode_or_fail_without_panic(
        pick in any::<prop::sample::Index>(),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let messages = reference_messages();
        let mut bytes = pick.get(&messages).clone();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        decodes_safely(&bytes)?;
        bytes.truncate(cut.index(bytes.len() + 1));
        decodes_safely(&bytes)?;
    }
}
