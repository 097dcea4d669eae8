//! The estimator service's logic: one history window (64 gaze heatmaps and 64 masks) in, one
//! attention heatmap at the segmenter's size out.
//!
//! Two estimators, chosen by `[models] estimator`:
//! - [`ModelEstimator`]: the learned intention estimator (ONNX, paper III-B), fed the window's
//!   two halves in place and its output upsampled bilinearly;
//! - [`HeuristicEstimator`]: dwell-time voting with hysteresis, no learning. It is also what
//!   runs when the model is asked for but the manifest has none or it cannot be loaded.

mod heuristic;

pub use heuristic::{HeuristicEstimator, HeuristicOutcome, HeuristicTarget};

use crate::config::{EstimatorMode, ModelsSection};
use russ_config::Sizes;
use russ_core::messages::AttentionSource;
use russ_infer::{InferError, Manifest, Model, Runtime};
use russ_vision::{VisionError, resize_bilinear};
use thiserror::Error;

/// Why the estimator could not start or could not process a window.
#[derive(Debug, Error)]
pub enum EstimatorError {
    #[error(transparent)]
    Infer(#[from] InferError),
    #[error(transparent)]
    Vision(#[from] VisionError),
    #[error(
        "model `{model}`: {tensor} has shape {got:?}, but the config's sizes need {expected:?} \
         (sizes.history_frames, sizes.history_size)"
    )]
    ModelShape {
        model: String,
        tensor: String,
        expected: Vec<usize>,
        got: Vec<usize>,
    },
    #[error("history window has {got} values, [2, {frames}, {side}, {side}] needs {expected}")]
    WindowLength {
        frames: usize,
        side: usize,
        expected: usize,
        got: usize,
    },
}

/// Window and output sizes of the estimator, from the config's `[sizes]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EstimatorSizes {
    /// Frames per history (the paper's T).
    pub frames: usize,
    /// Side of a history frame, px.
    pub side: usize,
    /// Side of the attention map the segmenter reads, px.
    pub out_side: usize,
}

impl EstimatorSizes {
    pub fn from_config(sizes: &Sizes) -> Self {
        EstimatorSizes {
            frames: sizes.history_frames as usize,
            side: sizes.history_size as usize,
            out_side: sizes.segmenter_size as usize,
        }
    }

    /// Values in one history (gaze or mask) of the window.
    pub fn history_len(&self) -> usize {
        self.frames * self.side * self.side
    }
}

/// The learned estimator with its output buffer.
#[derive(Debug)]
pub struct ModelEstimator {
    model: Model,
    sizes: EstimatorSizes,
    /// The model's output, at its own resolution.
    raw: Vec<f32>,
    raw_side: usize,
}

impl ModelEstimator {
    /// Wraps a loaded estimator model after checking that its tensors fit `sizes`: inputs
    /// `[1, 1, frames, side, side]`, output `[1, 1, s, s]` for any `s`.
    pub fn new(model: Model, sizes: EstimatorSizes) -> Result<Self, EstimatorError> {
        let name = model.entry().name.clone();
        let history = vec![1, 1, sizes.frames, sizes.side, sizes.side];
        for spec in model.inputs() {
            if spec.shape != history {
                return Err(EstimatorError::ModelShape {
                    model: name,
                    tensor: format!("input `{}`", spec.name),
                    expected: history,
                    got: spec.shape.clone(),
                });
            }
        }
        let output = &model.outputs()[0];
        let raw_side = match output.shape.as_slice() {
            [1, 1, h, w] if h == w => *h,
            _ => {
                return Err(EstimatorError::ModelShape {
                    model: name,
                    tensor: format!("output `{}`", output.name),
                    expected: vec![1, 1, sizes.out_side, sizes.out_side],
                    got: output.shape.clone(),
                });
            }
        };
        Ok(ModelEstimator {
            model,
            sizes,
            raw: vec![0.0; raw_side * raw_side],
            raw_side,
        })
    }

    /// Runs the model on the two histories (read in place) and upsamples into `out`.
    pub fn estimate(
        &mut self,
        gaze: &[f32],
        mask: &[f32],
        out: &mut [f32],
    ) -> Result<(), EstimatorError> {
        self.model.run(&[gaze, mask], &mut [&mut self.raw])?;
        let out_side = self.sizes.out_side;
        resize_bilinear(
            &self.raw,
            [self.raw_side, self.raw_side],
            out,
            [out_side, out_side],
        )?;
        Ok(())
    }
}

/// The estimator a service runs.
#[derive(Debug)]
pub enum AttentionEstimator {
    Model(Box<ModelEstimator>),
    Heuristic(Box<HeuristicEstimator>),
}

/// What one window produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub source: AttentionSource,
    /// The heuristic's decision (`None` for the model).
    pub heuristic: Option<HeuristicOutcome>,
}

impl AttentionEstimator {
    /// The estimator the config asks for. `model` falls back to the heuristic, with a warning
    /// (logged) that names the reason, when no model is configured or it cannot be loaded
    /// (library, manifest, checksum, shapes); the estimator-lite of the manifest is untrained,
    /// so the heuristic is the sensible default anyway.
    pub fn from_config(models: &ModelsSection, sizes: &Sizes) -> Result<Self, EstimatorError> {
        let sizes = EstimatorSizes::from_config(sizes);
        if models.estimator == EstimatorMode::Model {
            match load_model(models, sizes) {
                Ok(model) => return Ok(AttentionEstimator::Model(Box::new(model))),
                Err(e) => tracing::warn!(
                    "the estimator model is unavailable ({e}); \
                     falling back to the heuristic estimator"
                ),
            }
        }
        Ok(AttentionEstimator::Heuristic(Box::new(
            HeuristicEstimator::new(sizes.frames, sizes.side, sizes.out_side, &models.heuristic)?,
        )))
    }

    /// One line for the service's start-up message.
    pub fn describe(&self) -> String {
        match self {
            AttentionEstimator::Model(m) => {
                let entry = m.model.entry();
                let trained = if entry.trained {
                    "trained"
                } else {
                    "UNTRAINED: its attention maps mean nothing"
                };
                format!("model `{}` ({trained})", entry.name)
            }
            AttentionEstimator::Heuristic(_) => "heuristic (dwell-time voting)".into(),
        }
    }

    /// Turns a window (`[2, frames, side, side]`: gaze history then mask history, oldest frame
    /// first) into an attention map in `out` (`out_side * out_side`).
    pub fn estimate(
        &mut self,
        window: &[f32],
        out: &mut [f32],
    ) -> Result<Estimate, EstimatorError> {
        let sizes = match self {
            AttentionEstimator::Model(m) => m.sizes,
            AttentionEstimator::Heuristic(h) => h.sizes(),
        };
        let half = sizes.history_len();
        if window.len() != 2 * half {
            return Err(EstimatorError::WindowLength {
                frames: sizes.frames,
                side: sizes.side,
                expected: 2 * half,
                got: window.len(),
            });
        }
        let (gaze, mask) = window.split_at(half);
        match self {
            AttentionEstimator::Model(m) => {
                m.estimate(gaze, mask, out)?;
                Ok(Estimate {
                    source: AttentionSource::Model,
                    heuristic: None,
                })
            }
            AttentionEstimator::Heuristic(h) => {
                let outcome = h.estimate(gaze, mask, out)?;
                let source = if outcome.target == HeuristicTarget::None {
                    AttentionSource::Zero
                } else {
                    AttentionSource::Heuristic
                };
                Ok(Estimate {
                    source,
                    heuristic: Some(outcome),
                })
            }
        }
    }
}

/// Loads and warms up the configured estimator model.
fn load_model(
    models: &ModelsSection,
    sizes: EstimatorSizes,
) -> Result<ModelEstimator, EstimatorError> {
    let params = &models.estimator_runtime();
    let runtime = Runtime::init(params)?;
    let manifest = Manifest::load(&params.manifest)?;
    let model = Model::from_entry(&runtime, &manifest, models.estimator_entry(&manifest)?)?;
    let mut estimator = ModelEstimator::new(model, sizes)?;
    estimator.model.warm_up()?;
    Ok(estimator)
}
