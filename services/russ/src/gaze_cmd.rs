//! `russ gaze plot` (one simulated gaze trace against its intended vessel, as an SVG drawn with
//! the report's plotting code) and `russ gaze pseudo-heatmap` (the one pseudo attention heatmap
//! implementation, paper eqs. 1-2, for the Python training code and for checking a second
//! implementation).

use clap::{Args, Subcommand};
use russ_vision::pseudo::seeded_rng;
use russ_vision::{HeatmapParams, PseudoHeatmapGenerator, PseudoHeatmapParams};
use serde::Serialize;
use std::path::PathBuf;

/// `russ gaze ...`
#[derive(Debug, Subcommand)]
pub enum GazeCmd {
    /// Plot one gaze recording of a simulated dataset against its intended vessel (SVG).
    Plot(PlotArgs),
    /// Draw one pseudo attention heatmap (paper eqs. 1-2) and print it as JSON.
    PseudoHeatmap(PseudoArgs),
}

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Dataset root (holding index.json).
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long)]
    pub volunteer: usize,
    #[arg(long)]
    pub sweep: usize,
    #[arg(long)]
    pub recording: usize,
    /// The SVG file to write.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct PseudoArgs {
    /// Label centre x (column), px of the heatmap.
    #[arg(long)]
    pub centre_x: f64,
    /// Label centre y (row), px of the heatmap.
    #[arg(long)]
    pub centre_y: f64,
    /// Seed of the ChaCha8 stream (`ChaCha8Rng::seed_from_u64`).
    #[arg(long)]
    pub seed: u64,
    /// Heatmap side, px.
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Number of sampled points N.
    #[arg(long, default_value_t = PseudoHeatmapParams::default().points)]
    pub points: usize,
    /// Kernel side at 256 x 256, px (scaled to --size).
    #[arg(long, default_value_t = russ_vision::heatmap::PAPER_KERNEL_PX)]
    pub reference_kernel_px: usize,
    /// Write the JSON here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The JSON of `russ gaze pseudo-heatmap`: the fields of
/// `shared/vision/tests/fixtures/pseudo_heatmap_seed7.json` plus the whole map.
#[derive(Debug, Serialize)]
pub struct PseudoHeatmapJson {
    pub seed: u64,
    pub height_px: usize,
    pub width_px: usize,
    pub reference_kernel_px: usize,
    pub kernel_px: [usize; 2],
    pub label_centre_px: [f64; 2],
    pub points: usize,
    pub centroid_variance_px2: f64,
    pub point_variance_px2: f64,
    pub centroid_px: [f64; 2],
    pub sampled_points_px: Vec<[f32; 2]>,
    pub map_sum: f64,
    pub nonzero_pixels: usize,
    /// `[height][width]`, values in `[0, 1]`.
    pub map: Vec<Vec<f32>>,
}

/// Draws the pseudo heatmap of `args`.
pub fn pseudo_heatmap(args: &PseudoArgs) -> Result<PseudoHeatmapJson, crate::CliError> {
    let heatmap = HeatmapParams {
        height_px: args.size,
        width_px: args.size,
        reference_kernel_px: args.reference_kernel_px,
    };
    let params = PseudoHeatmapParams {
        points: args.points,
        ..PseudoHeatmapParams::default()
    };
    let mut generator = PseudoHeatmapGenerator::new(&heatmap, &params)?;
    let mut map = vec![0.0f32; args.size * args.size];
    let centre = [args.centre_x, args.centre_y];
    let sample = generator.generate(&mut seeded_rng(args.seed), centre, &mut map)?;
    let kernel = russ_vision::heatmap::scaled_kernel_px(args.reference_kernel_px, args.size);
    Ok(PseudoHeatmapJson {
        seed: args.seed,
        height_px: args.size,
        width_px: args.size,
        reference_kernel_px: args.reference_kernel_px,
        kernel_px: [kernel, kernel],
        label_centre_px: centre,
        points: params.points,
        centroid_variance_px2: params.centroid_variance_px2,
        point_variance_px2: params.point_variance_px2,
        centroid_px: sample.centroid_px,
        sampled_points_px: generator.points().to_vec(),
        map_sum: map.iter().map(|&v| f64::from(v)).sum(),
        nonzero_pixels: map.iter().filter(|&&v| v > 0.0).count(),
        map: map.chunks_exact(args.size).map(<[f32]>::to_vec).collect(),
    })
}

/// Runs `russ gaze ...`.
pub fn run(cmd: GazeCmd) -> Result<(), crate::CliError> {
    match cmd {
        GazeCmd::Plot(args) => {
            let trace = russ_gaze::plot::gaze_trace(
                &args.data,
                args.volunteer,
                args.sweep,
                args.recording,
            )?;
            let plot = crate::report::plots::gaze_trace(&trace)?;
            std::fs::write(&args.out, plot.svg)
                .map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;
            let summary = trace.summary;
            let switch = summary
                .switch_time_s
                .map_or("none".to_string(), |t| format!("{t:.2} s"));
            println!(
                "{}: {} frames, {}/{} valid samples, {} glance frames, switch {switch}, \
                 median distance to the intended vessel {:.1} px",
                args.out.display(),
                summary.frames,
                summary.valid_samples,
                summary.samples,
                summary.glance_frames,
                summary.median_distance_px
            );
            Ok(())
        }
        GazeCmd::PseudoHeatmap(args) => {
            let json = pseudo_heatmap(&args)?;
            let text = serde_json::to_string(&json)?;
            match &args.out {
                Some(path) => std::fs::write(path, text + "\n")
                    .map_err(|e| format!("{}: {e}", path.display()).into()),
                None => {
                    println!("{text}");
                    Ok(())
                }
            }
        }
    }
}
