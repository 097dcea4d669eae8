//! A manifest that does not match its model is refused with an error naming the model and the
//! mismatch. Each case edits the real manifest's entry for `estimator-lite` in a temp folder.

mod common;

use common::{models_dir, runtime_with};
use russ_infer::runtime::resolve_library;
use russ_infer::{Direction, InferError, InferParams, LibrarySource, Manifest, Model};
use std::path::Path;

const MODEL: &str = "estimator-lite";

/// Writes the real manifest with `edit` applied into a temp folder, with the model file copied
/// beside it when `copy_model`, and loads `MODEL` from it.
fn load_edited(edit: impl Fn(&str) -> String, copy_model: bool) -> Result<Model, InferError> {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(models_dir().join("manifest.toml")).unwrap();
    let edited = edit(&text);
    assert_ne!(edited, text, "the edit changed nothing");
    let manifest_path = dir.path().join("manifest.toml");
    std::fs::write(&manifest_path, edited).unwrap();
    if copy_model {
        let file = format!("{MODEL}.onnx");
        std::fs::copy(models_dir().join(&file), dir.path().join(&file)).unwrap();
    }
    let runtime = runtime_with(&InferParams::default());
    let manifest = Manifest::load(&manifest_path)?;
    Model::load(&runtime, &manifest, MODEL)
}

/// The text of `MODEL`'s entry in `manifest` (from its `[[model]]` line to the next one).
fn entry_span(manifest: &str) -> std::ops::Range<usize> {
    let start = manifest
        .find(&format!("name = \"{MODEL}\""))
        .expect("entry in manifest");
    let start = manifest[..start].rfind("[[model]]").unwrap();
    let end = manifest[start + 1..]
        .find("[[model]]")
        .map_or(manifest.len(), |e| start + 1 + e);
    start..end
}

/// Replaces the first `from` inside `MODEL`'s entry by `to`.
fn in_entry(from: &'static str, to: &'static str) -> impl Fn(&str) -> String {
    move |manifest| {
        let span = entry_span(manifest);
        let entry = manifest[span.clone()].replacen(from, to, 1);
        format!(
            "{}{}{}",
            &manifest[..span.start],
            entry,
            &manifest[span.end..]
        )
    }
}

#[test]
fn the_unedited_entry_loads() {
    load_edited(in_entry("notes = \"", "notes = \"copy: "), true).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn unknown_key_is_a_parse_error_naming_it() {
    let err =
        load_edited(in_entry("trained = ", "colour = \"red\"\ntrained = "), true).unwrap_err();
    assert!(matches!(err, InferError::ManifestParse { .. }), "{err}");
    assert!(err.to_string().contains("colour"), "{err}");
}

#[test]
fn wrong_sha256_is_a_checksum_mismatch() {
    let err = load_edited(
        |m| {
            let span = entry_span(m);
            let at = span.start + m[span].find("sha256 = \"").unwrap() + "sha256 = \"".len();
            format!("{}{}{}", &m[..at], "0".repeat(64), &m[at + 64..])
        },
        true,
    )
    .unwrap_err();
    match &err {
        InferError::ChecksumMismatch {
            model,
            expected,
            actual,
            ..
        } => {
            assert_eq!(model, MODEL);
            assert_eq!(expected, &"0".repeat(64));
            assert_ne!(actual, expected);
        }
        other => panic!("expected ChecksumMismatch, got {other}"),
    }
}

#[test]
fn wrong_input_name_is_a_name_mismatch() {
    let err =
        load_edited(in_entry("name = \"gaze_history\"", "name = \"gaze\""), true).unwrap_err();
    match &err {
        InferError::TensorNameMismatch {
            model,
            direction,
            index,
            manifest,
            onnx,
        } => {
            assert_eq!(
                (model.as_str(), *direction, *index),
                (MODEL, Direction::Input, 0)
            );
            assert_eq!((manifest.as_str(), onnx.as_str()), ("gaze", "gaze_history"));
        }
        other => panic!("expected TensorNameMismatch, got {other}"),
    }
}

#[test]
fn wrong_shape_is_a_shape_mismatch() {
    let err = load_edited(
        in_entry("shape = [1, 1, 64, 64, 64]", "shape = [1, 1, 32, 64, 64]"),
        true,
    )
    .unwrap_err();
    match &err {
        InferError::TensorShapeMismatch {
            model,
            tensor,
            manifest,
            onnx,
            ..
        } => {
            assert_eq!((model.as_str(), tensor.as_str()), (MODEL, "gaze_history"));
            assert_eq!(manifest, &[1, 1, 32, 64, 64]);
            assert_eq!(onnx, &[1, 1, 64, 64, 64]);
        }
        other => panic!("expected TensorShapeMismatch, got {other}"),
    }
}

#[test]
fn missing_file_names_model_and_path() {
    let err = load_edited(in_entry("notes = \"", "notes = \"moved: "), false).unwrap_err();
    match &err {
        InferError::ModelFileMissing { model, path, .. } => {
            assert_eq!(model, MODEL);
            assert!(
                path.ends_with(format!("{MODEL}.onnx")),
                "{}",
                path.display()
            );
        }
        other => panic!("expected ModelFileMissing, got {other}"),
    }
}

#[test]
fn wrong_buffers_are_refused_before_running() {
    let mut model = load_edited(in_entry("notes = \"", "notes = \"copy: "), true).unwrap();
    let history = vec![0.0_f32; 64 * 64 * 64];
    let short = vec![0.0_f32; 10];
    let mut attention = vec![0.0_f32; 64 * 64];
    let err = model
        .run(&[&history, &short], &mut [&mut attention])
        .unwrap_err();
    assert!(
        matches!(&err, InferError::BufferLengthMismatch { tensor, got: 10, expected: 262144, .. } if tensor == "mask_history"),
        "{err}"
    );
    let err = model.run(&[&history], &mut [&mut attention]).unwrap_err();
    assert!(
        matches!(
            err,
            InferError::BufferCountMismatch {
                expected: 2,
                got: 1,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn missing_library_says_how_to_get_it() {
    let err =
        resolve_library(Some(Path::new("/nonexistent/libonnxruntime.so.1.31.1"))).unwrap_err();
    assert!(
        matches!(
            err,
            InferError::LibraryNotFound {
                source_of_path: LibrarySource::Config,
                ..
            }
        ),
        "{err}"
    );
    let message = err.to_string();
    assert!(
        message.contains("/nonexistent/libonnxruntime.so.1.31.1"),
        "{message}"
    );
    assert!(message.contains("scripts/onnxruntime.sh"), "{message}");
}
