//! A file that is not an ONNX Runtime library is refused with an error naming it, and a failed
//! initialisation can be retried with the right library. Its own test binary: the first
//! successful initialisation fixes the process's runtime.

mod common;

use common::runtime_with;
use russ_infer::{InferError, InferParams, LibrarySource, Runtime};

#[test]
fn a_non_library_is_refused_and_init_can_be_retried() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("libonnxruntime.so.1.31.1");
    std::fs::write(&fake, b"not a shared library").unwrap();
    let params = InferParams {
        onnxruntime_library: Some(fake.clone()),
        ..InferParams::default()
    };
    let err = Runtime::init(&params).unwrap_err();
    match &err {
        InferError::LibraryUnusable {
            path,
            source_of_path,
            ..
        } => {
            assert_eq!(path, &fake);
            assert_eq!(*source_of_path, LibrarySource::Config);
        }
        other => panic!("expected LibraryUnusable, got {other}"),
    }
    assert!(err.to_string().contains("scripts/onnxruntime.sh"), "{err}");

    let runtime = runtime_with(&InferParams::default());
    assert!(runtime.library().is_file());
    assert_eq!(runtime.intra_threads(), 2);
}
