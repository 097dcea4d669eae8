//! Clock alignment against synthetic jittered delays and a drifting tracker clock.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp};
use russ_gaze::{ClockAligner, ClockParams};

const MS: f64 = 1e6;

/// Runs a 120 Hz tracker for `seconds` whose clock is `offset0 + drift * t` behind the host,
/// with delays of 0.5 ms + Exp(mean 3 ms) and 5 % spikes of 20-80 ms; returns the largest
/// estimation error after the first window, ns.
fn worst_error_ns(drift_ppm: f64, seconds: f64, seed: u64) -> (f64, ClockAligner) {
    let mut aligner = ClockAligner::new(&ClockParams::default());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let jitter = Exp::new(1.0 / (3.0 * MS)).unwrap();
    let offset0 = 7.3e9;
    let mut worst: f64 = 0.0;
    let n = (seconds * 120.0) as usize;
    for k in 0..n {
        let host_capture = 10e9 + k as f64 * 1e9 / 120.0;
        let true_offset = offset0 + drift_ppm * 1e-6 * (host_capture - 10e9);
        let tracker_ns = (host_capture - true_offset) as i64;
        let mut delay = 0.5 * MS + jitter.sample(&mut rng);
        if rng.random::<f64>() < 0.05 {
            delay += rng.random_range(20.0..80.0) * MS;
        }
        let arrival = (host_capture + delay) as i64;
        aligner.observe(tracker_ns, arrival);
        if host_capture > 10e9 + 4.5e9 {
            let estimate = aligner.to_host_ns(tracker_ns, arrival).unwrap() as f64;
            worst = worst.max((estimate - host_capture).abs());
        }
    }
    (worst, aligner)
}

#[test]
fn offset_is_recovered_within_a_millisecond_despite_jitter() {
    let (worst, aligner) = worst_error_ns(0.0, 30.0, 1);
    assert!(worst < 1.0 * MS, "worst error {} ms", worst / MS);
    assert!(aligner.drift_ppm().abs() < 200.0);
}

#[test]
fn drifting_clock_is_tracked() {
    for (drift, seed) in [(300.0, 2), (-300.0, 3)] {
        let (worst, aligner) = worst_error_ns(drift, 60.0, seed);
        // 60 s at 300 ppm is 18 ms of drift in total; the estimate stays within a millisecond.
        assert!(
            worst < 1.0 * MS,
            "drift {drift}: worst error {} ms",
            worst / MS
        );
        assert!(
            (aligner.drift_ppm() - drift).abs() < 150.0,
            "drift {drift}: estimated {}",
            aligner.drift_ppm()
        );
    }
}

#[test]
fn unlocked_aligner_aligns_nothing_and_jumps_forward_are_followed() {
    let mut aligner = ClockAligner::new(&ClockParams::default());
    assert!(!aligner.is_locked());
    assert_eq!(aligner.to_host_ns(5, 10), None);
    aligner.observe(1_000, 5_000_000);
    assert_eq!(aligner.offset_ns(5_000_000), Some(4_999_000));
    // The tracker clock jumps 1 s forward: the offset falls and is taken at once.
    aligner.observe(1_000_010_000, 5_100_000);
    assert_eq!(
        aligner.offset_ns(5_100_000),
        Some(5_100_000 - 1_000_010_000)
    );
}
