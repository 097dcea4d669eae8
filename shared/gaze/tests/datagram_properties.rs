//! Property tests of the gaze datagram parser: any bytes give samples or a named error, never a
//! panic; any valid samples encode and decode back exactly; a valid datagram cut short or
//! lengthened is refused.

use proptest::prelude::*;
use russ_gaze::datagram::{MAX_SAMPLES, decode, encode};
use russ_gaze::{EyeSample, TrackerSample, Validity};

fn eye() -> impl Strategy<Value = EyeSample> {
    ([any::<f32>(), any::<f32>()], any::<f32>()).prop_map(|(screen_xy, pupil_mm)| EyeSample {
        screen_xy,
        pupil_mm,
    })
}

/// Any values, NaN and infinities included: the parser carries them, the ingest checks judge.
fn sample() -> impl Strategy<Value = TrackerSample> {
    (
        any::<i64>(),
        [any::<f32>(), any::<f32>()],
        any::<u32>(),
        eye(),
        eye(),
    )
        .prop_map(
            |(timestamp_ns, screen_xy, bits, left, right)| TrackerSample {
                timestamp_ns,
                screen_xy,
                validity: Validity(bits),
                left,
                right,
            },
        )
}

fn bits(s: &TrackerSample) -> (i64, [u32; 2], u32, [u32; 3], [u32; 3]) {
    let eye = |e: &EyeSample| {
        [
            e.screen_xy[0].to_bits(),
            e.screen_xy[1].to_bits(),
            e.pupil_mm.to_bits(),
        ]
    };
    (
        s.timestamp_ns,
        s.screen_xy.map(f32::to_bits),
        s.validity.0,
        eye(&s.left),
        eye(&s.right),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_bytes_give_samples_or_an_error_without_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let mut out = Vec::new();
        if let Ok(header) = decode(&bytes, &mut out) {
            prop_assert_eq!(usize::from(header.sample_count), out.len());
        }
    }

    #[test]
    fn valid_samples_round_trip_bit_for_bit(
        sequence in any::<u32>(),
        samples in proptest::collection::vec(sample(), 1..=MAX_SAMPLES),
        extra in 1usize..16,
    ) {
        let mut bytes = Vec::new();
        encode(sequence, &samples, &mut bytes).unwrap();
        let mut out = Vec::new();
        let header = decode(&bytes, &mut out).unwrap();
        prop_assert_eq!(header.sequence, sequence);
        prop_assert_eq!(out.len(), samples.len());
        for (a, b) in out.iter().zip(&samples) {
            prop_assert_eq!(bits(a), bits(b));
        }
        for len in [bytes.len() - 1, bytes.len() / 2] {
            prop_assert!(decode(&bytes[..len], &mut out).is_err());
        }
        bytes.extend(std::iter::repeat_n(0u8, extra));
        prop_assert!(decode(&bytes, &mut out).is_err());
    }
}
