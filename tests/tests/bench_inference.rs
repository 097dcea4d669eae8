//! A short run of `russ bench inference`: the lite models with one intra-op thread and a few
//! runs. It checks that both files are written, that the JSON has a row per combination asked
//! for with ordered, finite, positive percentiles, and that the table names the machine; and
//! that a manifest naming a missing model file fails with an error naming that file. No time
//! is asserted.

use russ_tests::{Peer, bin};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn bench_inference(out: &Path) -> Command {
    let root = root();
    let mut cmd = Command::new(bin("russ"));
    cmd.current_dir(&root)
        .args(["bench", "inference", "--runs", "5", "--warmup", "1"])
        .args(["--threads", "1", "--variants", "lite"])
        .arg("--config")
        .arg(root.join("config/sim.toml"))
        .arg("--out")
        .arg(out);
    cmd
}

#[test]
fn bench_inference_measures_each_combination_and_writes_its_tables() {
    let out = tempfile::tempdir().unwrap();
    let mut bench = Peer::spawn(bench_inference(out.path()));
    let status = bench
        .wait_exit(Duration::from_secs(300))
        .expect("the benchmark ends");
    assert!(status.success(), "russ bench inference failed: {status}");

    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("inference.json")).unwrap()).unwrap();
    let cuda = json["cuda"]["available"].as_bool().unwrap();
    let providers: &[&str] = if cuda { &["cpu", "cuda"] } else { &["cpu"] };
    let rows = json["rows"].as_array().unwrap();
    // Per provider (one thread count, one variant): estimator, segmenter, both per frame.
    assert_eq!(rows.len(), providers.len() * 3, "{rows:?}");
    for provider in providers {
        for stage in ["estimator", "segmenter", "estimator+segmenter"] {
            assert!(
                rows.iter().any(|r| r["provider"] == *provider
                    && r["stage"] == stage
                    && r["variant"] == "lite"
                    && r["threads"] == 1),
                "no {provider} {stage} row: {rows:?}"
            );
        }
    }
    for row in rows {
        let ms = |key: &str| row[key].as_f64().unwrap_or(f64::NAN);
        let (p50, p99, max) = (ms("p50_ms"), ms("p99_ms"), ms("max_ms"));
        assert!(
            p50.is_finite() && p50 > 0.0 && p50 <= p99 && p99 <= max && max.is_finite(),
            "{row}"
        );
        let runs = row["runs"].as_u64().unwrap();
        assert!((1..=5).contains(&runs), "{row}");
    }
    let markdown = std::fs::read_to_string(out.path().join("inference.md")).unwrap();
    let cpu = json["machine"]["cpu"].as_str().unwrap();
    assert!(markdown.contains("Machine: "), "{markdown}");
    assert!(markdown.contains(cpu), "{markdown}");
    assert!(
        markdown.contains("| lite | estimator+segmenter |"),
        "{markdown}"
    );
    if !cuda {
        assert!(markdown.contains("CUDA: not available"), "{markdown}");
    }
}

#[test]
fn bench_inference_names_a_missing_model_file() {
    let out = tempfile::tempdir().unwrap();
    let models = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(root().join("models/manifest.toml")).unwrap();
    // The shipped estimator-lite entry, renamed, pointing at a file that is not there.
    let start = shipped
        .find("[[model]]\nname = \"estimator-lite\"")
        .unwrap();
    let end = shipped[start + 1..]
        .find("[[model]]")
        .map_or(shipped.len(), |i| start + 1 + i);
    let entry = shipped[start..end]
        .replace("name = \"estimator-lite\"", "name = \"estimator-gone\"")
        .replace("estimator-lite.onnx", "estimator-gone.onnx");
    std::fs::write(models.path().join("manifest.toml"), entry).unwrap();
    let output = bench_inference(out.path())
        .arg("--models")
        .arg(models.path())
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("estimator-gone.onnx") && stderr.contains("cannot read file"),
        "{stderr}"
    );
    assert!(!out.path().join("inference.json").exists());
}
