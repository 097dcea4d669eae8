//! Any byte string gives the samples of a gaze datagram or a named error, never a panic; what
//! decodes re-encodes to the same bytes.
//!
//! Run: `fuzz/README.md`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use russ_gaze::{decode, encode};

fuzz_target!(|bytes: &[u8]| {
    let mut samples = Vec::new();
    if let Ok(header) = decode(bytes, &mut samples) {
        assert_eq!(usize::from(header.sample_count), samples.len());
        let mut again = Vec::new();
        encode(header.sequence, &samples, &mut again).expect("decoded samples encode");
        assert_eq!(again, bytes, "a decoded datagram re-encodes to its own bytes");
    }
});
