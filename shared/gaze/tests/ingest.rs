//! The input path: each per-sample rejection reason is counted, off-image and stale samples too.

use russ_gaze::{
    GazeIngest, GazeIngestParams, ScreenMapping, ScreenMappingParams, TrackerSample, Validity,
    encode,
};

const MS: i64 = 1_000_000;

fn ingest() -> GazeIngest {
    GazeIngest::new(&GazeIngestParams::default(), 256, 256).unwrap()
}

#[test]
fn each_bad_sample_is_counted_under_its_reason() {
    let mut ingest = ingest();
    let mut points = Vec::new();
    let t0 = 5_000 * MS;
    let arrival = |ts: i64| ts + 2 * MS;
    // The default layout puts the image at x 0.25..0.75, y 0.1..0.9 of the screen.
    let centre = [0.5f32, 0.5];
    let cases: Vec<TrackerSample> = vec![
        TrackerSample::gaze(t0, centre),                        // accepted
        TrackerSample::gaze(t0, centre),                        // same time: non-monotonic
        TrackerSample::gaze(-1, centre),                        // negative time
        TrackerSample::gaze(t0 + MS, [f32::NAN, 0.5]),          // NaN
        TrackerSample::gaze(t0 + 2 * MS, [0.5, f32::INFINITY]), // infinite
        TrackerSample::gaze(t0 + 3 * MS, [1.2, 0.5]),           // beyond the 0.05 margin
        TrackerSample::gaze(t0 + 4 * MS, [1.04, 0.5]),          // within the margin, off the image
        TrackerSample::gaze(t0 + 5 * MS, [0.1, 0.5]),           // on screen, off the image
        TrackerSample::invalid(t0 + 6 * MS),                    // blink
        TrackerSample {
            validity: Validity(Validity::GAZE | 1 << 7),
            ..TrackerSample::gaze(t0 + 7 * MS, centre)
        }, // undefined flag
        TrackerSample::gaze(t0 + 8 * MS, [0.26, 0.11]),         // accepted, near the top-left
    ];
    for s in cases {
        ingest.ingest_sample(s, arrival(s.timestamp_ns.max(t0)), &mut points);
    }
    let c = ingest.counters();
    assert_eq!(c.samples_accepted, 2);
    assert_eq!(c.samples_non_monotonic, 1);
    assert_eq!(c.samples_negative_time, 1);
    assert_eq!(c.samples_nan, 1);
    assert_eq!(c.samples_infinite, 1);
    assert_eq!(c.samples_out_of_range, 1);
    assert_eq!(c.samples_off_image, 2);
    assert_eq!(c.samples_tracker_invalid, 1);
    assert_eq!(c.samples_undefined_flags, 1);
    assert_eq!(points.len(), 2);
    // Screen centre -> image centre; (0.26, 0.11) -> (0.01 / 0.5, 0.01 / 0.8) * 256.
    assert!((points[0].pixel_xy[0] - 128.0).abs() < 1e-3);
    assert!((points[0].pixel_xy[1] - 128.0).abs() < 1e-3);
    assert!((points[1].pixel_xy[0] - 5.12).abs() < 1e-3);
    assert!((points[1].pixel_xy[1] - 3.2).abs() < 1e-3);
    // Aligned host time = tracker time + the 2 ms offset seen.
    assert_eq!(points[0].host_ns, t0 + 2 * MS);
}

#[test]
fn stale_samples_are_dropped_and_counted() {
    let mut ingest = ingest();
    let mut points = Vec::new();
    // Establish the offset with a prompt sample, then deliver one 300 ms late (limit 200 ms).
    ingest.ingest_sample(
        TrackerSample::gaze(1_000 * MS, [0.5, 0.5]),
        1_001 * MS,
        &mut points,
    );
    ingest.ingest_sample(
        TrackerSample::gaze(1_010 * MS, [0.5, 0.5]),
        1_311 * MS,
        &mut points,
    );
    ingest.ingest_sample(
        TrackerSample::gaze(1_320 * MS, [0.5, 0.5]),
        1_330 * MS,
        &mut points,
    );
    let c = ingest.counters();
    assert_eq!((c.samples_accepted, c.samples_stale), (2, 1));
}

#[test]
fn datagram_sequence_gaps_and_reordering_are_counted() {
    let mut ingest = ingest();
    let mut points = Vec::new();
    let mut bytes = Vec::new();
    for (i, seq) in [7u32, 8, 11, 10, 12].into_iter().enumerate() {
        let t = 1_000 * MS + i as i64 * 10 * MS;
        encode(seq, &[TrackerSample::gaze(t, [0.5, 0.5])], &mut bytes).unwrap();
        ingest.ingest_datagram(&bytes, t + MS, &mut points).unwrap();
    }
    let c = ingest.counters();
    assert_eq!(c.datagrams_accepted, 5);
    assert_eq!(c.datagrams_lost, 2 + 1);
    assert_eq!(c.datagrams_out_of_sequence, 1);
    assert!(
        ingest
            .ingest_datagram(b"nonsense bytes!!", 0, &mut points)
            .is_err()
    );
    assert_eq!(ingest.counters().datagrams_bad_magic, 1);
}

#[test]
fn mapping_round_trips_and_rejects_bad_layouts() {
    let params = ScreenMappingParams::default();
    let m = ScreenMapping::new(&params, 256, 200);
    let p = m.to_pixel(m.to_screen([17.5, 190.25])).unwrap();
    assert!((p[0] - 17.5).abs() < 1e-3 && (p[1] - 190.25).abs() < 1e-3);
    assert!(m.to_pixel(m.to_screen([256.0, 5.0])).is_none());
    let bad = GazeIngestParams {
        screen: ScreenMappingParams {
            image_left: 0.6,
            image_width: 0.5,
            ..ScreenMappingParams::default()
        },
        ..GazeIngestParams::default()
    };
    let err = GazeIngest::new(&bad, 64, 64).unwrap_err().to_string();
    assert!(err.contains("gaze.screen.image_width"), "{err}");
}

/// 133 Hz samples at the image centre from tracker time `from`, arriving `offset` later.
fn stream(
    ingest: &mut GazeIngest,
    from: i64,
    count: i64,
    offset: i64,
    points: &mut Vec<russ_gaze::GazePoint>,
) {
    for i in 0..count {
        let ts = from + i * 7_500_000;
        ingest.ingest_sample(TrackerSample::gaze(ts, [0.5, 0.5]), ts + offset, points);
    }
}

/// An input path locked onto a tracker 2 ms behind the host by 200 samples; its points, and
/// the tracker time of the next sample.
fn locked() -> (GazeIngest, Vec<russ_gaze::GazePoint>, i64) {
    let mut ingest = ingest();
    let mut points = Vec::new();
    let t0 = 10_000 * MS;
    stream(&mut ingest, t0, 200, 2 * MS, &mut points);
    (ingest, points, t0 + 200 * 7_500_000)
}

#[test]
fn one_sample_stamped_an_hour_ahead_is_rejected_alone_and_poisons_nothing() {
    let (mut ingest, mut points, next) = locked();
    let hour = 3_600_000 * MS;
    // Arrives on time, stamped an hour in the future.
    ingest.ingest_sample(
        TrackerSample::gaze(next + hour, [0.5, 0.5]),
        next + 2 * MS,
        &mut points,
    );
    stream(&mut ingest, next + 7_500_000, 200, 2 * MS, &mut points);
    let c = ingest.counters();
    assert_eq!(c.samples_clock_outlier, 1);
    assert_eq!(
        c.samples_non_monotonic, 0,
        "later samples were not poisoned"
    );
    assert_eq!(c.samples_accepted, 400);
    assert_eq!(c.clock_realignments, 0);
    assert_eq!(
        points.last().unwrap().host_ns,
        next + 200 * 7_500_000 + 2 * MS
    );
}

#[test]
fn a_persistent_clock_jump_is_followed_after_a_few_samples() {
    let (mut ingest, mut points, host) = locked();
    // The tracker restarts its clock near 0: every later timestamp is 10 s "behind".
    let restarted = 1_000 * MS;
    let offset = host - restarted + 2 * MS;
    stream(&mut ingest, restarted, 300, offset, &mut points);
    let c = ingest.counters();
    let confirm = u64::from(GazeIngestParams::default().clock.jump_confirm_samples);
    assert_eq!(c.clock_realignments, 1);
    assert_eq!(c.samples_clock_outlier, confirm - 1);
    assert_eq!(c.samples_accepted, 200 + 300 - (confirm - 1));
    assert_eq!(c.samples_stale + c.samples_non_monotonic, 0);
    // Aligned to the new clock: host time again = tracker time + offset.
    let last = restarted + 299 * 7_500_000;
    assert_eq!(points.last().unwrap().host_ns, last + offset);
}

#[test]
fn points_within_the_image_margin_are_kept_off_the_image_and_those_beyond_counted_off_it() {
    let mut ingest = ingest().with_image_margin_px([15.0, 15.0]);
    let m = ScreenMapping::new(&ScreenMappingParams::default(), 256, 256);
    let t0 = 5_000 * MS;
    let mut points = Vec::new();
    // 12 px above the top edge and 14 px past the right one: kept; 16 px above: off the image.
    for (k, pixel) in [[100.0, -12.0], [269.5, 40.0], [100.0, -16.0]]
        .into_iter()
        .enumerate()
    {
        let t = t0 + k as i64 * MS;
        ingest.ingest_sample(TrackerSample::gaze(t, m.to_screen(pixel)), t, &mut points);
    }
    let c = ingest.counters();
    assert_eq!((c.samples_accepted, c.samples_off_image), (2, 1), "{c:?}");
    assert!((points[0].pixel_xy[1] + 12.0).abs() < 1e-3, "{points:?}");
    assert!((points[1].pixel_xy[0] - 269.5).abs() < 1e-3, "{points:?}");
    // Without a margin the first two are off the image as well.
    let mut plain = self::ingest();
    for k in 0..2 {
        let t = t0 + k * MS;
        let pixel = [[100.0, -12.0], [269.5, 40.0]][k as usize];
        plain.ingest_sample(TrackerSample::gaze(t, m.to_screen(pixel)), t, &mut points);
    }
    assert_eq!(plain.counters().samples_off_image, 2);
}
