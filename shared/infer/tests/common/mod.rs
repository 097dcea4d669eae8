//! Helpers shared by the integration tests.

// Each test binary compiles this module and uses a subset of it.
#![allow(dead_code)]

use russ_infer::{InferParams, Manifest, Runtime};
use std::path::PathBuf;

/// `models/` of the workspace.
pub fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

pub fn manifest() -> Manifest {
    Manifest::load(models_dir().join("manifest.toml")).unwrap_or_else(|e| panic!("{e}"))
}

/// The process's runtime with `params`. Fails the test, never skips it, when ONNX Runtime is
/// missing: the error says to run scripts/onnxruntime.sh and set RUSS_ORT_LIB.
pub fn runtime_with(params: &InferParams) -> Runtime {
    Runtime::init(params).unwrap_or_else(|e| panic!("{e}"))
}
