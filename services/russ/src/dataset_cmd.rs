//! `russ dataset sim`: the simulated dataset writer (format: shared/sim/DATASET.md).

use clap::{Args, Subcommand};
use russ_sim::dataset::write_sim_dataset;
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
    #[arg(long, default_value_t = 64)]
    pub frames_per_sweep: usize,
}

/// Runs `russ dataset sim` with a progress bar.
pub fn run_dataset(cmd: DatasetCmd) -> Result<(), String> {
    let DatasetCmd::Sim(args) = cmd;
    if args.volunteers == 0 || args.sweeps_per_volunteer == 0 || args.frames_per_sweep == 0 {
        return Err(
            "--volunteers, --sweeps-per-volunteer and --frames-per-sweep must be at least 1".into(),
        );
    }
    let total = args.volunteers * args.sweeps_per_volunteer * args.frames_per_sweep;
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} frames ({per_sec}, eta {eta})",
        )
        .map_err(|e| e.to_string())?
        .progress_chars("=> "),
    );
    let start = Instant::now();
    let index = write_sim_dataset(
        &args.out,
        args.volunteers,
        args.sweeps_per_volunteer,
        args.seed,
        args.frames_per_sweep,
        |p| bar.set_position(p.frames_done as u64),
    )
    .map_err(|e| e.to_string())?;
    bar.finish();
    println!(
        "{}: {} volunteers, {} sweeps, {total} frames in {:.1} s",
        args.out.display(),
        index.volunteers.len(),
        index.sweeps.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
