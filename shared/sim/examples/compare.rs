//! Realism check from the command line:
//! `cargo run --release -p russ-sim --example compare -- REAL_PNG_DIR OUT_DIR [FRAMES]`.
//! Writes OUT_DIR/compare.png and OUT_DIR/compare.json and prints the statistics side by side.

use std::path::PathBuf;

use russ_sim::compare::{CompareOptions, compare};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: compare REAL_PNG_DIR OUT_DIR [FRAMES]";
    let real_dir = PathBuf::from(args.next().ok_or(usage)?);
    let out_dir = PathBuf::from(args.next().ok_or(usage)?);
    let frames = args.next().map(|s| s.parse()).transpose()?.unwrap_or(4);
    let options = CompareOptions {
        frames,
        ..CompareOptions::default()
    };
    let report = compare(&real_dir, &out_dir, &options)?;
    let (s, r) = (&report.simulated, &report.real);
    println!("{:<24} {:>10} {:>10}", "statistic", "simulated", "real");
    for (name, a, b) in [
        ("mean intensity", s.mean_intensity, r.mean_intensity),
        ("std intensity", s.std_intensity, r.std_intensity),
        ("patch mean", s.patch_mean, r.patch_mean),
        ("patch SNR (mean/std)", s.patch_snr, r.patch_snr),
        ("grain lateral (px)", s.grain_lateral_px, r.grain_lateral_px),
        ("grain axial (px)", s.grain_axial_px, r.grain_axial_px),
        ("patches", s.patches as f64, r.patches as f64),
    ] {
        println!("{name:<24} {a:>10.2} {b:>10.2}");
    }
    println!("wrote {}", report.panel_png.display());
    Ok(())
}
