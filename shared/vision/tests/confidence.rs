//! Scan-line confidence map and centreline against closed-form expectations.

use russ_vision::{ConfidenceMapper, ConfidenceParams, VisionError};

const H: usize = 60;
const W: usize = 90;

#[test]
fn evenly_lit_frame_has_its_centreline_in_the_middle() {
    let mut mapper = ConfidenceMapper::new(H, W, &ConfidenceParams::default()).unwrap();
    let frame = vec![128u8; H * W];
    let result = mapper.compute(&frame, 0.2).unwrap();
    assert!((result.x_c_px - W as f32 / 2.0).abs() < 1e-4, "{result:?}");
    assert!(result.d_c_mm.abs() < 1e-4);
    assert!(result.theta_c_rad.abs() < 1e-6);
    // Exclusive cumulative sum of a constant column: C(row r) = 1 - r / H.
    let map = mapper.map();
    for r in [0, 1, 30, H - 1] {
        let expected = 1.0 - r as f32 / H as f32;
        assert!((map[r * W + 7] - expected).abs() < 1e-5, "row {r}");
    }
    // Mean of 1 - r / H over r = 0..H is (H + 1) / (2 H).
    let mean = (H + 1) as f32 / (2 * H) as f32;
    assert!((result.mean_confidence - mean).abs() < 1e-5);
}

#[test]
fn dark_left_third_moves_the_centreline_right_by_the_expected_amount() {
    let mut mapper = ConfidenceMapper::new(H, W, &ConfidenceParams::default()).unwrap();
    let mut frame = vec![200u8; H * W];
    for row in frame.chunks_exact_mut(W) {
        row[..W / 3].fill(0);
    }
    let spacing_mm = 0.2;
    let result = mapper.compute(&frame, spacing_mm).unwrap();
    // Dark columns have confidence 0; every lit column has the same depth profile, so x_c is the
    // mean pixel centre of columns 30..90: (30 + 89) / 2 + 0.5 = 60. X_c = 45.
    assert!((result.x_c_px - 60.0).abs() < 1e-4, "{result:?}");
    let d_c_mm = 15.0 * spacing_mm as f32;
    assert!((result.d_c_mm - d_c_mm).abs() < 1e-4);
    let theta = (f64::from(d_c_mm) * 1e-3 / 0.10).atan() as f32;
    assert!((result.theta_c_rad - theta).abs() < 1e-6);
    assert!(result.theta_c_rad > 0.0);
    assert!(mapper.map()[5 * W + 3] == 0.0);
}

#[test]
fn shadow_below_the_surface_lowers_confidence_at_depth() {
    // Right half: bright only in the first rows (contact lost below): energy used up early.
    let mut mapper = ConfidenceMapper::new(H, W, &ConfidenceParams::default()).unwrap();
    let mut frame = vec![0.5f32; H * W];
    for (r, row) in frame.chunks_exact_mut(W).enumerate() {
        if r >= 3 {
            row[W / 2..].fill(0.0);
        }
    }
    let result = mapper.compute(&frame, 0.1).unwrap();
    assert!(
        result.d_c_mm < 0.0,
        "confident part is on the left: {result:?}"
    );
    assert!(mapper.map()[10 * W + W - 1] < 1e-6);
}

#[test]
fn all_dark_frame_gives_zero_confidence_and_no_nan() {
    let mut mapper = ConfidenceMapper::new(H, W, &ConfidenceParams::default()).unwrap();
    let mut frame = vec![f32::NAN; H * W];
    frame[5] = 0.001; // below the dark-column floor
    let result = mapper.compute(&frame, 0.2).unwrap();
    assert_eq!(result.mean_confidence, 0.0);
    assert_eq!(result.d_c_mm, 0.0);
    assert_eq!(result.x_c_px, W as f32 / 2.0);
    assert!(mapper.map().iter().all(|v| *v == 0.0));
}

#[test]
fn region_of_interest_restricts_the_centreline() {
    // Only the right half of columns in the region: x_c is the mean of those columns.
    let params = ConfidenceParams {
        roi_left_frac: 0.5,
        roi_top_frac: 0.25,
        roi_bottom_frac: 0.75,
        ..ConfidenceParams::default()
    };
    let mut mapper = ConfidenceMapper::new(H, W, &params).unwrap();
    let result = mapper.compute(&vec![90u8; H * W], 1.0).unwrap();
    assert!((result.x_c_px - 67.5).abs() < 1e-4, "{result:?}");
    assert!((result.d_c_mm - 22.5).abs() < 1e-4);
}

#[test]
fn bad_inputs_are_typed_errors() {
    let mut mapper = ConfidenceMapper::new(H, W, &ConfidenceParams::default()).unwrap();
    assert!(matches!(
        mapper.compute(&[0u8; 10], 0.2),
        Err(VisionError::LengthMismatch { .. })
    ));
    assert!(matches!(
        mapper.compute(&vec![0u8; H * W], 0.0),
        Err(VisionError::NotPositive { .. })
    ));
    let bad = ConfidenceParams {
        roi_top_frac: 0.8,
        roi_bottom_frac: 0.2,
        radius_of_curvature_m: -1.0,
        ..ConfidenceParams::default()
    };
    let err = ConfidenceMapper::new(H, W, &bad).unwrap_err().to_string();
    assert!(err.contains("confidence.roi_bottom_frac"), "{err}");
    assert!(err.contains("confidence.radius_of_curvature_m"), "{err}");
}
