//! Gaze recordings of the simulated dataset: a tiny rendered dataset for the files, and a
//! synthetic 30 fps sweep (no rendering) for the schedule, the samples and the heatmaps.

use ndarray::{Array1, Array2, Array3, Array4};
use russ_gaze::OperatorParams;
use russ_gaze::population::{OperatorHabits, OperatorPopulation};
use russ_gaze::recording::{
    GazeDatasetIndex, GazeRecorder, HEATMAPS_KEY, INTENTION_KEY, RecordingParams,
    RecordingSchedule, SAMPLES_KEY, SweepRecordings, TARGET_KEY, read_npy, write_dataset_with_gaze,
};
use russ_sim::dataset::{DatasetIndex, DatasetOptions, FrameTiming, RenderedSweep};
use russ_sim::{ProbeParams, VesselTruth};
use russ_vision::{GazeHeatmapper, HeatmapParams};
use std::path::Path;

fn params(recordings: usize, side: usize) -> RecordingParams {
    RecordingParams {
        recordings_per_sweep: recordings,
        heatmap_size_px: side,
        ..RecordingParams::default()
    }
}

/// Two vessels drifting slowly across a default-probe frame, 10 s at 30 fps.
struct SyntheticSweep {
    probe: ProbeParams,
    times: Vec<f64>,
    vessels: Vec<Vec<VesselTruth>>,
}

impl SyntheticSweep {
    fn new() -> Self {
        let times: Vec<f64> = (0..=300).map(|k| k as f64 / 30.0).collect();
        let vessels = times
            .iter()
            .map(|&t| {
                let vessel = |id: u8, x: f64, y: f64| VesselTruth {
                    id,
                    centroid_px: [x, y],
                    area_px: 250,
                    ..VesselTruth::default()
                };
                vec![
                    vessel(1, 70.0 + 3.0 * t, 50.0),
                    vessel(2, 180.0 - 2.0 * t, 140.0 + t),
                ]
            })
            .collect();
        Self {
            probe: ProbeParams::default(),
            times,
            vessels,
        }
    }

    fn rendered<'a>(&'a self, dir: &'a Path) -> RenderedSweep<'a> {
        RenderedSweep {
            volunteer: 0,
            sweep: 0,
            probe: &self.probe,
            times_s: &self.times,
            vessels: &self.vessels,
            dir,
            relative_dir: "v000/s00",
        }
    }

    fn centroid(&self, k: usize, id: u8) -> [f64; 2] {
        self.vessels[k][usize::from(id) - 1].centroid_px
    }
}

fn simulate(recordings: usize) -> (SyntheticSweep, SweepRecordings, GazeRecorder) {
    let sweep = SyntheticSweep::new();
    let mut recorder = GazeRecorder::new(&params(recordings, 64), 5).unwrap();
    let out = recorder.simulate(&sweep.rendered(Path::new("."))).unwrap();
    (sweep, out, recorder)
}

#[test]
fn tiny_dataset_has_the_documented_files_and_is_byte_identical() {
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let options = DatasetOptions {
        volunteers: 1,
        sweeps_per_volunteer: 1,
        seed: 3,
        timing: FrameTiming::PerSweep(3),
    };
    for dir in &dirs {
        write_dataset_with_gaze(dir.path(), &options, &params(4, 32), |_| {}).unwrap();
    }
    let root = dirs[0].path();
    let index = GazeDatasetIndex::load(root).unwrap();
    assert_eq!(index.dataset.format_version, 2);
    let gaze = index.gaze.as_ref().unwrap();
    assert_eq!((gaze.recordings_per_sweep, gaze.heatmap_size_px), (4, 32));
    assert_eq!(gaze.kernel_px, [4, 4]);
    assert_eq!(gaze.recordings.len(), 4);
    let sweep = index.sweep(0, 0).unwrap();
    let (n, h, w) = (
        3,
        index.dataset.probe.height_px,
        index.dataset.probe.width_px,
    );
    // Typed reads fail on another dtype or rank.
    let file = |key: &str| root.join(&sweep.extra_files[key]);
    let samples: Array3<f64> = read_npy(&file(SAMPLES_KEY)).unwrap();
    let intention: Array2<u8> = read_npy(&file(INTENTION_KEY)).unwrap();
    let target: Array2<u8> = read_npy(&file(TARGET_KEY)).unwrap();
    let heatmaps: Array4<u8> = read_npy(&file(HEATMAPS_KEY)).unwrap();
    let times: Array1<f64> = read_npy(&root.join(&sweep.times_file)).unwrap();
    let m = samples.dim().1;
    let expected_m = (times[n - 1] * gaze.tracker_rate_hz).floor() as usize + 1;
    assert!(
        m.abs_diff(expected_m) <= 1,
        "{m} samples, {expected_m} expected"
    );
    assert_eq!(samples.dim(), (4, m, 4));
    assert_eq!(intention.dim(), (4, n));
    assert_eq!(target.dim(), (4, n));
    assert_eq!(heatmaps.dim(), (4, n, 32, 32));
    for sample in samples
        .outer_iter()
        .flat_map(|r| r.outer_iter().map(|s| s.to_vec()).collect::<Vec<_>>())
    {
        let valid = sample[3] == 1.0;
        assert!(valid || sample[3] == 0.0);
        assert_eq!(
            valid,
            sample[1].is_finite() && sample[2].is_finite(),
            "{sample:?}"
        );
        if valid {
            assert!((-50.0..w as f64 + 50.0).contains(&sample[1]), "{sample:?}");
            assert!((-50.0..h as f64 + 50.0).contains(&sample[2]), "{sample:?}");
        }
    }
    // The simulator's own index type still reads a version 2 index.
    let text = std::fs::read_to_string(root.join("index.json")).unwrap();
    let plain: DatasetIndex = serde_json::from_str(&text).unwrap();
    assert_eq!(plain, index.dataset);
    for relative in ["index.json".to_string()]
        .into_iter()
        .chain(sweep.extra_files.values().cloned())
        .chain([sweep.frames_file.clone(), sweep.masks_file.clone()])
    {
        let a = std::fs::read(dirs[0].path().join(&relative)).unwrap();
        let b = std::fs::read(dirs[1].path().join(&relative)).unwrap();
        assert!(a == b, "{relative} differs between two runs");
    }
}

#[test]
fn a_version_1_index_loads_without_gaze() {
    let dir = tempfile::tempdir().unwrap();
    russ_sim::dataset::write_sim_dataset(dir.path(), 1, 1, 2, 1, |_| {}).unwrap();
    let text = std::fs::read_to_string(dir.path().join("index.json")).unwrap();
    let old = text.replace("\"format_version\": 2", "\"format_version\": 1");
    std::fs::write(dir.path().join("index.json"), old).unwrap();
    let index = GazeDatasetIndex::load(dir.path()).unwrap();
    assert_eq!(index.dataset.format_version, 1);
    assert!(index.gaze.is_none());
    let err = SweepRecordings::load(dir.path(), index.sweep(0, 0).unwrap()).unwrap_err();
    assert!(err.to_string().contains("gaze_samples"), "{err}");
}

#[test]
fn intention_follows_the_schedule_half_per_vessel_odd_ones_switch_once() {
    let (sweep, out, recorder) = simulate(4);
    let index = recorder.into_index().unwrap();
    let duration = *sweep.times.last().unwrap();
    for r in 0..4 {
        let schedule = index.schedule(0, 0, r).unwrap();
        assert_eq!(schedule.start_vessel, if r < 2 { 1 } else { 2 });
        let row = &out.intention[r * out.frames..][..out.frames];
        assert_eq!(row[0], schedule.start_vessel);
        let changes: Vec<usize> = (1..out.frames).filter(|&k| row[k] != row[k - 1]).collect();
        if r % 2 == 0 {
            assert!(
                changes.is_empty() && schedule.switch_time_s.is_none(),
                "{r}"
            );
            continue;
        }
        let at = schedule.switch_time_s.unwrap();
        assert!(
            (duration / 3.0..=duration * 2.0 / 3.0).contains(&at),
            "{at}"
        );
        assert_eq!(changes.len(), 1, "recording {r}");
        let k = changes[0];
        assert!(sweep.times[k] >= at && sweep.times[k - 1] < at);
        assert_eq!(row[k], 3 - schedule.start_vessel);
        assert_eq!(schedule.switch_vessel, Some(row[k]));
    }
}

#[test]
fn most_valid_samples_are_near_the_intended_vessel() {
    let (sweep, out, _) = simulate(4);
    let probe = &sweep.probe;
    // Calibration offset (1.2, -0.8) mm, landing points 0.8 mm and noise 1.5 px (defaults).
    let offset = [
        1.2 / probe.lateral_pixel_mm(),
        -0.8 / probe.axial_pixel_mm(),
    ];
    let spread_px = 3.0 * (0.8 / probe.lateral_pixel_mm().min(probe.axial_pixel_mm()) + 1.5);
    for r in 0..4 {
        let (mut near, mut valid, mut frame) = (0, 0, 0);
        for i in 0..out.samples {
            let [t, x, y, ok] = out.sample(r, i);
            while frame + 1 < out.frames && t > sweep.times[frame] {
                frame += 1;
            }
            if ok == 0.0 {
                continue;
            }
            valid += 1;
            let c = sweep.centroid(frame, out.intention[r * out.frames + frame]);
            let d = (x - c[0] - offset[0]).hypot(y - c[1] - offset[1]);
            near += usize::from(d < spread_px);
        }
        assert!(
            valid as f64 > 0.8 * out.samples as f64,
            "recording {r}: {valid} valid"
        );
        // Glances (0.3 / s, 250 ms) and saccades take the rest.
        assert!(
            near as f64 > 0.75 * valid as f64,
            "recording {r}: {near}/{valid} near"
        );
    }
}

#[test]
fn targets_are_the_intention_except_during_glances() {
    let (_, out, _) = simulate(4);
    let same = out
        .target
        .iter()
        .zip(&out.intention)
        .filter(|(t, i)| t == i)
        .count();
    assert!(
        same as f64 > 0.8 * out.target.len() as f64,
        "{same}/{}",
        out.target.len()
    );
    assert!(same < out.target.len(), "no glance in 40 s of gaze");
    assert!(
        out.target.iter().all(|&t| t <= 2),
        "only vessels 1 and 2 are in view"
    );
}

#[test]
fn heatmaps_are_the_service_renderer_and_zero_exactly_without_valid_samples() {
    let (sweep, out, _) = simulate(2);
    let (w, h) = (sweep.probe.width_px as f64, sweep.probe.height_px as f64);
    let mut heatmapper = GazeHeatmapper::new(&HeatmapParams::default()).unwrap();
    let mut expected = vec![0.0f32; 64 * 64];
    let ns = |t: f64| (t * 1e9).round() as i64;
    let (mut empty_frames, mut points) = (0, Vec::new());
    for r in 0..2 {
        let mut i = 0;
        for k in 0..out.frames {
            // Frame k's interval: (t[k-1], t[k]], the first frame only t = 0.
            points.clear();
            while i < out.samples && ns(out.sample(r, i)[0]) <= ns(sweep.times[k]) {
                let [_, x, y, ok] = out.sample(r, i);
                let on_image = (0.0..w).contains(&x) && (0.0..h).contains(&y);
                if ok == 1.0 && on_image {
                    points.push([(x * 64.0 / w) as f32, (y * 64.0 / h) as f32]);
                }
                i += 1;
            }
            heatmapper.render(&points, &mut expected).unwrap();
            let stored = out.heatmap(r, k);
            let as_u8: Vec<u8> = expected
                .iter()
                .map(|&v| (v * 255.0).round() as u8)
                .collect();
            assert_eq!(stored, &as_u8[..], "recording {r} frame {k}");
            assert_eq!(stored.iter().all(|&v| v == 0), points.is_empty());
            if points.is_empty() {
                empty_frames += 1;
                assert_eq!(out.target[r * out.frames + k], 0);
            } else {
                assert_eq!(stored.iter().max(), Some(&255));
            }
        }
    }
    // Blinks (0.25 / s, 150 ms) empty some 33 ms intervals.
    assert!(empty_frames > 0);
}

#[test]
fn same_seed_same_recordings_and_bad_sizes_are_refused() {
    let (_, a, _) = simulate(2);
    let (_, b, _) = simulate(2);
    // NaN (invalid samples) is not equal to itself: compare the bits.
    let bits = |r: &SweepRecordings| {
        r.gaze_samples
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    assert!(a.heatmaps == b.heatmaps && a.intention == b.intention && a.target == b.target);
    let first = &a.gaze_samples[..a.samples * 4];
    let second = &a.gaze_samples[a.samples * 4..];
    assert!(
        first
            .iter()
            .zip(second)
            .any(|(x, y)| x.to_bits() != y.to_bits())
    );
    let err = GazeRecorder::new(&params(2, 0), 1).unwrap_err();
    assert!(err.to_string().contains("heatmap size"), "{err}");
}

#[test]
fn a_population_draws_each_recordings_habits_keeps_the_schedules_and_records_the_habits() {
    let sweep = SyntheticSweep::new();
    let rendered = sweep.rendered(Path::new("."));
    let mut single = GazeRecorder::new(&params(4, 64), 5).unwrap();
    let one_operator = single.simulate(&rendered).unwrap();
    let mut population = GazeRecorder::new(
        &RecordingParams {
            population: Some(OperatorPopulation::default()),
            ..params(4, 64)
        },
        5,
    )
    .unwrap();
    let drawn = population.simulate(&rendered).unwrap();
    let (single_index, index) = (
        single.into_index().unwrap(),
        population.into_index().unwrap(),
    );
    let habits: Vec<OperatorHabits> = index
        .recordings
        .iter()
        .map(|r| r.habits.expect("population recordings record their habits"))
        .collect();
    assert!(habits.windows(2).all(|w| w[0] != w[1]), "{habits:?}");
    for (r, habits) in habits.iter().enumerate() {
        let schedule = index.schedule(0, 0, r).unwrap();
        let without_habits = RecordingSchedule {
            habits: None,
            ..*schedule
        };
        assert_eq!(single_index.schedule(0, 0, r), Some(&without_habits));
        // The recording is that operator's: simulating it alone gives the same heatmaps.
        let mut alone = GazeRecorder::new(
            &RecordingParams {
                operator: habits.apply(&OperatorParams::default()),
                ..params(4, 64)
            },
            5,
        )
        .unwrap();
        let made = alone.simulate(&rendered).unwrap();
        let frame = made.frames * 64 * 64;
        assert_eq!(
            made.heatmaps[r * frame..][..frame],
            drawn.heatmaps[r * frame..][..frame],
            "recording {r}"
        );
        assert_eq!(
            alone.into_index().unwrap().schedule(0, 0, r),
            Some(&without_habits)
        );
    }
    assert_eq!(one_operator.intention, drawn.intention);
    assert_ne!(one_operator.heatmaps, drawn.heatmaps);
    let json = serde_json::to_string(&index).unwrap();
    assert!(json.contains("\"habits\""));
    assert!(
        !serde_json::to_string(&single_index)
            .unwrap()
            .contains("habits")
    );
}
