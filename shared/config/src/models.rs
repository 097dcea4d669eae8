//! `[models]`: ONNX Runtime, the estimator and the segmenter.

use russ_core::validate::{Problems, Validate, key};
use russ_infer::InferParams;
use russ_vision::ConfidenceParams;
use serde::Deserialize;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelsSection {
    pub runtime: InferParams,
    /// The scan-line confidence map computed beside each segmentation.
    pub confidence: ConfidenceParams,
}

impl Validate for ModelsSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.runtime.validate(&key(at, "runtime"), p);
        self.confidence.validate(&key(at, "confidence"), p);
    }
}
