//! The running-sum heatmap against a naive k x k reference on random inputs.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_vision::{GazeHeatmapper, HeatmapParams};
use std::collections::HashSet;

/// Naive reference: set points on the plane (a point off the image too), then for every
/// output pixel count the points in its k x k window with the filter2D / convolve2d("same")
/// anchor, then divide by the max.
fn naive_heatmap(points: &[[f32; 2]], h: usize, w: usize, kh: usize, kw: usize) -> Vec<f32> {
    let set: HashSet<(i64, i64)> = points
        .iter()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .map(|&[x, y]| (x.floor() as i64, y.floor() as i64))
        .collect();
    let mut out = vec![0.0f32; h * w];
    for r in 0..h as i64 {
        for c in 0..w as i64 {
            let mut sum = 0;
            for j in 0..kh as i64 {
                for i in 0..kw as i64 {
                    let (rr, cc) = (r - kh as i64 / 2 + j, c - kw as i64 / 2 + i);
                    sum += u32::from(set.contains(&(cc, rr)));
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
        let reach = [2.0 * kw as f32 + 2.0, 2.0 * kh as f32 + 2.0];
        // Every other case clusters the points like a fixation (few rows hold points); points
        // off the image (within the kernel's reach and beyond it) and NaN exercise the
        // overlap and the skipping.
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
                    (centre[0] + rng.random_range(-spread..spread))
                        .clamp(-reach[0], w as f32 + reach[0]),
                    (centre[1] + rng.random_range(-spread..spread))
                        .clamp(-reach[1], h as f32 + reach[1]),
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
fn no_sample_within_the_kernels_reach_gives_an_all_zero_map() {
    let mut hm = GazeHeatmapper::new(&HeatmapParams::default()).unwrap();
    let mut out = vec![1.0f32; 64 * 64];
    assert_eq!(hm.render(&[], &mut out).unwrap(), 0);
    assert!(out.iter().all(|&v| v == 0.0));
    out.fill(1.0);
    // At 64 px the 8 px kernel puts a point in pixel p on the map's pixels p - 3 ..= p + 4, so
    // points in pixel -5 or 67 and beyond miss it.
    let out_of_reach = [
        [-4.5, 3.0],
        [67.0, 3.0],
        [10.0, -4.01],
        [10.0, 67.5],
        [f32::INFINITY, 1.0],
        [2.0, f32::NAN],
    ];
    assert_eq!(hm.render(&out_of_reach, &mut out).unwrap(), 0);
    assert!(out.iter().all(|&v| v == 0.0));
}

#[test]
fn a_point_just_off_the_image_puts_its_kernels_overlap_on_the_map() {
    let mut hm = GazeHeatmapper::new(&HeatmapParams::default()).unwrap();
    let mut out = vec![0.0f32; 64 * 64];
    // In row -2, 2 px above the top edge, column 30: it reaches rows -5 ..= 2, so rows 0, 1 and
    // 2 of the image, and columns 27 ..= 34.
    assert_eq!(hm.render(&[[30.5, -1.5]], &mut out).unwrap(), 1);
    for r in 0..64 {
        for c in 0..64 {
            let inside = r <= 2 && (27..=34).contains(&c);
            assert_eq!(out[r * 64 + c], f32::from(u8::from(inside)), "({r}, {c})");
        }
    }
    // One in the first row reaches rows 0 ..= 4.
    hm.render(&[[30.5, 0.5]], &mut out).unwrap();
    assert_eq!(out.iter().filter(|&&v| v == 1.0).count(), 5 * 8);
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
