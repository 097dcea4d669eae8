//! Typed errors of russ-infer. Every variant names what it is about (the library path, the
//! manifest, the model, the tensor) so a service can print it as is.

use std::fmt;
use std::path::PathBuf;

/// Where the ONNX Runtime library path came from, in resolution order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LibrarySource {
    /// `infer.onnxruntime_library` in the config.
    Config,
    /// The `RUSS_ORT_LIB` environment variable.
    EnvVar,
    /// The cache that `scripts/onnxruntime.sh` fills.
    Cache,
}

impl fmt::Display for LibrarySource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            LibrarySource::Config => "config key infer.onnxruntime_library",
            LibrarySource::EnvVar => "environment variable RUSS_ORT_LIB",
            LibrarySource::Cache => "the gaze-russ cache",
        })
    }
}

/// Whether a tensor is a model input or output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Input,
    Output,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Input => "input",
            Direction::Output => "output",
        })
    }
}

/// Everything that can go wrong while loading ONNX Runtime, reading the manifest, loading a
/// model or running it.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    #[error(
        "ONNX Runtime library not found at {} (path from {source_of_path}); run scripts/onnxruntime.sh \
         and export RUSS_ORT_LIB=<the path it prints>, or set infer.onnxruntime_library",
        path.display()
    )]
    LibraryNotFound {
        path: PathBuf,
        source_of_path: LibrarySource,
    },

    #[error(
        "ONNX Runtime library at {} (path from {source_of_path}) cannot be used: {reason}; \
         run scripts/onnxruntime.sh to fetch ONNX Runtime 1.31.1",
        path.display()
    )]
    LibraryUnusable {
        path: PathBuf,
        source_of_path: LibrarySource,
        reason: String,
    },

    #[error("ONNX Runtime: {context}: {source}")]
    Ort {
        context: String,
        #[source]
        source: ort::Error,
    },

    #[error("cannot read model manifest {}: {source}", path.display())]
    ManifestRead {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("model manifest {} is not valid TOML for a manifest: {source}", path.display())]
    ManifestParse {
        path: PathBuf,
        #[source]
        source: toml::de::Error,
    },

    #[error("model manifest {} has invalid entries: {problems}", path.display())]
    ManifestInvalid { path: PathBuf, problems: String },

    #[error("model `{model}` is not in manifest {} (it lists: {known})", manifest.display())]
    UnknownModel {
        model: String,
        manifest: PathBuf,
        known: String,
    },

    #[error("model `{model}`: cannot read file {}: {source}", path.display())]
    ModelFileMissing {
        model: String,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error(
        "model `{model}`: sha256 of {} is {actual}, the manifest expects {expected} \
         (the file changed without the manifest, or the manifest points at the wrong file)",
        path.display()
    )]
    ChecksumMismatch {
        model: String,
        path: PathBuf,
        expected: String,
        actual: String,
    },

    #[error(
        "model `{model}`: the manifest lists {manifest} {direction}s, the ONNX model has {onnx}"
    )]
    TensorCountMismatch {
        model: String,
        direction: Direction,
        manifest: usize,
        onnx: usize,
    },

    #[error(
        "model `{model}`: {direction} {index} is named `{manifest}` in the manifest but `{onnx}` in the ONNX model"
    )]
    TensorNameMismatch {
        model: String,
        direction: Direction,
        index: usize,
        manifest: String,
        onnx: String,
    },

    #[error(
        "model `{model}`: {direction} `{tensor}` has shape {manifest:?} in the manifest but {onnx:?} in the ONNX model \
         (-1 is a dynamic dimension; export models with fixed shapes)"
    )]
    TensorShapeMismatch {
        model: String,
        direction: Direction,
        tensor: String,
        manifest: Vec<i64>,
        onnx: Vec<i64>,
    },

    #[error(
        "model `{model}`: {direction} `{tensor}` is {onnx} in the ONNX model, the manifest says f32"
    )]
    TensorTypeMismatch {
        model: String,
        direction: Direction,
        tensor: String,
        onnx: String,
    },

    #[error("model `{model}`: run got {got} {direction} buffers, the model has {expected}")]
    BufferCountMismatch {
        model: String,
        direction: Direction,
        expected: usize,
        got: usize,
    },

    #[error(
        "model `{model}`: {direction} buffer `{tensor}` has {got} values, its shape {shape:?} needs {expected}"
    )]
    BufferLengthMismatch {
        model: String,
        direction: Direction,
        tensor: String,
        shape: Vec<usize>,
        expected: usize,
        got: usize,
    },
}

impl InferError {
    /// Wraps an ONNX Runtime error with what was being done when it happened.
    pub(crate) fn ort(context: impl Into<String>, source: impl Into<ort::Error>) -> Self {
        InferError::Ort {
            context: context.into(),
            source: source.into(),
        }
    }
}
