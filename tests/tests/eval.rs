//! `russ eval seg` and `russ eval estimator` end to end, as processes, on a tiny generated
//! dataset (one volunteer, one sweep, a few frames, two gaze recordings) and a tiny fake real
//! split (five PNG frames, of which the fifth validates). Needs ONNX Runtime:
//! `export RUSS_ORT_LIB=$(bash scripts/onnxruntime.sh)`.

use russ_sim::image::{GrayImage, write_png_gray};
use russ_tests::bin;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn manifest() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/manifest.toml")
}

fn russ(args: &[&str]) -> String {
    let out = Command::new(bin("russ"))
        .args(args)
        .output()
        .expect("russ runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "russ {args:?} failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// A 64x64 grey frame with a dark disc (the "vessel") and its label PNG (2 inside the disc).
fn write_real_frame(root: &Path, id: usize) {
    let (side, cx, cy, r) = (64usize, 20.0 + id as f32 * 4.0, 30.0, 8.0);
    let inside = |i: usize| {
        let (x, y) = ((i % side) as f32 + 0.5, (i / side) as f32 + 0.5);
        (x - cx).powi(2) + (y - cy).powi(2) <= r * r
    };
    let image = GrayImage {
        width: side,
        height: side,
        pixels: (0..side * side)
            .map(|i| {
                if inside(i) {
                    10
                } else {
                    120 + (i * 7 % 50) as u8
                }
            })
            .collect(),
    };
    let labels = GrayImage {
        pixels: (0..side * side)
            .map(|i| if inside(i) { 2 } else { 1 })
            .collect(),
        ..image.clone()
    };
    let name = format!("{id:04}.png");
    write_png_gray(&root.join("images").join(&name), &image).unwrap();
    write_png_gray(&root.join("masks").join(&name), &labels).unwrap();
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `russ eval estimator --data DATA --manifest MANIFEST --out OUT EXTRA...`: its estimator.json.
fn eval_estimator(data: &str, manifest: &str, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["eval", "estimator", "--data", data, "--manifest", manifest];
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(extra);
    russ(&args);
    read_json(&out.join("estimator.json"))
}

#[test]
fn eval_seg_and_estimator_write_their_tables() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("sim");
    let real = dir.path().join("real");
    let out = dir.path().join("out");
    let data_s = data.to_str().unwrap();
    let out_s = out.to_str().unwrap();
    let manifest = manifest();
    let manifest_s = manifest.to_str().unwrap();
    russ(&[
        "dataset",
        "sim",
        "--volunteers",
        "1",
        "--sweeps-per-volunteer",
        "1",
        "--frames-per-sweep",
        "10",
        "--gaze-recordings",
        "2",
        "--seed",
        "5",
        "--out",
        data_s,
    ]);
    for sub in ["images", "masks"] {
        std::fs::create_dir_all(real.join(sub)).unwrap();
    }
    for id in 0..5 {
        write_real_frame(&real, id);
    }

    let md = russ(&[
        "eval",
        "seg",
        "--data",
        data_s,
        "--real",
        real.to_str().unwrap(),
        "--manifest",
        manifest_s,
        "--frame-stride",
        "2",
        "--out",
        out_s,
    ]);
    let dice = read_json(&out.join("dice.json"));
    assert_eq!(dice["format"], "russ-eval-dice");
    assert_eq!(
        dice["run"]["sim"]["holdout_volunteers"],
        serde_json::json!([0])
    );
    assert_eq!(
        dice["run"]["real"]["frames"], 1,
        "one of five frames validates"
    );
    assert_eq!(dice["run"]["real"]["instances"], 1);
    let rows = dice["rows"].as_array().unwrap();
    let ids: Vec<&str> = rows.iter().map(|r| r["row"].as_str().unwrap()).collect();
    assert_eq!(
        ids,
        [
            "unet_baseline",
            "pseudo",
            "raw_gaze",
            "estimated_learned",
            "estimated_heuristic",
            "zero"
        ]
    );
    let cell = |row: usize, column: &str| &rows[row]["cells"][column];
    for (row, column) in [
        (0, "sim_all"),
        (1, "sim_all"),
        (1, "real"),
        (0, "real"),
        (5, "sim_all"),
        (5, "real"),
    ] {
        let c = cell(row, column);
        let (mean, std, n) = (c["mean"].as_f64(), c["std"].as_f64(), c["n"].as_u64());
        assert!(
            mean.is_some_and(|m| (0.0..=1.0).contains(&m))
                && std.is_some_and(|s| s >= 0.0)
                && n > Some(0),
            "row {} {column}: {c}",
            ids[row]
        );
    }
    // Every scored frame's intended vessel is a sample of each gaze row; none on the real split.
    for (row, id) in ids.iter().enumerate().take(5).skip(2) {
        assert!(cell(row, "sim_all")["n"].as_u64() > Some(0), "{id}");
        assert!(cell(row, "real").is_null(), "{id}");
    }
    // Superficial + deep = all for the class rows; the zero row has no class cells.
    for (row, id) in ids.iter().enumerate().take(5) {
        let n = |c: &str| cell(row, c)["n"].as_u64().unwrap_or(0);
        assert_eq!(n("sim_superficial") + n("sim_deep"), n("sim_all"), "{id}");
    }
    assert!(cell(5, "sim_deep").is_null());
    assert_eq!(md, std::fs::read_to_string(out.join("dice.md")).unwrap());
    for label in [
        "U-Net baseline",
        "pseudo heatmap",
        "raw gaze heatmap",
        "learned estimator",
        "dwell-time heuristic",
        "zero heatmap",
        "n/a (no gaze on real images)",
    ] {
        assert!(md.contains(label), "dice.md lacks {label}:\n{md}");
    }
    // dice_samples.csv holds every simulated sample behind the table: per row and column, as
    // many as the table counts, with the table's mean, and each where it was scored.
    let csv = std::fs::read_to_string(out.join("dice_samples.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("row,sweep,recording,frame,vessel,column,dice")
    );
    let mut sums: std::collections::BTreeMap<(String, String), (u64, f64)> = Default::default();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 7, "{line}");
        let (row, sweep, recording, frame, vessel, column) = (f[0], f[1], f[2], f[3], f[4], f[5]);
        assert_eq!(sweep, "v000/s00", "{line}");
        let gaze_row = ["raw_gaze", "estimated_learned", "estimated_heuristic"].contains(&row);
        assert_eq!(
            recording.parse::<u64>().is_ok(),
            gaze_row,
            "a recording exactly on the gaze rows: {line}"
        );
        assert_eq!(
            frame.parse::<u64>().unwrap() % 2,
            0,
            "--frame-stride 2: {line}"
        );
        let expected_column = match vessel {
            "" => "all",
            "2" => "deep",
            _ => "superficial",
        };
        assert_eq!(column, expected_column, "{line}");
        assert_eq!(vessel.is_empty(), row == "zero", "{line}");
        let dice: f64 = f[6].parse().unwrap();
        assert!((0.0..=1.0).contains(&dice), "{line}");
        let counted: &[&str] = if column == "all" {
            &["all"]
        } else {
            &[column, "all"]
        };
        for c in counted {
            let e = sums.entry((row.to_string(), c.to_string())).or_default();
            e.0 += 1;
            e.1 += dice;
        }
    }
    for (row, id) in ids.iter().enumerate() {
        for (column, key) in [
            ("superficial", "sim_superficial"),
            ("deep", "sim_deep"),
            ("all", "sim_all"),
        ] {
            let c = cell(row, key);
            let got = sums.get(&(id.to_string(), column.to_string()));
            match c["n"].as_u64() {
                None => assert!(got.is_none(), "{id} {column}: samples without a cell"),
                Some(n) => {
                    let &(count, sum) = got.unwrap_or_else(|| panic!("{id} {column}: none"));
                    assert_eq!(count, n, "{id} {column}");
                    let mean = c["mean"].as_f64().unwrap();
                    assert!((sum / count as f64 - mean).abs() < 1e-5, "{id} {column}");
                }
            }
        }
    }

    let est = eval_estimator(data_s, manifest_s, &out, &[]);
    assert_eq!(est["format"], "russ-eval-estimator");
    let sources = est["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 3);
    for s in sources {
        let frames = s["frames_with_intention"].as_u64().unwrap();
        assert!(frames > 0, "{s}");
        assert!(s["frames_on_intention"].as_u64().unwrap() <= frames, "{s}");
        let count = |key: &str| s[key].as_u64().unwrap_or_else(|| panic!("no {key} in {s}"));
        assert!(count("false_switches") <= count("glances"), "{s}");
        assert!(count("followed") <= count("switches"), "{s}");
        // Each false switch and each switch is named by a replayed recording and frame.
        let recordings = est["run"]["sim"]["recordings"].as_array().unwrap();
        let named = |key: &str| {
            let events = s[key]
                .as_array()
                .unwrap_or_else(|| panic!("no {key} in {s}"));
            for e in events {
                assert!(recordings.contains(&e["recording"]), "{key}: {e}");
                assert!(e["frame"].as_u64().is_some(), "{key}: {e}");
            }
            events.len() as u64
        };
        assert_eq!(
            named("false_switch_glances"),
            count("false_switches"),
            "{s}"
        );
        assert_eq!(named("switch_latencies"), count("switches"), "{s}");
        let latencies = s["switch_latencies"].as_array().unwrap();
        let timed = latencies
            .iter()
            .filter(|e| e["latency_ms"].is_f64())
            .count();
        assert_eq!(timed as u64, count("followed"), "{s}");
    }
    let md = std::fs::read_to_string(out.join("estimator.md")).unwrap();
    assert!(
        md.contains("false switches / glances") && md.contains("learned estimator"),
        "{md}"
    );

    // estimator_frames.csv holds the frames each source's agreement was counted from.
    let csv = std::fs::read_to_string(out.join("estimator_frames.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        [
            "recording",
            "frame",
            "intended",
            "intended_visible",
            "looked_at",
            "raw_gaze",
            "heuristic",
            "learned",
            "drift_x_px",
            "drift_y_px",
            "true_x_px",
            "true_y_px"
        ]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let recordings = est["run"]["sim"]["recordings"].as_array().unwrap();
    for r in recordings {
        assert!(rows.iter().any(|row| row[0] == r), "no frame of {r}");
    }
    for s in sources {
        let column = header.iter().position(|&h| h == s["source"]).unwrap();
        let counted = rows.iter().filter(|row| row[3] == "1");
        let on = counted.clone().filter(|row| row[column] == row[2]).count();
        assert_eq!(
            counted.count() as u64,
            s["frames_with_intention"].as_u64().unwrap(),
            "{s}"
        );
        assert_eq!(on as u64, s["frames_on_intention"].as_u64().unwrap(), "{s}");
    }
}

#[test]
fn eval_refuses_missing_inputs_and_a_version_1_dataset_for_the_estimator() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let manifest = manifest();
    let run = |args: &[&str]| {
        Command::new(bin("russ"))
            .args(args)
            .args([
                "--manifest",
                manifest.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap()
    };
    let no_input = run(&["eval", "seg"]);
    assert!(!no_input.status.success());
    assert!(String::from_utf8_lossy(&no_input.stderr).contains("--data"));
    let data = dir.path().join("v1");
    russ(&[
        "dataset",
        "sim",
        "--volunteers",
        "1",
        "--sweeps-per-volunteer",
        "1",
        "--frames-per-sweep",
        "2",
        "--gaze-recordings",
        "0",
        "--seed",
        "1",
        "--out",
        data.to_str().unwrap(),
    ]);
    let no_gaze = run(&["eval", "estimator", "--data", data.to_str().unwrap()]);
    assert!(!no_gaze.status.success());
    let err = String::from_utf8_lossy(&no_gaze.stderr);
    assert!(err.contains("no gaze recordings"), "{err}");
    let bad_volunteer = run(&[
        "eval",
        "seg",
        "--data",
        data.to_str().unwrap(),
        "--holdout-volunteers",
        "3",
    ]);
    let err = String::from_utf8_lossy(&bad_volunteer.stderr);
    assert!(err.contains("volunteer 3 is not in the dataset"), "{err}");
}

/// `russ dataset sim` of one sweep per volunteer with `recordings` gaze recordings each.
fn gaze_dataset(out: &str, args: &[&str], recordings: &str, seed: &str) {
    let mut all = vec!["dataset", "sim", "--sweeps-per-volunteer", "1"];
    all.extend(args);
    all.extend([
        "--gaze-recordings",
        recordings,
        "--seed",
        seed,
        "--out",
        out,
    ]);
    russ(&all);
}

/// A dataset of one volunteer with one sweep of 60 frames and `recordings` gaze recordings, in
/// `dir/sim`; its path.
fn short_gaze_dataset(dir: &Path, recordings: &str, seed: &str) -> String {
    let data = dir.join("sim").to_str().unwrap().to_string();
    gaze_dataset(
        &data,
        &["--volunteers", "1", "--frames-per-sweep", "60"],
        recordings,
        seed,
    );
    data
}

/// Runs `russ ARGS --manifest MANIFEST --out OUT`, which must fail; its stderr.
fn refusal(args: &[&str], manifest: &str, out: &Path) -> String {
    let run = Command::new(bin("russ"))
        .args(args)
        .args(["--manifest", manifest, "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(!run.status.success(), "{args:?} was not refused");
    String::from_utf8_lossy(&run.stderr).into_owned()
}

/// `--operator-profile training` simulates the gaze anew from the stored masks and frame times
/// with the dataset's own operator: it must reproduce the stored recordings exactly, so the
/// follow statistics are the same; another profile's operator glances otherwise.
#[test]
fn eval_estimator_with_the_training_profile_replays_the_stored_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let data = short_gaze_dataset(dir.path(), "2", "3");
    let data_s = data.as_str();
    let manifest = manifest();
    let manifest_s = manifest.to_str().unwrap();
    let sources = |profile: Option<&str>| {
        let out = dir.path().join(profile.unwrap_or("stored"));
        let extra = profile.map(|p| ["--operator-profile", p]);
        let json = eval_estimator(
            data_s,
            manifest_s,
            &out,
            extra.as_ref().map_or(&[], |e| &e[..]),
        );
        assert_eq!(
            json["run"]["sim"]["operator_profile"],
            profile.unwrap_or("the dataset's recordings")
        );
        json["sources"].clone()
    };
    let stored = sources(None);
    assert!(stored[0]["glances"].as_u64().is_some(), "{stored}");
    assert_eq!(sources(Some("training")), stored);
    let long = sources(Some("long-glances"));
    let glances = |s: &Value| s[0]["glances"].as_u64().unwrap();
    assert_ne!(glances(&long), glances(&stored), "{long}\n{stored}");

    let err = refusal(
        &[
            "eval",
            "estimator",
            "--data",
            data_s,
            "--operator-profile",
            "sleepy",
        ],
        manifest_s,
        &dir.path().join("bad"),
    );
    assert!(err.contains("no operator profile `sleepy`"), "{err}");
}

/// `--contact-s` replays the recording's first frames before it, unscored: the same frames are
/// scored as without it, the report says so, and a negative duration is refused by name.
#[test]
fn eval_estimator_scores_the_same_frames_after_a_contact_phase_and_says_it_had_one() {
    let dir = tempfile::tempdir().unwrap();
    let data = short_gaze_dataset(dir.path(), "1", "5");
    let data_s = data.as_str();
    let manifest = manifest();
    let manifest_s = manifest.to_str().unwrap();
    let run = |name: &str, extra: &[&str]| {
        eval_estimator(data_s, manifest_s, &dir.path().join(name), extra)
    };
    let cold = run("cold", &[]);
    let warm = run("warm", &["--contact-s", "1"]);
    assert_eq!(cold["run"]["sim"]["contact_s"], 0.0);
    assert_eq!(warm["run"]["sim"]["contact_s"], 1.0);
    for (c, w) in cold["sources"]
        .as_array()
        .unwrap()
        .iter()
        .zip(warm["sources"].as_array().unwrap())
    {
        assert_eq!(c["source"], w["source"]);
        let frames = c["frames_with_intention"].as_u64().unwrap();
        assert!(frames > 0, "{c}");
        assert_eq!(w["frames_with_intention"].as_u64(), Some(frames), "{w}");
        assert_eq!(w["glances"], c["glances"], "{w}\n{c}");
    }
    let md = std::fs::read_to_string(dir.path().join("warm/estimator.md")).unwrap();
    assert!(md.contains("after a contact phase of 1 s"), "{md}");

    let err = refusal(
        &["eval", "estimator", "--data", data_s, "--contact-s=-1"],
        manifest_s,
        &dir.path().join("bad"),
    );
    assert!(
        err.contains("--contact-s -1: expected seconds in [0, 60]"),
        "{err}"
    );
}

/// `--drift-correction` picks how the replay takes the calibration offset off the gaze, and
/// the report says which; an unknown mode is refused by name.
#[test]
fn eval_estimator_says_which_drift_correction_it_replayed() {
    let dir = tempfile::tempdir().unwrap();
    let data = short_gaze_dataset(dir.path(), "1", "7");
    let data_s = data.as_str();
    let manifest = manifest();
    let manifest_s = manifest.to_str().unwrap();
    for (mode, said) in [
        ("online", "on (a vessel map every"),
        (
            "known",
            "known (each recording's gaze moved by its operator's true",
        ),
        ("off", "off"),
    ] {
        let json = eval_estimator(
            data_s,
            manifest_s,
            &dir.path().join(mode),
            &["--drift-correction", mode],
        );
        let replayed = json["run"]["sim"]["drift_correction"].as_str().unwrap();
        assert!(replayed.starts_with(said), "{mode}: {replayed}");
        let learned = json["sources"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["source"] == "learned")
            .unwrap_or_else(|| panic!("{mode}: no learned source in {json}"));
        assert!(
            learned["frames_with_intention"].as_u64().unwrap() > 0,
            "{mode}: {learned}"
        );
        // Every frame's correction in force against the operator's offset: the default
        // operator's 1.2, -0.8 mm over a 38 x 40 mm image, 64 px history.
        let csv =
            std::fs::read_to_string(dir.path().join(mode).join("estimator_frames.csv")).unwrap();
        let truth = [1.2 / 38.0 * 64.0, -0.8 / 40.0 * 64.0];
        let mut corrected = 0;
        for line in csv.lines().skip(1) {
            let v: Vec<f64> = line
                .split(',')
                .rev()
                .take(4)
                .map(|x| x.parse().unwrap())
                .collect();
            let (drift, true_px) = ([v[3], v[2]], [v[1], v[0]]);
            for k in 0..2 {
                assert!((true_px[k] - truth[k]).abs() < 2e-3, "{mode}: {line}");
            }
            match mode {
                "known" => assert_eq!(drift, true_px, "{mode}: {line}"),
                "off" => assert_eq!(drift, [0.0, 0.0], "{mode}: {line}"),
                _ => {}
            }
            corrected += usize::from(drift != [0.0, 0.0]);
        }
        let error = &json["drift_correction_error"];
        assert_eq!(
            error["corrected_frames"].as_u64(),
            Some(corrected as u64),
            "{error}"
        );
        assert_eq!(
            error["frames"].as_u64(),
            Some(csv.lines().count() as u64 - 1),
            "{error}"
        );
        if mode == "known" {
            assert!(error["error_median_px"].as_f64().unwrap() < 1e-3, "{error}");
        }
    }
    let err = refusal(
        &[
            "eval",
            "estimator",
            "--data",
            data_s,
            "--drift-correction",
            "oracle",
        ],
        manifest_s,
        &dir.path().join("bad"),
    );
    assert!(
        err.contains("'oracle' for '--drift-correction")
            && err.contains("possible values: online, known, off"),
        "{err}"
    );
}

/// What models/README.md's tables claim of the shipped estimator-lite, on a held-out volunteer
/// of a dataset generated here (seed 2031, never trained on): with its attention the segmenter
/// scores a higher Dice than with the raw gaze heatmap, and it follows fewer glances.
#[test]
fn the_shipped_learned_estimator_beats_raw_gaze_on_a_held_out_volunteer() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("sim");
    let data_s = data.to_str().unwrap();
    let out = dir.path().join("out");
    let out_s = out.to_str().unwrap();
    let manifest = manifest();
    let manifest_s = manifest.to_str().unwrap();
    gaze_dataset(data_s, &["--volunteers", "2", "--fps", "30"], "4", "2031");
    russ(&[
        "eval",
        "seg",
        "--data",
        data_s,
        "--manifest",
        manifest_s,
        "--frame-stride",
        "3",
        "--out",
        out_s,
    ]);
    let dice = read_json(&out.join("dice.json"));
    assert_eq!(
        dice["run"]["sim"]["holdout_volunteers"],
        serde_json::json!([1])
    );
    let mean = |row: &str| {
        let rows = dice["rows"].as_array().expect("rows");
        let found = rows
            .iter()
            .find(|r| r["row"] == row)
            .unwrap_or_else(|| panic!("no row {row} in {dice}"));
        let cell = &found["cells"]["sim_all"];
        assert!(cell["n"].as_u64() > Some(100), "{row}: {cell}");
        cell["mean"]
            .as_f64()
            .unwrap_or_else(|| panic!("{row}: no mean in {cell}"))
    };
    let (learned, raw) = (mean("estimated_learned"), mean("raw_gaze"));
    assert!(learned > raw, "Dice: learned {learned} vs raw gaze {raw}");

    let est = eval_estimator(data_s, manifest_s, &out, &[]);
    let source = |label: &str| {
        let sources = est["sources"].as_array().expect("sources");
        sources
            .iter()
            .find(|s| s["source"] == label)
            .unwrap_or_else(|| panic!("no source {label} in {est}"))
            .clone()
    };
    let count = |s: &Value, key: &str| s[key].as_u64().unwrap_or_else(|| panic!("no {key} in {s}"));
    let (learned, raw) = (source("learned"), source("raw_gaze"));
    assert!(count(&raw, "glances") >= 5, "{raw}");
    assert_eq!(count(&raw, "glances"), count(&learned, "glances"));
    assert!(
        count(&learned, "false_switches") < count(&raw, "false_switches"),
        "false switches: learned {learned} vs raw gaze {raw}"
    );
}
