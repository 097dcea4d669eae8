//! `russ dataset sim`: the simulated dataset writer with gaze recordings (format:
//! shared/sim/DATASET.md).

use clap::{Args, Subcommand};
use russ_gaze::recording::{RecordingParams, write_dataset_with_gaze};
use russ_sim::dataset::{DatasetOptions, FrameTiming};
use russ_system::SystemConfig;
use std::path::PathBuf;
use std::time::Instant;

/// `russ dataset ...`
#[derive(Debug, Subcommand)]
pub enum DatasetCmd {
    /// Write a simulated dataset of randomised volunteers and sweeps (format: shared/sim/DATASET.md).
    Sim(DatasetArgs),
}

#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[arg(long)]
    pub volunteers: usize,
    #[arg(long)]
    pub sweeps_per_volunteer: usize,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub seed: u64,
    /// Frames spread evenly over each sweep (ignored with --fps).
    #[arg(long, default_value_t = 64)]
    pub frames_per_sweep: usize,
    /// Frames at this fixed rate over each sweep, Hz (the estimator's histories are real time:
    /// 64 frames = 2.13 s at 30 fps); overrides --frames-per-sweep.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Simulated gaze recordings per sweep, half starting on each vessel (0: none).
    #[arg(long, default_value_t = russ_gaze::recording::DEFAULT_RECORDINGS_PER_SWEEP)]
    pub gaze_recordings: usize,
    /// Side of the raw gaze heatmaps, px (default: `sizes.history_size` of the config).
    #[arg(long)]
    pub gaze_heatmap_size: Option<usize>,
    /// Config whose `[gaze.operator]`, `gaze.reference_kernel_px` and `sizes.history_size`
    /// set the simulated operator and heatmaps (default: the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulate this named operator (russ_gaze::profiles) instead of the config's
    /// `[gaze.operator]`.
    #[arg(long, conflicts_with = "operator_population")]
    pub operator_profile: Option<String>,
    /// Draw each recording's operator habits from the population of russ_gaze::population
    /// (over the config's `[gaze.operator]`): training data that meets many operators.
    #[arg(long)]
    pub operator_population: bool,
}

/// Runs `russ dataset sim` with a progress bar.
pub fn run_dataset(cmd: DatasetCmd) -> Result<(), crate::CliError> {
    let DatasetCmd::Sim(args) = cmd;
    let config = match &args.config {
        Some(path) => SystemConfig::load(path)?,
        None => SystemConfig::default(),
    };
    let options = DatasetOptions {
        volunteers: args.volunteers,
        sweeps_per_volunteer: args.sweeps_per_volunteer,
        seed: args.seed,
        timing: match args.fps {
            Some(rate_hz) => FrameTiming::Rate(rate_hz),
            None => FrameTiming::PerSweep(args.frames_per_sweep),
        },
    };
    let operator = match &args.operator_profile {
        Some(name) => russ_gaze::profiles::profile(name)
            .map_err(|e| format!("--operator-profile: {e}"))?
            .params(),
        None => config.gaze.operator,
    };
    let gaze = RecordingParams {
        recordings_per_sweep: args.gaze_recordings,
        heatmap_size_px: args
            .gaze_heatmap_size
            .unwrap_or(config.sizes.history_size as usize),
        reference_kernel_px: config.gaze.reference_kernel_px,
        operator,
        population: args
            .operator_population
            .then(russ_gaze::population::OperatorPopulation::default),
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} frames ({per_sec}, eta {eta})",
        )?
        .progress_chars("=> "),
    );
    let start = Instant::now();
    let index = write_dataset_with_gaze(&args.out, &options, &gaze, |p| {
        bar.set_length(p.frames_total as u64);
        bar.set_position(p.frames_done as u64);
    })?;
    bar.finish();
    let frames: usize = index.dataset.sweeps.iter().map(|s| s.frames).sum();
    println!(
        "{}: {} volunteers, {} sweeps, {frames} frames, {} gaze recordings in {:.1} s",
        args.out.display(),
        index.dataset.volunteers.len(),
        index.dataset.sweeps.len(),
        index.gaze.as_ref().map_or(0, |g| g.recordings.len()),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
