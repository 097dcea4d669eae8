//! Inference latency of the learned models through russ-infer (ONNX Runtime, one shared intra-op
//! pool, spinning off): the estimator alone, the segmenter alone, and both back to back as the
//! pipeline runs them per frame (estimator -> attention upsampled to the segmenter's size ->
//! segmenter).
//!
//! `cargo run --release -p russ-bench --bin infer -- [--variant lite|paper] [--threads 2]`

use clap::Parser;
use russ_infer::{InferParams, Manifest, Model, ModelRole, Runtime, Variant};

#[derive(Parser)]
struct Args {
    /// Model size: `lite` (CPU) or `paper` (the paper's sizes).
    #[arg(long, default_value = "lite")]
    variant: String,
    /// Threads of the shared ONNX Runtime pool.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Measured iterations per benchmark.
    #[arg(long, default_value_t = 300)]
    iterations: usize,
    /// Manifest of the models.
    #[arg(long, default_value = "models/manifest.toml")]
    manifest: std::path::PathBuf,
}

/// A reproducible input in [0, 1): a smooth ramp, so no path through the model is all zeros.
fn pattern(len: usize) -> Vec<f32> {
    (0..len).map(|i| ((i * 37) % 251) as f32 / 251.0).collect()
}

fn side(model: &Model) -> usize {
    *model.outputs()[0]
        .shape
        .last()
        .expect("manifest shapes are non-empty")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let variant = match args.variant.as_str() {
        "lite" => Variant::Lite,
        "paper" => Variant::Paper,
        other => return Err(format!("--variant {other}: expected lite or paper").into()),
    };
    let params = InferParams {
        intra_threads: args.threads,
        manifest: args.manifest.clone(),
        variant,
        ..InferParams::default()
    };
    let runtime = Runtime::init(&params)?;
    let manifest = Manifest::load(&params.manifest)?;
    let mut estimator = Model::from_entry(
        &runtime,
        &manifest,
        manifest.find(ModelRole::Estimator, variant)?,
    )?;
    let mut segmenter = Model::from_entry(
        &runtime,
        &manifest,
        manifest.find(ModelRole::Segmenter, variant)?,
    )?;
    estimator.warm_up()?;
    segmenter.warm_up()?;
    println!(
        "ONNX Runtime {} ({}), {} intra-op threads, spinning off; estimator `{}`, segmenter `{}`",
        russ_infer::runtime::ORT_VERSION,
        runtime.library().display(),
        runtime.intra_threads(),
        estimator.entry().name,
        segmenter.entry().name
    );

    let gaze_history = pattern(estimator.inputs()[0].len());
    let mask_history = pattern(estimator.inputs()[1].len());
    let (est_side, seg_side) = (side(&estimator), side(&segmenter));
    let mut attention = vec![0.0_f32; est_side * est_side];
    let image = pattern(segmenter.inputs()[0].len());
    let mut heatmap = vec![0.0_f32; seg_side * seg_side];
    let mut mask = vec![0.0_f32; seg_side * seg_side];
    let warmup = 20;

    russ_bench::measure(
        &format!("infer/{}/estimator", args.variant),
        warmup,
        args.iterations,
        || {
            estimator
                .run(&[&gaze_history, &mask_history], &mut [&mut attention])
                .expect("estimator run");
        },
    );
    russ_bench::measure(
        &format!("infer/{}/segmenter", args.variant),
        warmup,
        args.iterations,
        || {
            segmenter
                .run(&[&image, &heatmap], &mut [&mut mask])
                .expect("segmenter run");
        },
    );
    russ_bench::measure(
        &format!("infer/{}/estimator+segmenter", args.variant),
        warmup,
        args.iterations,
        || {
            estimator
                .run(&[&gaze_history, &mask_history], &mut [&mut attention])
                .expect("estimator run");
            russ_vision::resize::resize_bilinear(
                &attention,
                [est_side, est_side],
                &mut heatmap,
                [seg_side, seg_side],
            )
            .expect("attention resize");
            segmenter
                .run(&[&image, &heatmap], &mut [&mut mask])
                .expect("segmenter run");
        },
    );
    Ok(())
}
