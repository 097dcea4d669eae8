//! Raw gaze heatmap (per frame, 30 Hz) at 256 x 256 and 64 x 64, and the pseudo attention
//! heatmap at 256 x 256.
//!
//! `cargo run --release -p russ-bench --bin heatmap`

use russ_vision::pseudo::seeded_rng;
use russ_vision::{GazeHeatmapper, HeatmapParams, PseudoHeatmapGenerator, PseudoHeatmapParams};
use std::hint::black_box;

fn main() {
    for side in [256usize, 64] {
        let params = HeatmapParams {
            height_px: side,
            width_px: side,
            ..HeatmapParams::default()
        };
        let mut heatmapper = GazeHeatmapper::new(&params).expect("valid heatmap size");
        let mut out = vec![0.0f32; side * side];
        // A 133 Hz tracker gives 4-5 samples per 30 fps frame; 8 covers bursts.
        // A fixation: points on a small circle around the centre.
        let c = side as f32 / 2.0;
        let points: Vec<[f32; 2]> = (0..8)
            .map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 8.0;
                [c + 6.0 * a.cos(), c + 6.0 * a.sin()]
            })
            .collect();
        russ_bench::measure(
            &format!("raw gaze heatmap {side}x{side}, 8 points"),
            200,
            5000,
            || {
                black_box(
                    heatmapper
                        .render(black_box(&points), &mut out)
                        .expect("sized output"),
                );
            },
        );
    }
    let params = HeatmapParams {
        height_px: 256,
        width_px: 256,
        ..HeatmapParams::default()
    };
    let mut generator = PseudoHeatmapGenerator::new(&params, &PseudoHeatmapParams::default())
        .expect("valid pseudo heatmap parameters");
    let mut out = vec![0.0f32; 256 * 256];
    let mut rng = seeded_rng(7);
    russ_bench::measure("pseudo attention heatmap 256x256, N=20", 200, 5000, || {
        black_box(
            generator
                .generate(&mut rng, [128.0, 128.0], &mut out)
                .expect("sized output"),
        );
    });
}
