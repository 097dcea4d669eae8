//! Pseudo attention heatmaps: the committed cross-implementation vector and the sampling
//! statistics of eq. 1.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use russ_vision::{HeatmapParams, PseudoHeatmapGenerator, PseudoHeatmapParams};
use serde::{Deserialize, Serialize};

/// `tests/fixtures/pseudo_heatmap_seed7.json`: one draw, for checking a second implementation
/// (the Python training code) of the renderer (points -> map) and of this one's RNG use.
#[derive(Debug, Serialize, Deserialize)]
struct Fixture {
    description: String,
    seed: u64,
    height_px: usize,
    width_px: usize,
    reference_kernel_px: usize,
    kernel_px: [usize; 2],
    label_centre_px: [f64; 2],
    points: usize,
    centroid_variance_px2: f64,
    point_variance_px2: f64,
    centroid_px: [f64; 2],
    sampled_points_px: Vec<[f32; 2]>,
    map_sum: f64,
    nonzero_pixels: usize,
    /// `[row, column, value]`.
    sample_pixels: Vec<(usize, usize, f32)>,
}

const FIXTURE: &str = include_str!("fixtures/pseudo_heatmap_seed7.json");
const DESCRIPTION: &str = "Pseudo attention heatmap (paper eqs. 1-2). ChaCha8Rng::seed_from_u64(seed); \
draws z_cx, z_cy, then z_x, z_y per point (rand_distr StandardNormal, f64); points are \
[x, y] = [column, row] px; pixel = (floor(y), floor(x)) set to 1; box sum with a kernel_px \
[rows, cols] all-ones kernel, anchor of cv2.filter2D / scipy convolve2d(mode='same'), zero \
padding; divided by its max.";

fn draw(seed: u64) -> Fixture {
    let heatmap = HeatmapParams {
        height_px: 256,
        width_px: 256,
        reference_kernel_px: 30,
    };
    let params = PseudoHeatmapParams {
        points: 20,
        ..PseudoHeatmapParams::default()
    };
    let mut generator = PseudoHeatmapGenerator::new(&heatmap, &params).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut map = vec![0.0f32; 256 * 256];
    let centre = [100.0, 140.0];
    let sample = generator.generate(&mut rng, centre, &mut map).unwrap();
    let peak = map.iter().position(|&v| v == 1.0).unwrap();
    let sample_pixels = [peak, 140 * 256 + 100, 150 * 256 + 90, 120 * 256 + 110, 0]
        .iter()
        .map(|&i| (i / 256, i % 256, map[i]))
        .collect();
    Fixture {
        description: DESCRIPTION.to_string(),
        seed,
        height_px: 256,
        width_px: 256,
        reference_kernel_px: 30,
        kernel_px: [30, 30],
        label_centre_px: centre,
        points: params.points,
        centroid_variance_px2: params.centroid_variance_px2,
        point_variance_px2: params.point_variance_px2,
        centroid_px: sample.centroid_px,
        sampled_points_px: generator.points().to_vec(),
        map_sum: map.iter().map(|&v| f64::from(v)).sum(),
        nonzero_pixels: map.iter().filter(|&&v| v > 0.0).count(),
        sample_pixels,
    }
}

#[test]
fn seed_7_reproduces_the_committed_vector() {
    let expected: Fixture = serde_json::from_str(FIXTURE).unwrap();
    let got = draw(expected.seed);
    assert_eq!(got.sampled_points_px, expected.sampled_points_px);
    // serde_json's default float parsing may differ from the printed f64 in the last bit.
    for (g, e) in got.centroid_px.iter().zip(&expected.centroid_px) {
        assert!((g - e).abs() < 1e-9, "centroid {g} vs {e}");
    }
    assert_eq!(got.nonzero_pixels, expected.nonzero_pixels);
    assert!((got.map_sum - expected.map_sum).abs() < 1e-3);
    assert_eq!(got.sample_pixels, expected.sample_pixels);
    assert_eq!(got.kernel_px, expected.kernel_px);
}

#[test]
fn the_same_seed_gives_the_same_map_and_another_seed_does_not() {
    assert_eq!(draw(7).sampled_points_px, draw(7).sampled_points_px);
    assert_eq!(draw(7).map_sum, draw(7).map_sum);
    assert_ne!(draw(7).sampled_points_px, draw(8).sampled_points_px);
}

#[test]
fn centroid_spread_matches_the_covariance_diag_15_15() {
    // At 256 x 256, where the paper defines Sigma_c. The map itself is not looked at.
    let heatmap = HeatmapParams {
        height_px: 256,
        width_px: 256,
        reference_kernel_px: 30,
    };
    let params = PseudoHeatmapParams {
        points: 1,
        ..PseudoHeatmapParams::default()
    };
    let mut generator = PseudoHeatmapGenerator::new(&heatmap, &params).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let n = 4000;
    let centre = [128.0, 100.0];
    let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for _ in 0..n {
        let c = generator.sample_points(&mut rng, centre);
        let (dx, dy) = (c[0] - centre[0], c[1] - centre[1]);
        sx += dx;
        sy += dy;
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let nf = n as f64;
    // Variance estimate from n normals: relative standard error sqrt(2 / n) = 2.2 %; allow 4 sigma.
    let tolerance = 15.0 * 4.0 * (2.0 / nf).sqrt();
    assert!((sxx / nf - 15.0).abs() < tolerance, "var x {}", sxx / nf);
    assert!((syy / nf - 15.0).abs() < tolerance, "var y {}", syy / nf);
    // Mean standard error sqrt(15 / n) = 0.06 px; covariance standard error 15 / sqrt(n).
    assert!((sx / nf).abs() < 4.0 * (15.0 / nf).sqrt());
    assert!((sy / nf).abs() < 4.0 * (15.0 / nf).sqrt());
    assert!((sxy / nf).abs() < 4.0 * 15.0 / nf.sqrt());
}

#[test]
fn half_resolution_scales_the_spread_and_the_kernel() {
    let heatmap = HeatmapParams {
        height_px: 128,
        width_px: 128,
        reference_kernel_px: 30,
    };
    let params = PseudoHeatmapParams {
        points: 2000,
        centroid_variance_px2: 0.0,
        ..PseudoHeatmapParams::default()
    };
    let mut generator = PseudoHeatmapGenerator::new(&heatmap, &params).unwrap();
    let mut map = vec![0.0f32; 128 * 128];
    let sample = generator
        .generate(&mut ChaCha8Rng::seed_from_u64(1), [64.0, 64.0], &mut map)
        .unwrap();
    assert_eq!(sample.centroid_px, [64.0, 64.0]);
    let var_x: f64 = generator
        .points()
        .iter()
        .map(|p| (f64::from(p[0]) - 64.0).powi(2))
        .sum::<f64>()
        / 2000.0;
    // 25 px^2 at 256 is 25 / 4 px^2 at 128.
    assert!((var_x - 6.25).abs() < 6.25 * 0.15, "{var_x}");
    assert!(map.iter().all(|v| (0.0..=1.0).contains(v)));
}
