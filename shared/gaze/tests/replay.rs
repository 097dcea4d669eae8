//! Replay files: round trip and line-numbered errors.

use russ_gaze::{ReplayError, ReplayReader, ReplayWriter, TrackerSample};

#[test]
fn round_trip_keeps_samples_exactly() {
    let samples = vec![
        TrackerSample::gaze(1_000_000_000, [0.512_345_6, 0.1]),
        TrackerSample::invalid(1_008_333_333),
        TrackerSample::gaze(1_016_666_666, [1.0e-7, 0.999_999_9]),
    ];
    let mut writer = ReplayWriter::new(Vec::new()).unwrap();
    for s in &samples {
        writer.write(s).unwrap();
    }
    let bytes = writer.finish().unwrap();
    let text = String::from_utf8(bytes.clone()).unwrap();
    assert!(text.starts_with("# gaze-russ gaze replay v1\nt_ns,screen_x,screen_y,valid\n"));
    assert!(text.contains("1008333333,,,0\n"));
    let read: Vec<TrackerSample> = ReplayReader::new(&bytes[..])
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(read, samples);
}

#[test]
fn comments_and_blank_lines_are_skipped_and_bad_lines_named() {
    let text = "# gaze-russ gaze replay v1\r\nt_ns,screen_x,screen_y,valid\n\n# note\n5,0.5,0.5,1\n6,0.5,x,1\n";
    let mut reader = ReplayReader::new(text.as_bytes()).unwrap();
    assert_eq!(
        reader.next_sample().unwrap(),
        Some(TrackerSample::gaze(5, [0.5, 0.5]))
    );
    match reader.next_sample() {
        Err(ReplayError::BadLine { line, reason, .. }) => {
            assert_eq!(line, 6);
            assert_eq!(reason, "screen_y is not a number");
        }
        other => panic!("expected a bad line, got {other:?}"),
    }
    assert!(reader.next_sample().unwrap().is_none());
    for (body, reason) in [
        ("1,2,3", "fewer than 4 fields"),
        ("1,2,3,1,5", "more than 4 fields"),
        ("a,0.5,0.5,1", "t_ns is not an integer"),
        ("1,0.5,0.5,2", "valid is neither 0 nor 1"),
    ] {
        let text = format!("# gaze-russ gaze replay v1\nt_ns,screen_x,screen_y,valid\n{body}\n");
        let err = ReplayReader::new(text.as_bytes())
            .unwrap()
            .next_sample()
            .unwrap_err();
        assert!(err.to_string().contains(reason), "{err}");
    }
    let err = ReplayReader::new("t_ns,x,y,valid\n".as_bytes()).unwrap_err();
    assert!(
        matches!(err, ReplayError::BadHeader { line: 1, .. }),
        "{err}"
    );
}
