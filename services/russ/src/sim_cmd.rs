//! `russ sim compare` and `russ dataset sim`: the simulator's realism check and dataset writer.

use clap::{Args, Subcommand};
use russ_config::SystemConfig;
use russ_sim::compare::{CompareOptions, CompareReport, SpeckleStats, compare};
use russ_sim::dataset::write_sim_dataset;
use std::path::PathBuf;
use std::time::Instant;

/// `russ sim ...`
#[derive(Debug, Subcommand)]
pub enum SimCmd {
    /// Render frames of the configured phantom beside real B-mode PNGs: writes compare.png and
    /// compare.json into OUT and prints the speckle statistics side by side.
    Compare(CompareArgs),
}

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Folder of real B-mode PNGs (never copied, only read).
    #[arg(long)]
    pub real: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Config whose `[sim]` section sets the phantom, probe, renderer and sweep (default: the
    /// built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulated frames and real images in the panel.
    #[arg(long, default_value_t = 8)]
    pub frames: usize,
}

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

/// Runs `russ sim compare`.
pub fn run_sim(cmd: SimCmd) -> Result<(), String> {
    let SimCmd::Compare(args) = cmd;
    if args.frames == 0 {
        return Err("--frames must be at least 1".into());
    }
    let sim = match &args.config {
        Some(path) => SystemConfig::load(path).map_err(|e| e.to_string())?.sim,
        None => russ_config::SimSection::default(),
    };
    let options = CompareOptions {
        frames: args.frames,
        phantom: sim.phantom,
        probe: sim.probe,
        render: sim.render,
        sweep: sim.sweep,
    };
    let report = compare(&args.real, &args.out, &options).map_err(|e| e.to_string())?;
    print!("{}", format_report(&report));
    Ok(())
}

/// The statistics of both image sets side by side.
pub fn format_report(report: &CompareReport) -> String {
    let (s, r): (&SpeckleStats, &SpeckleStats) = (&report.simulated, &report.real);
    let rows = [
        ("images", s.images as f64, r.images as f64),
        ("mean intensity (grey)", s.mean_intensity, r.mean_intensity),
        ("std intensity (grey)", s.std_intensity, r.std_intensity),
        ("homogeneous patches", s.patches as f64, r.patches as f64),
        ("patch mean (grey)", s.patch_mean, r.patch_mean),
        ("patch SNR mean/std", s.patch_snr, r.patch_snr),
        (
            "grain lateral FWHM (px)",
            s.grain_lateral_px,
            r.grain_lateral_px,
        ),
        ("grain axial FWHM (px)", s.grain_axial_px, r.grain_axial_px),
    ];
    let mut text = format!("{:<26} {:>10} {:>10}\n", "statistic", "simulated", "real");
    for (name, sim, real) in rows {
        text += &format!("{name:<26} {sim:>10.3} {real:>10.3}\n");
    }
    text += &format!(
        "panel: {}\nreport: {}\n",
        report.panel_png.display(),
        report.report_json.display()
    );
    text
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
