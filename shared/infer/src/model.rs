//! A model checked against its manifest entry, and its allocation-lean `run`.

use crate::error::{Direction, InferError};
use crate::manifest::{Manifest, ModelEntry, TensorSpec};
use crate::params::ExecutionProviderKind;
use crate::runtime::{Runtime, warn_cpu_fallback};
use ort::ep;
use ort::memory::Allocator;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session, SessionInputValue};
use ort::value::{Outlet, Tensor, TensorElementType, TensorRef};
use sha2::{Digest, Sha256};
use std::path::Path;

/// A loaded ONNX model whose file, inputs and outputs match its manifest entry.
///
/// [`Model::run`] reads the caller's input slices in place (ONNX Runtime tensor views, no copy)
/// and has ONNX Runtime write each output into a tensor allocated once at load, from which it is
/// copied into the caller's buffer. What still allocates per call is small and fixed: one
/// `OrtValue` header per input view and ort's bookkeeping of the run (a few dozen bytes each),
/// never a tensor's worth of data.
pub struct Model {
    entry: ModelEntry,
    session: Session,
    /// Holds the preallocated output tensors that every run writes into.
    run_options: RunOptions<HasSelectedOutputs>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("name", &self.entry.name)
            .finish_non_exhaustive()
    }
}

impl Model {
    /// Loads the manifest entry `name`: reads the file, checks its sha256, builds a session in
    /// the shared environment and checks the model's inputs and outputs against the manifest.
    pub fn load(runtime: &Runtime, manifest: &Manifest, name: &str) -> Result<Model, InferError> {
        Model::from_entry(runtime, manifest, manifest.get(name)?)
    }

    /// Like [`Model::load`] for an entry already looked up (for example by
    /// [`Manifest::find`]).
    pub fn from_entry(
        runtime: &Runtime,
        manifest: &Manifest,
        entry: &ModelEntry,
    ) -> Result<Model, InferError> {
        let path = manifest.file_path(entry);
        let bytes = std::fs::read(&path).map_err(|source| InferError::ModelFileMissing {
            model: entry.name.clone(),
            path: path.clone(),
            source,
        })?;
        check_sha256(entry, &path, &bytes)?;
        let session = build_session(runtime, &entry.name, &bytes)?;
        check_signature(entry, Direction::Input, &entry.inputs, session.inputs())?;
        check_signature(entry, Direction::Output, &entry.outputs, session.outputs())?;

        let mut outputs = OutputSelector::default();
        for spec in &entry.outputs {
            let tensor =
                Tensor::<f32>::new(&Allocator::default(), spec.shape.clone()).map_err(|e| {
                    InferError::ort(
                        format!("allocating output `{}` of `{}`", spec.name, entry.name),
                        e,
                    )
                })?;
            outputs = outputs.preallocate(spec.name.as_str(), tensor);
        }
        let run_options = RunOptions::new()
            .map_err(|e| InferError::ort("creating run options", e))?
            .with_outputs(outputs);
        Ok(Model {
            entry: entry.clone(),
            session,
            run_options,
        })
    }

    /// The manifest entry this model was checked against.
    pub fn entry(&self) -> &ModelEntry {
        &self.entry
    }

    /// The model's inputs, in the order [`Model::run`] takes them.
    pub fn inputs(&self) -> &[TensorSpec] {
        &self.entry.inputs
    }

    /// The model's outputs, in the order [`Model::run`] fills them.
    pub fn outputs(&self) -> &[TensorSpec] {
        &self.entry.outputs
    }

    /// Runs the model: `inputs[i]` holds input `i` (row-major, the manifest's shape), and
    /// output `j` is written to `outputs[j]`. Wrong buffer counts or lengths are errors.
    pub fn run(&mut self, inputs: &[&[f32]], outputs: &mut [&mut [f32]]) -> Result<(), InferError> {
        check_buffers(
            &self.entry,
            Direction::Input,
            &self.entry.inputs,
            inputs.iter().map(|b| b.len()),
        )?;
        check_buffers(
            &self.entry,
            Direction::Output,
            &self.entry.outputs,
            outputs.iter().map(|b| b.len()),
        )?;

        let mut values: Vec<SessionInputValue<'_>> = Vec::with_capacity(inputs.len());
        for (spec, data) in self.entry.inputs.iter().zip(inputs) {
            let view = TensorRef::from_array_view((spec.shape.as_slice(), *data)).map_err(|e| {
                InferError::ort(
                    format!("viewing input `{}` of `{}`", spec.name, self.entry.name),
                    e,
                )
            })?;
            values.push(view.into());
        }
        let results = self
            .session
            .run_with_options(values.as_slice(), &self.run_options)
            .map_err(|e| InferError::ort(format!("running `{}`", self.entry.name), e))?;
        for (spec, out) in self.entry.outputs.iter().zip(outputs.iter_mut()) {
            let value = results.get(&spec.name).ok_or_else(|| {
                InferError::ort(
                    format!("running `{}`", self.entry.name),
                    ort::Error::new(format!("output `{}` missing from the results", spec.name)),
                )
            })?;
            let (_, data) = value.try_extract_tensor::<f32>().map_err(|e| {
                InferError::ort(
                    format!("reading output `{}` of `{}`", spec.name, self.entry.name),
                    e,
                )
            })?;
            out.copy_from_slice(data);
        }
        Ok(())
    }

    /// One run on all-zero inputs, results discarded. The first run of a session plans its
    /// memory and is several times slower than the rest: a service calls this after loading so
    /// that the first frame of a (re)started service is on time. Allocates; not for the hot path.
    pub fn warm_up(&mut self) -> Result<(), InferError> {
        let inputs: Vec<Vec<f32>> = self
            .entry
            .inputs
            .iter()
            .map(|s| vec![0.0; s.len()])
            .collect();
        let mut outputs: Vec<Vec<f32>> = self
            .entry
            .outputs
            .iter()
            .map(|s| vec![0.0; s.len()])
            .collect();
        let input_refs: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
        let mut output_refs: Vec<&mut [f32]> = outputs.iter_mut().map(Vec::as_mut_slice).collect();
        self.run(&input_refs, &mut output_refs)
    }
}

fn check_sha256(entry: &ModelEntry, path: &Path, bytes: &[u8]) -> Result<(), InferError> {
    let actual: String = Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    if actual.eq_ignore_ascii_case(&entry.sha256) {
        Ok(())
    } else {
        Err(InferError::ChecksumMismatch {
            model: entry.name.clone(),
            path: path.to_path_buf(),
            expected: entry.sha256.clone(),
            actual,
        })
    }
}

/// A session in the shared environment (so it uses the one global thread pool), on the
/// runtime's execution provider; a CUDA provider that fails to start falls back to the CPU.
fn build_session(runtime: &Runtime, model: &str, bytes: &[u8]) -> Result<Session, InferError> {
    let context = || format!("creating a session for `{model}`");
    let mut builder = Session::builder(runtime.environment())
        .map_err(|e| InferError::ort(context(), e))?
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .map_err(|e| InferError::ort(context(), ort::Error::new(e.to_string())))?;
    if runtime.execution_provider() == ExecutionProviderKind::Cuda {
        builder = match builder
            .with_execution_providers([ep::CUDA::default().build().error_on_failure()])
        {
            Ok(builder) => builder,
            Err(e) => {
                warn_cpu_fallback(&e.to_string());
                e.recover()
            }
        };
    }
    builder
        .commit_from_memory(bytes)
        .map_err(|e| InferError::ort(context(), e))
}

/// Compares the manifest's tensors with the ONNX model's, in order: count, names, f32, shapes.
fn check_signature(
    entry: &ModelEntry,
    direction: Direction,
    manifest: &[TensorSpec],
    onnx: &[Outlet],
) -> Result<(), InferError> {
    let model = || entry.name.clone();
    if manifest.len() != onnx.len() {
        return Err(InferError::TensorCountMismatch {
            model: model(),
            direction,
            manifest: manifest.len(),
            onnx: onnx.len(),
        });
    }
    for (index, (spec, outlet)) in manifest.iter().zip(onnx).enumerate() {
        if spec.name != outlet.name() {
            return Err(InferError::TensorNameMismatch {
                model: model(),
                direction,
                index,
                manifest: spec.name.clone(),
                onnx: outlet.name().to_string(),
            });
        }
        let dtype = outlet.dtype();
        if dtype.tensor_type() != Some(TensorElementType::Float32) {
            return Err(InferError::TensorTypeMismatch {
                model: model(),
                direction,
                tensor: spec.name.clone(),
                onnx: dtype.to_string(),
            });
        }
        let onnx_shape: Vec<i64> = dtype.tensor_shape().map(|s| s.to_vec()).unwrap_or_default();
        let manifest_shape: Vec<i64> = spec.shape.iter().map(|&d| d as i64).collect();
        if onnx_shape != manifest_shape {
            return Err(InferError::TensorShapeMismatch {
                model: model(),
                direction,
                tensor: spec.name.clone(),
                manifest: manifest_shape,
                onnx: onnx_shape,
            });
        }
    }
    Ok(())
}

fn check_buffers(
    entry: &ModelEntry,
    direction: Direction,
    specs: &[TensorSpec],
    lengths: impl ExactSizeIterator<Item = usize>,
) -> Result<(), InferError> {
    if lengths.len() != specs.len() {
        return Err(InferError::BufferCountMismatch {
            model: entry.name.clone(),
            direction,
            expected: specs.len(),
            got: lengths.len(),
        });
    }
    for (spec, got) in specs.iter().zip(lengths) {
        if got != spec.len() {
            return Err(InferError::BufferLengthMismatch {
                model: entry.name.clone(),
                direction,
                tensor: spec.name.clone(),
                shape: spec.shape.clone(),
                expected: spec.len(),
                got,
            });
        }
    }
    Ok(())
}
