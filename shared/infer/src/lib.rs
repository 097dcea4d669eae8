//! ONNX Runtime for gaze-russ: loads the runtime library once per process, with one shared
//! intra-op thread pool; reads the model manifest (`models/manifest.toml`) and refuses a model
//! whose file, checksum, tensor names or shapes do not match it; runs models on caller-owned
//! buffers.
//!
//! ```no_run
//! use russ_infer::{InferParams, Manifest, Model, Runtime};
//! # fn main() -> Result<(), russ_infer::InferError> {
//! let params = InferParams::default();
//! let runtime = Runtime::init(&params)?;
//! let manifest = Manifest::load(&params.manifest)?;
//! let mut segmenter = Model::load(&runtime, &manifest, "segmenter-lite")?;
//! let image = vec![0.0_f32; 128 * 128];
//! let attention = vec![0.0_f32; 128 * 128];
//! let mut mask = vec![0.0_f32; 128 * 128];
//! segmenter.run(&[&image, &attention], &mut [&mut mask])?;
//! # Ok(())
//! # }
//! ```

pub mod error;
pub mod manifest;
pub mod model;
pub mod params;
pub mod runtime;

pub use error::{Direction, InferError, LibrarySource};
pub use manifest::{Dtype, Manifest, ModelEntry, ModelRole, TensorSpec, TrainingInfo};
pub use model::Model;
pub use params::{ExecutionProviderKind, InferParams, Variant};
pub use runtime::Runtime;
