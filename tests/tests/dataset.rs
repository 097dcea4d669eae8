//! `russ dataset sim` with gaze recordings, `russ gaze plot` and `russ gaze pseudo-heatmap`
//! as processes.

use russ_gaze::recording::{GazeDatasetIndex, SweepRecordings};
use russ_tests::bin;
use std::path::Path;
use std::process::Command;

fn russ(args: &[&str]) -> String {
    let out = Command::new(bin("russ")).args(args).output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "russ {args:?}: {text}");
    text
}

#[test]
fn dataset_at_a_frame_rate_with_recordings_and_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = root.join("data");
    let data = data.to_str().unwrap();
    // 0.5 fps keeps the debug-build test fast: a 110-140 mm sweep at 8-12 mm/s is 9-18 s.
    russ(&[
        "dataset",
        "sim",
        "--volunteers",
        "1",
        "--sweeps-per-volunteer",
        "1",
        "--seed",
        "4",
        "--fps",
        "0.5",
        "--gaze-recordings",
        "4",
        "--gaze-heatmap-size",
        "32",
        "--out",
        data,
    ]);
    let index = GazeDatasetIndex::load(Path::new(data)).unwrap();
    assert_eq!(index.dataset.frame_rate_hz, Some(0.5));
    let sweep = index.sweep(0, 0).unwrap();
    let p = &sweep.sweep_params;
    let length_mm = (p.end_mm[0] - p.start_mm[0]).hypot(p.end_mm[1] - p.start_mm[1]);
    let frames = (length_mm / p.speed_mm_s * 0.5).floor() as usize + 1;
    assert_eq!(sweep.frames, frames);
    let recordings = SweepRecordings::load(Path::new(data), sweep).unwrap();
    assert_eq!((recordings.recordings, recordings.frames), (4, frames));
    // Samples at 120 Hz cover the frames: the last sample is within one period of the last
    // frame at 2 s per frame.
    let last = recordings.sample(0, recordings.samples - 1)[0];
    assert!(
        (last - 2.0 * (frames - 1) as f64).abs() < 1.0 / 120.0,
        "{last}"
    );
    assert_eq!(recordings.heatmap_px, 32);
    let svg = root.join("trace.svg");
    let text = russ(&[
        "gaze",
        "plot",
        "--data",
        data,
        "--volunteer",
        "0",
        "--sweep",
        "0",
        "--recording",
        "1",
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(text.contains("valid samples"), "{text}");
    // Drawn with plotters: two panels of lines (centroids) and circles (samples).
    let drawing = std::fs::read_to_string(&svg).unwrap();
    assert!(drawing.starts_with("<svg"), "{}", &drawing[..200]);
    assert!(
        drawing.matches("<polyline").count() >= 2,
        "no centroid lines"
    );
    assert!(
        drawing.matches("<circle").count() > 100,
        "too few gaze samples drawn"
    );
    let out = Command::new(bin("russ"))
        .args([
            "gaze",
            "plot",
            "--data",
            data,
            "--volunteer",
            "0",
            "--sweep",
            "0",
        ])
        .args(["--recording", "9", "--out", svg.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("recording 9 does not exist"));
}

#[test]
fn pseudo_heatmap_cli_reproduces_the_committed_vector() {
    let fixture: serde_json::Value = serde_json::from_str(include_str!(
        "../../shared/vision/tests/fixtures/pseudo_heatmap_seed7.json"
    ))
    .unwrap();
    let text = russ(&[
        "gaze",
        "pseudo-heatmap",
        "--centre-x",
        "100",
        "--centre-y",
        "140",
        "--seed",
        "7",
        "--size",
        "256",
    ]);
    let got: serde_json::Value = serde_json::from_str(&text).unwrap();
    for key in [
        "seed",
        "height_px",
        "width_px",
        "reference_kernel_px",
        "kernel_px",
        "label_centre_px",
        "points",
        "centroid_variance_px2",
        "point_variance_px2",
        "sampled_points_px",
        "nonzero_pixels",
    ] {
        assert_eq!(got[key], fixture[key], "{key}");
    }
    // Printed f64 may differ from the parsed one in the last bit.
    let close = |a: &serde_json::Value, b: &serde_json::Value, tolerance: f64| {
        (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < tolerance
    };
    for axis in 0..2 {
        assert!(close(
            &got["centroid_px"][axis],
            &fixture["centroid_px"][axis],
            1e-9
        ));
    }
    assert!(close(&got["map_sum"], &fixture["map_sum"], 1e-3));
    for pixel in fixture["sample_pixels"].as_array().unwrap() {
        let (row, col) = (pixel[0].as_u64().unwrap(), pixel[1].as_u64().unwrap());
        assert!(
            close(&got["map"][row as usize][col as usize], &pixel[2], 1e-6),
            "{pixel}"
        );
    }
}

#[test]
fn sim_compare_writes_the_image_tiles_and_plots_both_histograms() {
    let real = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    for (name, value) in [("a.png", 60u8), ("b.png", 120u8)] {
        let image = russ_sim::image::GrayImage {
            width: 200,
            height: 200,
            pixels: vec![value; 200 * 200],
        };
        russ_sim::image::write_png_gray(&real.path().join(name), &image).unwrap();
    }
    let (real_dir, out_dir) = (real.path().to_str().unwrap(), out.path().to_str().unwrap());
    let text = russ(&[
        "sim", "compare", "--real", real_dir, "--out", out_dir, "--frames", "2",
    ]);
    assert!(text.contains("histogram: "), "{text}");
    let tiles = std::fs::read(out.path().join("compare.png")).unwrap();
    assert_eq!(&tiles[..8], b"\x89PNG\r\n\x1a\n");
    // A bar per bin of each set, drawn with plotters.
    let svg = std::fs::read_to_string(out.path().join("histogram.svg")).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..200]);
    let bars = svg.matches("<rect").count();
    assert!(
        bars >= 2 * russ_sim::compare::HISTOGRAM_BINS,
        "{bars} rects"
    );
}
