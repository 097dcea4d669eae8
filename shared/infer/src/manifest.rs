//! The model manifest `models/manifest.toml`: what each shipped ONNX file is, what it expects and
//! returns, what trained it and how well it did. The runtime checks every model against its entry
//! at load (file, sha256, tensor names, shapes and types) and refuses a mismatch.
//!
//! ```toml
//! [[model]]
//! name = "segmenter-lite"
//! role = "segmenter"
//! variant = "lite"
//! file = "segmenter-lite.onnx"
//! sha256 = "<64 hex digits>"
//! trained = true
//! validation_dice = 0.71
//! training = { data = "usgra-seg ...", commit = "abc1234", notes = "..." }
//! inputs = [{ name = "image", shape = [1, 1, 128, 128], dtype = "f32", range = [0.0, 1.0] }]
//! outputs = [{ name = "mask", shape = [1, 1, 128, 128], dtype = "f32", range = [0.0, 1.0] }]
//! ```

use crate::error::InferError;
use crate::params::Variant;
use russ_core::validate::Problems;
use serde::Deserialize;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// What a model does in the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelRole {
    /// Gaze-guided segmenter: B-mode image + attention heatmap -> vessel mask.
    Segmenter,
    /// Human intention estimator: gaze and mask histories -> attention heatmap.
    Estimator,
    /// Image-only U-Net, the baseline the segmenter is compared with.
    UnetBaseline,
}

/// Element type of a tensor. The models are exported in f32 only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dtype {
    F32,
}

/// One input or output tensor of a model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorSpec {
    /// Name in the ONNX graph.
    pub name: String,
    /// Fixed shape, row-major (NCHW, or NCDHW for histories).
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    /// `[lo, hi]`: values the model was trained on (inputs) or produces (outputs).
    pub range: [f32; 2],
}

impl TensorSpec {
    /// Number of values in one tensor of this shape.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the shape holds no values (never true for a valid manifest).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Provenance of a model's weights.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingInfo {
    /// Which data trained it (or why it is untrained).
    pub data: String,
    /// Commit of the training code that produced the file.
    pub commit: String,
    /// Anything else worth knowing (epochs, time taken, split rule).
    #[serde(default)]
    pub notes: String,
}

/// One model of the manifest.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// Unique name, used to ask for the model.
    pub name: String,
    pub role: ModelRole,
    pub variant: Variant,
    /// ONNX file, relative to the manifest.
    pub file: PathBuf,
    /// Lower-case hex sha256 of the file.
    pub sha256: String,
    /// `false`: exported with random weights, for timing only; its outputs mean nothing.
    pub trained: bool,
    /// Mean Dice on the fixed validation split; absent for untrained models.
    #[serde(default)]
    pub validation_dice: Option<f64>,
    pub training: TrainingInfo,
    pub inputs: Vec<TensorSpec>,
    pub outputs: Vec<TensorSpec>,
}

/// The parsed manifest, with the directory its files are relative to.
#[derive(Debug, Clone)]
pub struct Manifest {
    path: PathBuf,
    models: Vec<ModelEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    #[serde(rename = "model")]
    models: Vec<ModelEntry>,
}

impl Manifest {
    /// Reads and checks a manifest file.
    pub fn load(path: impl AsRef<Path>) -> Result<Manifest, InferError> {
        let path = path.as_ref().to_path_buf();
        let text = std::fs::read_to_string(&path).map_err(|source| InferError::ManifestRead {
            path: path.clone(),
            source,
        })?;
        Manifest::parse(&text, path)
    }

    /// Parses manifest text; `path` is where it lives (model files are relative to its folder).
    pub fn parse(text: &str, path: PathBuf) -> Result<Manifest, InferError> {
        let file: ManifestFile =
            toml::from_str(text).map_err(|source| InferError::ManifestParse {
                path: path.clone(),
                source,
            })?;
        let problems = check_entries(&file.models);
        if !problems.is_empty() {
            let problems = problems
                .0
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("; ");
            return Err(InferError::ManifestInvalid { path, problems });
        }
        Ok(Manifest {
            path,
            models: file.models,
        })
    }

    /// Path of the manifest file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// All entries, in file order.
    pub fn models(&self) -> &[ModelEntry] {
        &self.models
    }

    /// The entry called `name`.
    pub fn get(&self, name: &str) -> Result<&ModelEntry, InferError> {
        self.models
            .iter()
            .find(|m| m.name == name)
            .ok_or_else(|| InferError::UnknownModel {
                model: name.to_string(),
                manifest: self.path.clone(),
                known: self.known_names(),
            })
    }

    /// The first entry with this role and variant (what a service loads from its config).
    pub fn find(&self, role: ModelRole, variant: Variant) -> Result<&ModelEntry, InferError> {
        self.models
            .iter()
            .find(|m| m.role == role && m.variant == variant)
            .ok_or_else(|| InferError::UnknownModel {
                model: format!("{role:?} ({variant})"),
                manifest: self.path.clone(),
                known: self.known_names(),
            })
    }

    /// Absolute-or-relative path of a model's file, resolved against the manifest's folder.
    pub fn file_path(&self, entry: &ModelEntry) -> PathBuf {
        self.path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(&entry.file)
    }

    fn known_names(&self) -> String {
        self.models
            .iter()
            .map(|m| m.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Checks what serde cannot: unique names, well-formed hashes, non-empty shapes, sane ranges.
fn check_entries(models: &[ModelEntry]) -> Problems {
    let mut problems = Problems::default();
    let mut names = HashSet::new();
    for (i, m) in models.iter().enumerate() {
        let at = format!("model[{i}] ({})", m.name);
        if m.name.is_empty() {
            problems.push(format!("{at}.name"), "\"\"", "a non-empty name");
        } else if !names.insert(m.name.as_str()) {
            problems.push(format!("{at}.name"), &m.name, "a name no other model has");
        }
        if m.sha256.len() != 64 || !m.sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
            problems.push(format!("{at}.sha256"), &m.sha256, "64 hex digits");
        }
        if m.file.as_os_str().is_empty() || m.file.is_absolute() {
            problems.push(
                format!("{at}.file"),
                m.file.display(),
                "a path relative to the manifest",
            );
        }
        if let Some(dice) = m.validation_dice {
            problems.range(format!("{at}.validation_dice"), dice, 0.0, 1.0);
        }
        for (kind, specs) in [("inputs", &m.inputs), ("outputs", &m.outputs)] {
            if specs.is_empty() {
                problems.push(format!("{at}.{kind}"), "[]", "at least one tensor");
            }
            for spec in specs.iter() {
                let at = format!("{at}.{kind}.{}", spec.name);
                if spec.shape.is_empty() || spec.shape.contains(&0) {
                    problems.push(
                        format!("{at}.shape"),
                        format!("{:?}", spec.shape),
                        "a non-empty shape of positive sizes",
                    );
                }
                let [lo, hi] = spec.range;
                if !(lo.is_finite() && hi.is_finite()) || lo >= hi {
                    problems.push(
                        format!("{at}.range"),
                        format!("[{lo}, {hi}]"),
                        "finite [lo, hi] with lo < hi",
                    );
                }
            }
        }
    }
    problems
}

#[cfg(test)]
mod tests {
    use super::*;

    const ENTRY: &str = r#"
[[model]]
name = "tiny"
role = "segmenter"
variant = "lite"
file = "tiny.onnx"
sha256 = "0000000000000000000000000000000000000000000000000000000000000000"
trained = false
training = { data = "none", commit = "abc" }
inputs = [{ name = "x", shape = [1, 4], dtype = "f32", range = [0.0, 1.0] }]
outputs = [{ name = "y", shape = [1, 4], dtype = "f32", range = [0.0, 1.0] }]
"#;

    fn parse(text: &str) -> Result<Manifest, InferError> {
        Manifest::parse(text, PathBuf::from("/m/manifest.toml"))
    }

    #[test]
    fn parses_an_entry_and_resolves_its_file() {
        let manifest = parse(ENTRY).unwrap();
        let entry = manifest.get("tiny").unwrap();
        assert_eq!(entry.inputs[0].len(), 4);
        assert_eq!(manifest.file_path(entry), PathBuf::from("/m/tiny.onnx"));
        assert_eq!(
            manifest
                .find(ModelRole::Segmenter, Variant::Lite)
                .unwrap()
                .name,
            "tiny"
        );
        assert!(matches!(
            manifest.find(ModelRole::Estimator, Variant::Lite),
            Err(InferError::UnknownModel { .. })
        ));
    }

    #[test]
    fn duplicate_names_bad_hash_and_bad_shape_are_all_reported() {
        let bad = format!(
            "{ENTRY}{}",
            ENTRY.replace("0000000000", "zz").replace(
                "[1, 4], dtype = \"f32\", range = [0.0, 1.0] }]\noutputs",
                "[1, 0], dtype = \"f32\", range = [1.0, 0.0] }]\noutputs"
            )
        );
        let Err(InferError::ManifestInvalid { problems, .. }) = parse(&bad) else {
            panic!("expected ManifestInvalid");
        };
        for needle in ["name", "sha256", "x.shape", "x.range"] {
            assert!(problems.contains(needle), "{needle} missing in: {problems}");
        }
    }

    #[test]
    fn unknown_model_lists_the_known_ones() {
        let err = parse(ENTRY).unwrap().get("nope").unwrap_err();
        assert!(err.to_string().contains("it lists: tiny"), "{err}");
    }
}
