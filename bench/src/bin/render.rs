//! B-mode render time per frame for the default probe (256 x 256) along the default sweep,
//! plus the contact wrench the robot simulator evaluates every 1 kHz cycle.
//! `cargo run --release -p russ-bench --bin render`

use russ_sim::{
    ContactModel, ContactParams, FrameTruth, Phantom, PhantomParams, ProbeParams, RenderParams,
    RenderScratch, Sweep, SweepParams, Twist, render,
};

fn main() -> Result<(), russ_sim::SimError> {
    let phantom = Phantom::new(&PhantomParams::default())?;
    let probe = ProbeParams::default();
    let sweep = Sweep::new(&SweepParams::default(), &phantom)?;
    let mut scratch = RenderScratch::new(&probe, &RenderParams::default())?;
    let mut truth = FrameTruth::new(&probe);
    let mut frame = vec![0u8; probe.width_px * probe.height_px];
    let frames = 300;
    let mut k = 0usize;
    let mut failures = 0usize;
    russ_bench::measure("sim render 256x256", 20, frames, || {
        // 30 fps along the sweep, so successive frames move as a real scan does.
        let pose = sweep.pose_at(&phantom, k as f64 / 30.0);
        k += 1;
        if render(&phantom, &pose, &mut frame, &mut truth, &mut scratch).is_err() {
            failures += 1;
        }
    });
    let model = ContactModel::new(&probe, &ContactParams::default())?;
    let pose = sweep.pose_at(&phantom, 1.0);
    let twist = Twist::default();
    let mut force = 0.0;
    russ_bench::measure("sim contact wrench (32x5 samples)", 1000, 20_000, || {
        force += model.wrench(&phantom, &pose, &twist).normal_force_n;
    });
    println!(
        "render failures: {failures}; mean normal force {:.2} N",
        force / 21_000.0
    );
    Ok(())
}
