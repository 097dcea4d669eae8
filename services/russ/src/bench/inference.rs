//! `russ bench inference`: how long one run of each learned model takes through russ-infer, the
//! way the estimator and segmenter services run them.
//!
//! Measured, for each model variant (`lite`, `paper`), intra-op thread count and execution
//! provider: the estimator alone, the segmenter alone, and both back to back as the pipeline runs
//! them per frame (estimator, its attention map resized bilinearly to the segmenter's size,
//! segmenter); the last is timed as one unit, because percentiles of two runs do not add up.
//! Each timing is one [`Model::run`] on buffers the bench owns (a fixed ramp in [0, 1), so no path
//! through a model sees only zeros), from the call to its return, recorded in an hdrhistogram
//! after [`Model::warm_up`] and `--warmup` unmeasured runs.
//!
//! ONNX Runtime allows one environment per process and russ-infer fixes its thread pool and
//! provider there, so each (provider, thread count) pair runs in a process of its own: this
//! process spawns itself as `russ bench inference-run`, which prints its rows as JSON. Before
//! that, this process loads every model once on the CPU, so that a missing file, a wrong sha256
//! or a signature that does not match the manifest is reported as russ-infer's own error.
//!
//! CUDA is measured only when ONNX Runtime's CUDA provider library
//! (`libonnxruntime_providers_cuda.so`) lies beside the loaded library, as the `cuda_fallback`
//! test of russ-infer decides; the CPU wheel that `scripts/onnxruntime.sh` installs has none.
//!
//! The shipped ONNX models have fixed input shapes (the manifest has no dynamic dimensions,
//! russ-infer checks every shape against it at load, and ONNX Runtime refuses an input whose
//! size differs from a fixed dimension), so a size can be measured only with a model exported
//! at that size: `--models DIR` takes a folder with more of them and its own `manifest.toml`.

use super::Machine;
use hdrhistogram::Histogram;
use russ_infer::runtime::{ORT_VERSION, resolve_library};
use russ_infer::{
    ExecutionProviderKind, InferError, InferParams, Manifest, Model, ModelEntry, ModelRole,
    Runtime, Variant,
};
use russ_system::SystemConfig;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Segmenter input sides reported on (measured where a model of that size exists), px.
const SEGMENTER_SIZES: [usize; 3] = [128, 192, 256];
/// Estimator history lengths it reports on, frames.
const HISTORY_FRAMES: [usize; 3] = [16, 32, 64];
/// File name of ONNX Runtime's CUDA provider, beside the core library when it has one.
const CUDA_PROVIDER_LIBRARY: &str = "libonnxruntime_providers_cuda.so";

#[derive(Debug, clap::Args)]
pub struct InferenceArgs {
    /// Config whose `[models.runtime]` names the manifest and the ONNX Runtime library
    /// (`RUSS_ORT_LIB` is used when it names none).
    #[arg(long, default_value = "config/sim.toml")]
    pub config: PathBuf,
    /// Measured runs per row.
    #[arg(long, default_value_t = 200)]
    pub runs: usize,
    /// Unmeasured runs before them (after the model's own warm-up run).
    #[arg(long, default_value_t = 10)]
    pub warmup: usize,
    /// Intra-op thread counts; each runs in a process of its own.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Model variants: lite, paper.
    #[arg(long, value_delimiter = ',', default_value = "lite,paper", value_parser = parse_variant)]
    pub variants: Vec<Variant>,
    /// Folder of more exported models, with a `manifest.toml` in the format of
    /// models/manifest.toml; its estimators and segmenters of the chosen variants are measured
    /// too.
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Longest the measured runs of one row may take, s; a slower row stops with fewer runs
    /// (its `runs` says how many), and its warm-up runs stop after a fifth of this.
    #[arg(long, default_value_t = 30.0)]
    pub max_seconds: f64,
    /// Folder for inference.md and inference.json.
    #[arg(long, default_value = "bench-results")]
    pub out: PathBuf,
}

/// One (provider, thread count) pair, run by `russ bench inference` in a process of its own.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The ONNX Runtime library.
    #[arg(long)]
    pub library: PathBuf,
    #[arg(long)]
    pub provider: Provider,
    #[arg(long)]
    pub threads: usize,
    /// Idle pool threads busy-wait (the config's `spinning`).
    #[arg(long)]
    pub spinning: bool,
    #[arg(long)]
    pub runs: usize,
    #[arg(long)]
    pub warmup: usize,
    #[arg(long)]
    pub max_seconds: f64,
    #[arg(long, value_delimiter = ',', value_parser = parse_variant)]
    pub variants: Vec<Variant>,
    /// Manifests, the shipped one first.
    #[arg(long = "manifest", required = true)]
    pub manifests: Vec<PathBuf>,
}

/// The execution provider of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Provider {
    Cpu,
    Cuda,
}

impl Provider {
    fn kind(self) -> ExecutionProviderKind {
        match self {
            Provider::Cpu => ExecutionProviderKind::Cpu,
            Provider::Cuda => ExecutionProviderKind::Cuda,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Provider::Cpu => "cpu",
            Provider::Cuda => "cuda",
        }
    }
}

/// What a row times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    Estimator,
    Segmenter,
    /// Estimator, attention resize and segmenter: one frame's inference.
    #[serde(rename = "estimator+segmenter")]
    EstimatorSegmenter,
}

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Estimator => "estimator",
            Stage::Segmenter => "segmenter",
            Stage::EstimatorSegmenter => "estimator+segmenter",
        }
    }
}

/// One measured combination.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// The manifest the models came from.
    pub manifest: PathBuf,
    /// Whether that is the `--models` manifest rather than the config's.
    pub extra: bool,
    pub variant: String,
    pub stage: Stage,
    /// Manifest name(s) of the model(s), `estimator + segmenter` for the pair.
    pub model: String,
    /// Estimator history length, frames (estimator rows and the pair).
    pub history_frames: Option<usize>,
    /// Estimator history side, px.
    pub history_size: Option<usize>,
    /// Segmenter input side, px (segmenter rows and the pair).
    pub segmenter_size: Option<usize>,
    pub provider: Provider,
    pub threads: usize,
    /// Measured runs (fewer than asked when the row reached `--max-seconds`).
    pub runs: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub p999_ms: f64,
    pub max_ms: f64,
    pub mean_ms: f64,
}

/// Whether CUDA rows were measured, and why not.
#[derive(Debug, Clone, Serialize)]
pub struct Cuda {
    pub available: bool,
    pub note: String,
}

/// Everything `inference.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct InferenceReport {
    pub command: String,
    pub machine: Machine,
    pub onnxruntime_version: String,
    pub onnxruntime_library: PathBuf,
    pub spinning: bool,
    /// `/proc/loadavg` when the run began (1, 5, 15 min): other work on the machine skews it.
    pub load_average: String,
    pub cuda: Cuda,
    pub runs: usize,
    pub warmup: usize,
    pub max_seconds: f64,
    pub rows: Vec<Row>,
    /// The reported sizes that no model in the manifests has, and why; absent when none.
    pub not_measured: Option<String>,
}

pub fn parse_variant(s: &str) -> Result<Variant, String> {
    match s {
        "lite" => Ok(Variant::Lite),
        "paper" => Ok(Variant::Paper),
        other => Err(format!("{other:?}: lite or paper")),
    }
}

/// Runs every combination and writes `inference.md` and `inference.json` into `args.out`.
pub fn run(args: &InferenceArgs) -> Result<InferenceReport, crate::CliError> {
    if args.runs == 0 {
        return Err("--runs 0: at least 1".into());
    }
    if args.threads.is_empty() || args.threads.iter().any(|&t| !(1..=256).contains(&t)) {
        return Err(format!("--threads {:?}: counts from 1 to 256", args.threads).into());
    }
    if args.variants.is_empty() {
        return Err("--variants: at least one of lite, paper".into());
    }
    if args.max_seconds.is_nan() || args.max_seconds <= 0.0 {
        return Err(format!("--max-seconds {}: more than 0", args.max_seconds).into());
    }
    let config = SystemConfig::load(&args.config)?;
    let params = config.models.runtime.clone();
    let shipped = Manifest::load(&params.manifest)?;
    let extra = args
        .models
        .as_ref()
        .map(|dir| Manifest::load(dir.join("manifest.toml")))
        .transpose()?;
    for &variant in &args.variants {
        shipped.find(ModelRole::Estimator, variant)?;
        shipped.find(ModelRole::Segmenter, variant)?;
    }
    if let Some(extra) = &extra
        && !extra
            .models()
            .iter()
            .any(|e| measured_role(e) && args.variants.contains(&e.variant))
    {
        return Err(format!(
            "{}: no estimator or segmenter of variant {}",
            extra.path().display(),
            variant_list(&args.variants, ", ")
        )
        .into());
    }

    let (library, _) = resolve_library(params.onnxruntime_library.as_deref())?;
    let library = std::fs::canonicalize(&library)?;
    check_models(
        &params,
        &library,
        args.threads[0],
        &shipped,
        extra.as_ref(),
        &args.variants,
    )?;
    let cuda_provider = library
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(CUDA_PROVIDER_LIBRARY);
    let mut cuda = if cuda_provider.exists() {
        Cuda {
            available: true,
            note: format!("CUDA: measured ({} exists).", cuda_provider.display()),
        }
    } else {
        Cuda {
            available: false,
            note: format!(
                "CUDA: not available, not measured (no {CUDA_PROVIDER_LIBRARY} beside {}: the CPU build of ONNX Runtime).",
                library.display()
            ),
        }
    };

    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let russ = std::env::current_exe().map_err(|e| format!("cannot find russ: {e}"))?;
    let mut manifests = vec![std::fs::canonicalize(shipped.path())?];
    if let Some(extra) = &extra {
        manifests.push(std::fs::canonicalize(extra.path())?);
    }
    let machine = Machine::probe();
    let load_average = std::fs::read_to_string("/proc/loadavg").map_or_else(
        |_| "unknown".into(),
        |l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "),
    );
    let mut rows = Vec::new();
    let providers: &[Provider] = if cuda.available {
        &[Provider::Cpu, Provider::Cuda]
    } else {
        &[Provider::Cpu]
    };
    for &provider in providers {
        for &threads in &args.threads {
            let measured = spawn_run(
                &russ,
                &RunArgs {
                    library: library.clone(),
                    provider,
                    threads,
                    spinning: params.spinning,
                    runs: args.runs,
                    warmup: args.warmup,
                    max_seconds: args.max_seconds,
                    variants: args.variants.clone(),
                    manifests: manifests.clone(),
                },
            )?;
            if provider == Provider::Cuda && measured.iter().any(|r| r.provider != Provider::Cuda) {
                cuda = Cuda {
                    available: false,
                    note: format!(
                        "CUDA: not available ({} exists, but ONNX Runtime fell back to the CPU).",
                        cuda_provider.display()
                    ),
                };
                break;
            }
            rows.extend(measured);
        }
    }

    let command = format!(
        "russ bench inference --config {} --runs {} --warmup {} --threads {} --variants {}{} --max-seconds {} --out {}",
        args.config.display(),
        args.runs,
        args.warmup,
        args.threads
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(","),
        variant_list(&args.variants, ","),
        args.models
            .as_ref()
            .map_or_else(String::new, |d| format!(" --models {}", d.display())),
        args.max_seconds,
        args.out.display()
    );
    let report = InferenceReport {
        command,
        machine,
        onnxruntime_version: ORT_VERSION.to_string(),
        onnxruntime_library: library,
        spinning: params.spinning,
        load_average,
        cuda,
        runs: args.runs,
        warmup: args.warmup,
        max_seconds: args.max_seconds,
        not_measured: not_measured(std::iter::once(&shipped).chain(extra.as_ref())),
        rows,
    };
    let markdown = markdown(&report);
    super::write_report(&args.out, "inference", &markdown, &report)?;
    print!("\n{markdown}");
    Ok(report)
}

fn measured_role(entry: &ModelEntry) -> bool {
    matches!(entry.role, ModelRole::Estimator | ModelRole::Segmenter)
}

fn variant_list(variants: &[Variant], separator: &str) -> String {
    variants
        .iter()
        .map(Variant::to_string)
        .collect::<Vec<_>>()
        .join(separator)
}

/// Loads every model to be measured once, on the CPU, and returns russ-infer's error for the
/// first that does not load: the measuring processes can only report theirs as text.
fn check_models(
    params: &InferParams,
    library: &Path,
    threads: usize,
    shipped: &Manifest,
    extra: Option<&Manifest>,
    variants: &[Variant],
) -> Result<(), crate::CliError> {
    let runtime = Runtime::init(&InferParams {
        onnxruntime_library: Some(library.to_path_buf()),
        intra_threads: threads,
        execution_provider: ExecutionProviderKind::Cpu,
        ..params.clone()
    })?;
    for manifest in std::iter::once(shipped).chain(extra) {
        for entry in selected(manifest, variants) {
            Model::from_entry(&runtime, manifest, entry)?;
        }
    }
    Ok(())
}

/// The manifest's estimators and segmenters of `variants`, in file order.
fn selected<'m>(
    manifest: &'m Manifest,
    variants: &'m [Variant],
) -> impl Iterator<Item = &'m ModelEntry> {
    manifest
        .models()
        .iter()
        .filter(|e| measured_role(e) && variants.contains(&e.variant))
}

fn spawn_run(russ: &Path, run: &RunArgs) -> Result<Vec<Row>, crate::CliError> {
    let mut cmd = Command::new(russ);
    cmd.args(["bench", "inference-run", "--library"])
        .arg(&run.library)
        .args(["--provider", run.provider.name()])
        .args(["--threads", &run.threads.to_string()])
        .args(["--runs", &run.runs.to_string()])
        .args(["--warmup", &run.warmup.to_string()])
        .args(["--max-seconds", &run.max_seconds.to_string()])
        .args(["--variants", &variant_list(&run.variants, ",")]);
    if run.spinning {
        cmd.arg("--spinning");
    }
    for manifest in &run.manifests {
        cmd.arg("--manifest").arg(manifest);
    }
    let output = cmd.stderr(Stdio::inherit()).output()?;
    let what = format!("{}, {} threads", run.provider.name(), run.threads);
    if !output.status.success() {
        return Err(format!(
            "bench inference: the measuring process for {what} failed ({}); its error is above",
            output.status
        )
        .into());
    }
    // The rows are the last line: ONNX Runtime may print to stdout before them.
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout.lines().rev().find(|l| !l.trim().is_empty());
    let line = line.ok_or_else(|| format!("bench inference: no rows from {what}"))?;
    serde_json::from_str(line)
        .map_err(|e| format!("bench inference: unreadable rows from {what}: {e}").into())
}

/// `russ bench inference-run`: measures every selected model in this process's one runtime and
/// prints the rows as one line of JSON on stdout (progress goes to stderr).
pub fn run_one(args: &RunArgs) -> Result<(), crate::CliError> {
    let runtime = Runtime::init(&InferParams {
        onnxruntime_library: Some(args.library.clone()),
        intra_threads: args.threads,
        spinning: args.spinning,
        execution_provider: args.provider.kind(),
        ..InferParams::default()
    })?;
    let provider = match runtime.execution_provider() {
        ExecutionProviderKind::Cpu => Provider::Cpu,
        ExecutionProviderKind::Cuda => Provider::Cuda,
    };
    let limits = Limits {
        runs: args.runs,
        warmup: args.warmup,
        max: Duration::from_secs_f64(args.max_seconds),
    };
    let mut rows = Vec::new();
    for (index, path) in args.manifests.iter().enumerate() {
        let manifest = Manifest::load(path)?;
        for &variant in &args.variants {
            let at = RowContext {
                manifest: path,
                extra: index > 0,
                variant,
                provider,
                threads: args.threads,
            };
            let first = |role: ModelRole| {
                manifest
                    .models()
                    .iter()
                    .find(|e| e.role == role && e.variant == variant)
            };
            // The pair a service would load (the first of each role) also runs back to back.
            let pair = (first(ModelRole::Estimator), first(ModelRole::Segmenter));
            if let (Some(e), Some(s)) = pair {
                let mut estimator = Model::from_entry(&runtime, &manifest, e)?;
                let mut segmenter = Model::from_entry(&runtime, &manifest, s)?;
                let mut est = Buffers::new(&estimator);
                let mut seg = Buffers::new(&segmenter);
                let h = limits.measure(&mut estimator, |m| est.run(m))?;
                rows.push(at.row(Stage::Estimator, &e.name, Some(e), None, &h));
                let h = limits.measure(&mut segmenter, |m| seg.run(m))?;
                rows.push(at.row(Stage::Segmenter, &s.name, None, Some(s), &h));
                let h = limits.measure_pair(&mut estimator, &mut segmenter, &mut est, &mut seg)?;
                let name = format!("{} + {}", e.name, s.name);
                rows.push(at.row(Stage::EstimatorSegmenter, &name, Some(e), Some(s), &h));
            }
            let in_pair = |entry: &ModelEntry| {
                [pair.0, pair.1]
                    .iter()
                    .flatten()
                    .any(|p| p.name == entry.name)
            };
            for entry in selected(&manifest, std::slice::from_ref(&variant)) {
                if in_pair(entry) {
                    continue;
                }
                let mut model = Model::from_entry(&runtime, &manifest, entry)?;
                let mut buffers = Buffers::new(&model);
                let h = limits.measure(&mut model, |m| buffers.run(m))?;
                rows.push(match entry.role {
                    ModelRole::Estimator => {
                        at.row(Stage::Estimator, &entry.name, Some(entry), None, &h)
                    }
                    _ => at.row(Stage::Segmenter, &entry.name, None, Some(entry), &h),
                });
            }
        }
    }
    println!("{}", serde_json::to_string(&rows)?);
    Ok(())
}

/// What the rows of one manifest and variant in this process share.
struct RowContext<'a> {
    manifest: &'a Path,
    extra: bool,
    variant: Variant,
    provider: Provider,
    threads: usize,
}

impl RowContext<'_> {
    /// The row of `histogram`, also reported on stderr as it is done.
    fn row(
        &self,
        stage: Stage,
        model: &str,
        estimator: Option<&ModelEntry>,
        segmenter: Option<&ModelEntry>,
        histogram: &Histogram<u64>,
    ) -> Row {
        let ms = |ns: u64| ns as f64 * 1e-6;
        // Histories are [1, 1, frames, height, width].
        let history = estimator.and_then(|e| match e.inputs[0].shape.as_slice() {
            [.., frames, _, side] => Some((*frames, *side)),
            _ => None,
        });
        let row = Row {
            manifest: self.manifest.to_path_buf(),
            extra: self.extra,
            variant: self.variant.to_string(),
            stage,
            model: model.to_string(),
            history_frames: history.map(|h| h.0),
            history_size: history.map(|h| h.1),
            segmenter_size: segmenter.and_then(|e| e.inputs[0].shape.last().copied()),
            provider: self.provider,
            threads: self.threads,
            runs: histogram.len(),
            p50_ms: ms(histogram.value_at_quantile(0.5)),
            p99_ms: ms(histogram.value_at_quantile(0.99)),
            p999_ms: ms(histogram.value_at_quantile(0.999)),
            max_ms: ms(histogram.max()),
            mean_ms: histogram.mean() * 1e-6,
        };
        eprintln!(
            "bench inference: {} {} threads, {} {}: p50 {:.2} ms, p99 {:.2} ms ({} runs)",
            row.provider.name(),
            row.threads,
            row.stage.name(),
            row.model,
            row.p50_ms,
            row.p99_ms,
            row.runs
        );
        row
    }
}

/// A model's input and output buffers, owned by the bench.
struct Buffers {
    inputs: Vec<Vec<f32>>,
    outputs: Vec<Vec<f32>>,
}

impl Buffers {
    fn new(model: &Model) -> Buffers {
        Buffers {
            inputs: model.inputs().iter().map(|s| pattern(s.len())).collect(),
            outputs: model.outputs().iter().map(|s| vec![0.0; s.len()]).collect(),
        }
    }

    fn run(&mut self, model: &mut Model) -> Result<(), InferError> {
        let inputs: Vec<&[f32]> = self.inputs.iter().map(Vec::as_slice).collect();
        let mut outputs: Vec<&mut [f32]> = self.outputs.iter_mut().map(Vec::as_mut_slice).collect();
        model.run(&inputs, &mut outputs)
    }
}

/// A reproducible input in [0, 1): a ramp, so no path through the model is all zeros.
fn pattern(len: usize) -> Vec<f32> {
    (0..len).map(|i| ((i * 37) % 251) as f32 / 251.0).collect()
}

/// The last two dimensions of a tensor, `[height, width]`.
fn plane(shape: &[usize]) -> [usize; 2] {
    match shape {
        [.., h, w] => [*h, *w],
        [w] => [1, *w],
        [] => [1, 1],
    }
}

struct Limits {
    runs: usize,
    warmup: usize,
    max: Duration,
}

impl Limits {
    /// Warms `model` up, then records `runs` timed calls of `f` (fewer when they reach `max`).
    fn measure(
        &self,
        model: &mut Model,
        mut f: impl FnMut(&mut Model) -> Result<(), InferError>,
    ) -> Result<Histogram<u64>, crate::CliError> {
        model.warm_up()?;
        self.record(|| f(model))
    }

    /// The estimator, its attention resized to the segmenter's input size, the segmenter: as
    /// the pipeline runs them per frame.
    fn measure_pair(
        &self,
        estimator: &mut Model,
        segmenter: &mut Model,
        est: &mut Buffers,
        seg: &mut Buffers,
    ) -> Result<Histogram<u64>, crate::CliError> {
        let attention_hw = plane(&estimator.outputs()[0].shape);
        // The guided segmenter's inputs are (image, heatmap).
        let heatmap = seg.inputs.len() - 1;
        let heatmap_hw = plane(&segmenter.inputs()[heatmap].shape);
        self.record(|| {
            est.run(estimator)?;
            russ_vision::resize::resize_bilinear(
                &est.outputs[0],
                attention_hw,
                &mut seg.inputs[heatmap],
                heatmap_hw,
            )
            .map_err(|e| format!("resizing the attention map: {e}"))?;
            seg.run(segmenter)?;
            Ok::<(), crate::CliError>(())
        })
    }

    fn record<E: Into<crate::CliError>>(
        &self,
        mut f: impl FnMut() -> Result<(), E>,
    ) -> Result<Histogram<u64>, crate::CliError> {
        // The paper estimator takes seconds per run on a CPU: its warm-up is cut short too.
        let warming = Instant::now();
        for _ in 0..self.warmup {
            f().map_err(Into::into)?;
            if warming.elapsed() >= self.max / 5 {
                break;
            }
        }
        let mut histogram = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
        let started = Instant::now();
        for _ in 0..self.runs {
            let t0 = Instant::now();
            f().map_err(Into::into)?;
            histogram.saturating_record((t0.elapsed().as_nanos() as u64).max(1));
            if started.elapsed() >= self.max {
                break;
            }
        }
        Ok(histogram)
    }
}

/// The reported sizes that no estimator or segmenter in `manifests` has (of any
/// variant: sizes of a variant left out are simply not asked for), and why, in one line.
fn not_measured<'m>(manifests: impl Iterator<Item = &'m Manifest> + Clone) -> Option<String> {
    let missing = |asked: &[usize], role: ModelRole, dim: fn(&[usize]) -> Option<usize>| {
        asked
            .iter()
            .filter(|&&size| {
                !manifests.clone().flat_map(Manifest::models).any(|e| {
                    e.role == role && e.inputs.first().and_then(|i| dim(&i.shape)) == Some(size)
                })
            })
            .map(usize::to_string)
            .collect::<Vec<_>>()
    };
    let sizes = missing(&SEGMENTER_SIZES, ModelRole::Segmenter, |s| {
        s.last().copied()
    });
    // Histories are [1, 1, frames, height, width].
    let histories = missing(&HISTORY_FRAMES, ModelRole::Estimator, |s| match s {
        [.., frames, _, _] => Some(*frames),
        _ => None,
    });
    let mut parts = Vec::new();
    if !sizes.is_empty() {
        parts.push(format!("segmenter input {} px", sizes.join(", ")));
    }
    if !histories.is_empty() {
        parts.push(format!("estimator history {} frames", histories.join(", ")));
    }
    (!parts.is_empty()).then(|| {
        format!(
            "Not measured: {}. The ONNX models have fixed input shapes, which russ-infer checks \
             against the manifest and ONNX Runtime will not run at another size; export models \
             at those sizes and pass them with `--models DIR`.",
            parts.join("; ")
        )
    })
}

fn markdown(report: &InferenceReport) -> String {
    let mut md = format!(
        "# Inference benchmark\n\n`{}`\n\n{}\nONNX Runtime {} ({}), one shared intra-op pool, spinning {}. \
         Load average before the run: {}. Per row: {} measured runs (fewer where `runs` says so: a row \
         stops after {} s) after one warm-up run and {} more (at most a fifth of that time); ms from \
         `Model::run` called to returned, in the table, and the JSON also has the mean. \
         `estimator+segmenter`: one frame, estimator, attention resize and segmenter timed together. \
         p99.9 needs 1000 runs; with fewer it is the largest of them.\n\n{}\n\n",
        report.command,
        report.machine.markdown(),
        report.onnxruntime_version,
        report.onnxruntime_library.display(),
        if report.spinning { "on" } else { "off" },
        report.load_average,
        report.runs,
        report.max_seconds,
        report.warmup,
        report.cuda.note,
    );
    if let Some(line) = &report.not_measured {
        let _ = writeln!(md, "{line}\n");
    }
    let _ = writeln!(
        md,
        "| variant | stage | model | input | provider | threads | runs | p50 | p99 | p99.9 | max |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---:|---:|---:|---:|---:|---:|");
    for r in &report.rows {
        let history = match (r.history_frames, r.history_size) {
            (Some(t), Some(s)) => Some(format!("{t} x {s}x{s}")),
            _ => None,
        };
        let segmenter = r.segmenter_size.map(|s| format!("{s}x{s}"));
        let input = match (history, segmenter) {
            (Some(h), Some(s)) => format!("{h}, {s}"),
            (Some(x), None) | (None, Some(x)) => x,
            (None, None) => "-".into(),
        };
        let _ = writeln!(
            md,
            "| {} | {} | {}{} | {input} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
            r.variant,
            r.stage.name(),
            r.model,
            if r.extra { " (--models)" } else { "" },
            r.provider.name(),
            r.threads,
            r.runs,
            r.p50_ms,
            r.p99_ms,
            r.p999_ms,
            r.max_ms
        );
    }
    md
}
