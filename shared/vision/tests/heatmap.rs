//! The running-sum heatmap against a naive k x k reference on random inputs.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_vision::{GazeHeatmapper, HeatmapParams};

/// Naive reference: set points, then for every output pixel sum the k x k window with the
/// filter2D / convolve2d("same") anchor, then divide by the max.
fn naive_heatmap(points: &[[f32; 2]], h: usize, w: usize, kh: usize, kw: usize) -> Vec<f32> {
    let mut grid = vec![0u32; h * w];
    for &[x, y] in points {
        if x >= 0.0 && y >= 0.0 && x < w as f32 && y < h as f32 {
            grid[y as usize * w + x as usize] = 1;
        }
    }
    let mut out = vec![0.0f32; h * w];
    for r in 0..h as isize {
        for c in 0..w as isize {
            let mut sum = 0;
            for j in 0..kh as isize {
                for i in 0..kw as isize {
                    let (rr, cc) = (r - kh as isize / 2 + j, c - kw as isize / 2 + i);
                    if rr >= 0 && cc >= 0 && rr < h as isize && cc < w as isize {
                        sum += grid[rr as usize * w + cc as usize];
                    }
                }
            }
            out[r as usize * w + c as usize] = sum as f32;
        }
    }
    let max = out.iter().cloned().fold(0.0, f32::max);
    if max > 0.0 {
        out.iter_mut().for_each(|v| *v /= max);
    }
    out
}

#[test]
fn running_sums_match_the_naive_convolution_on_random_inputs() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..40 {
        let h = rng.random_range(1..50);
        let w = rng.random_range(1..50);
        let reference_kernel_px = rng.random_range(1..=160);
        let params = HeatmapParams {
            height_px: h,
            width_px: w,
            reference_kernel_px,
        };
        let mut hm = GazeHeatmapper::new(&params).unwrap();
        let [kh, kw] = hm.kernel_px();
        let n = rng.random_range(0..30);
        // Every other case clusters the points like a fixation (few rows hold points); points
        // off the image and NaN exercise the skipping.
        let spread = if case % 2 == 0 {
            3.0
        } else {
            2.0 * (w + h) as f32
        };
        let centre = [
            rng.random_range(0.0..w as f32),
            rng.random_range(0.0..h as f32),
        ];
        let mut points: Vec<[f32; 2]> = (0..n)
            .map(|_| {
                [
                    (centre[0] + rng.random_range(-spread..spread)).clamp(-5.0, w as f32 + 5.0),
                    (centre[1] + rng.random_range(-spread..spread)).clamp(-5.0, h as f32 + 5.0),
                ]
            })
            .collect();
        points.push([f32::NAN, 1.0]);
        let mut out = vec![f32::NAN; h * w];
        hm.render(&points, &mut out).unwrap();
        let expected = naive_heatmap(&points, h, w, kh, kw);
        for (i, (a, b)) in out.iter().zip(&expected).enumerate() {
            assert!(
                (a - b).abs() < 1e-6,
                "case {case} ({h}x{w}, k {kh}x{kw}) pixel {i}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn no_valid_sample_gives_an_all_zero_map() {
    let mut hm = GazeHeatmapper::new(&HeatmapParams::default()).unwrap();
    let mut out = vec![1.0f32; 64 * 64];
    assert_eq!(hm.render(&[], &mut out).unwrap(), 0);
    assert!(out.iter().all(|&v| v == 0.0));
    out.fill(1.0);
    let off_image = [
        [-1.0, 3.0],
        [64.0, 3.0],
        [f32::INFINITY, 1.0],
        [2.0, f32::NAN],
    ];
    assert_eq!(hm.render(&off_image, &mut out).unwrap(), 0);
    assert!(out.iter().all(|&v| v == 0.0));
}

#[test]
fn one_point_gives_a_normalised_box_of_the_kernel_size() {
    let params = HeatmapParams {
        height_px: 256,
        width_px: 256,
        ..HeatmapParams::default()
    };
    let mut hm = GazeHeatmapper::new(&params).unwrap();
    let mut out = vec![0.0f32; 256 * 256];
    // Duplicate points in one pixel count once.
    assert_eq!(
        hm.render(&[[100.2, 50.9], [100.7, 50.1]], &mut out)
            .unwrap(),
        2
    );
    let ones = out.iter().filter(|&&v| v == 1.0).count();
    assert_eq!(ones, 30 * 30);
    assert_eq!(out.iter().filter(|&&v| v != 0.0).count(), 30 * 30);
    // Column 100 contributes to output columns 100 - 14 ..= 100 + 15.
    assert_eq!(out[50 * 256 + 85], 0.0);
    assert_eq!(out[50 * 256 + 86], 1.0);
    assert_eq!(out[50 * 256 + 115], 1.0);
    assert_eq!(out[50 * 256 + 116], 0.0);
}
