//! Datagram v1: round trip, every refusal, and no panic on any truncation or random bytes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_gaze::datagram::{HEADER_LEN, MAX_DATAGRAM_LEN, MAX_SAMPLES, SAMPLE_LEN};
use russ_gaze::{
    DatagramError, EncodeError, EyeSample, GazeIngest, GazeIngestParams, TrackerSample, Validity,
    decode, encode,
};

fn samples(n: usize) -> Vec<TrackerSample> {
    (0..n)
        .map(|i| TrackerSample {
            timestamp_ns: 1_000_000_000 + i as i64 * 8_333_333,
            screen_xy: [0.3 + 0.01 * i as f32, 0.6],
            validity: Validity(Validity::GAZE | Validity::LEFT_EYE),
            left: EyeSample {
                screen_xy: [0.31, 0.61],
                pupil_mm: 3.5,
            },
            right: EyeSample::default(),
        })
        .collect()
}

#[test]
fn round_trip_keeps_every_field() {
    let mut bytes = Vec::new();
    for n in [1, 7, MAX_SAMPLES] {
        let sent = samples(n);
        encode(42, &sent, &mut bytes).unwrap();
        assert_eq!(bytes.len(), HEADER_LEN + n * SAMPLE_LEN);
        let mut received = Vec::new();
        let header = decode(&bytes, &mut received).unwrap();
        assert_eq!((header.sequence, usize::from(header.sample_count)), (42, n));
        assert_eq!(received, sent);
    }
    assert_eq!(MAX_DATAGRAM_LEN, 1424);
}

#[test]
fn layout_matches_the_documented_offsets() {
    let mut bytes = Vec::new();
    encode(0x0102_0304, &samples(1), &mut bytes).unwrap();
    assert_eq!(&bytes[0..4], b"GZRS");
    assert_eq!(&bytes[4..6], &[1, 0]);
    assert_eq!(&bytes[8..12], &[4, 3, 2, 1]);
    assert_eq!(&bytes[12..14], &[1, 0]);
    assert_eq!(&bytes[16..24], &1_000_000_000i64.to_le_bytes());
    assert_eq!(&bytes[24..28], &0.3f32.to_le_bytes());
    assert_eq!(&bytes[32..36], &3u32.to_le_bytes());
    assert_eq!(&bytes[44..48], &3.5f32.to_le_bytes());
}

#[test]
fn each_structural_fault_has_its_error() {
    let mut good = Vec::new();
    encode(1, &samples(2), &mut good).unwrap();
    let mut out = Vec::new();
    let mut check = |bytes: &[u8], expected: DatagramError| {
        out.clear();
        assert_eq!(decode(bytes, &mut out), Err(expected));
        assert!(out.is_empty());
    };
    check(&good[..10], DatagramError::TooShort { len: 10 });
    let mut bad = good.clone();
    bad[0] = b'X';
    check(&bad, DatagramError::BadMagic { found: *b"XZRS" });
    let mut bad = good.clone();
    bad[4] = 2;
    check(&bad, DatagramError::UnsupportedVersion { found: 2 });
    let mut bad = good.clone();
    bad[6] = 1;
    check(
        &bad,
        DatagramError::UnknownHeaderFlags {
            flags: 1,
            reserved: 0,
        },
    );
    let mut bad = good.clone();
    bad[12] = 0;
    check(&bad, DatagramError::BadSampleCount { count: 0 });
    let mut bad = good.clone();
    bad[12] = 33;
    check(&bad, DatagramError::BadSampleCount { count: 33 });
    let mut bad = good.clone();
    bad[12] = 3;
    check(
        &bad,
        DatagramError::Truncated {
            count: 3,
            expected: 148,
            got: 104,
        },
    );
    let mut bad = good.clone();
    bad.push(0);
    check(
        &bad,
        DatagramError::TrailingBytes {
            count: 2,
            expected: 104,
            got: 105,
        },
    );
    assert_eq!(
        encode(0, &[], &mut Vec::new()),
        Err(EncodeError::SampleCount { count: 0 })
    );
    assert_eq!(
        encode(0, &samples(33), &mut Vec::new()),
        Err(EncodeError::SampleCount { count: 33 })
    );
}

#[test]
fn every_truncation_and_random_bytes_are_refused_without_panic() {
    let mut good = Vec::new();
    encode(9, &samples(MAX_SAMPLES), &mut good).unwrap();
    let mut out = Vec::new();
    for len in 0..good.len() {
        out.clear();
        assert!(decode(&good[..len], &mut out).is_err(), "length {len}");
    }
    let mut ingest = GazeIngest::new(&GazeIngestParams::default(), 64, 64).unwrap();
    let mut points = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut bytes = vec![0u8; 2 * MAX_DATAGRAM_LEN];
    for i in 0..20_000 {
        let len = rng.random_range(0..bytes.len());
        rng.fill(&mut bytes[..len]);
        if i % 2 == 0 && len >= HEADER_LEN {
            // A valid header over random samples exercises the sample checks.
            let count = rng.random_range(1..=MAX_SAMPLES);
            let header = &mut bytes[..HEADER_LEN];
            header[..4].copy_from_slice(b"GZRS");
            header[4..8].copy_from_slice(&[1, 0, 0, 0]);
            header[12..16].copy_from_slice(&[count as u8, 0, 0, 0]);
            let _ =
                ingest.ingest_datagram(&bytes[..HEADER_LEN + count * SAMPLE_LEN], i, &mut points);
        }
        let _ = ingest.ingest_datagram(&bytes[..len], i, &mut points);
    }
    let c = ingest.counters();
    assert!(c.datagrams_accepted > 0 && c.datagrams_bad_magic > 0);
    assert!(c.samples_undefined_flags > 0);
}
