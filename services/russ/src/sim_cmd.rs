//! `russ sim compare`: the simulator's realism check against real B-mode images.

use clap::{Args, Subcommand};
use russ_sim::compare::{CompareOptions, CompareReport, SpeckleStats, compare};
use russ_system::SystemConfig;
use std::path::PathBuf;

/// `russ sim ...`
#[derive(Debug, Subcommand)]
pub enum SimCmd {
    /// Render frames of the configured phantom beside real B-mode PNGs: writes compare.png (the
    /// images), histogram.svg (their grey levels) and compare.json into OUT and prints the
    /// speckle statistics side by side.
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

/// Runs `russ sim compare`.
pub fn run_sim(cmd: SimCmd) -> Result<(), crate::CliError> {
    let SimCmd::Compare(args) = cmd;
    if args.frames == 0 {
        return Err("--frames must be at least 1".into());
    }
    let sim = match &args.config {
        Some(path) => SystemConfig::load(path)?.sim,
        None => russ_sim::SimSection::default(),
    };
    let options = CompareOptions {
        frames: args.frames,
        phantom: sim.phantom,
        probe: sim.probe,
        render: sim.render,
        sweep: sim.sweep,
    };
    let report = compare(&args.real, &args.out, &options)?;
    let plot = crate::report::plots::intensity_histograms(
        &report.simulated.histogram,
        &report.real.histogram,
    )?;
    let histogram = args.out.join("histogram.svg");
    std::fs::write(&histogram, plot.svg)
        .map_err(|e| format!("cannot write {}: {e}", histogram.display()))?;
    print!("{}", format_report(&report));
    println!("histogram: {}", histogram.display());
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
