//! Scan-line confidence map and confidence-weighted centreline of one 256 x 256 frame (30 Hz).
//!
//! `cargo run --release -p russ-bench --bin confidence`

use russ_vision::{ConfidenceMapper, ConfidenceParams};
use std::hint::black_box;

fn main() {
    let (h, w) = (256usize, 256usize);
    // Speckle-like texture (an integer hash per pixel) with depth attenuation and a shadowed
    // left quarter below the skin.
    let frame: Vec<u8> = (0..h * w)
        .map(|i| {
            let (r, c) = (i / w, i % w);
            let attenuation = (-(r as f32) / 180.0).exp();
            let shadow = if c < w / 4 && r > 10 { 0.05 } else { 1.0 };
            let speckle = ((i as u32).wrapping_mul(2_654_435_761) >> 24) as f32;
            (speckle * attenuation * shadow) as u8
        })
        .collect();
    let mut mapper =
        ConfidenceMapper::new(h, w, &ConfidenceParams::default()).expect("valid parameters");
    let result = mapper.compute(&frame, 0.15).expect("sized frame");
    println!("frame result: {result:?}");
    russ_bench::measure("confidence map + centreline 256x256 u8", 100, 3000, || {
        black_box(
            mapper
                .compute(black_box(&frame), 0.15)
                .expect("sized frame"),
        );
    });
}
