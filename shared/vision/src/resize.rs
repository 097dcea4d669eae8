//! Bilinear resize to f32, for moving images and heatmaps between model resolutions
//! (256 -> 128, 64 -> 128, ...).
//!
//! Sampling follows OpenCV `INTER_LINEAR` and PyTorch `interpolate(mode="bilinear",
//! align_corners=False)` without antialiasing: destination pixel centre `d + 0.5` maps to source
//! coordinate `(d + 0.5) * src / dst - 0.5`, clamped to the image, so a 2x downscale averages
//! 2 x 2 blocks and models trained with either library see the same values.

use crate::error::{VisionError, check_len, check_size};
use crate::pixel::Intensity;

/// Source index pair and weight of the second one for destination index `d`.
fn source_taps(d: usize, src_len: usize, dst_len: usize) -> (usize, usize, f32) {
    let s = ((d as f32 + 0.5) * src_len as f32 / dst_len as f32 - 0.5).max(0.0);
    let i0 = (s as usize).min(src_len - 1);
    let i1 = (i0 + 1).min(src_len - 1);
    (i0, i1, s - i0 as f32)
}

/// Resizes `src` (`src_hw = [height, width]`, row-major, u8 grey levels mapped to `[0, 1]` or
/// f32 values) into `dst` (`dst_hw`), bilinearly. Allocation-free.
pub fn resize_bilinear<P: Intensity>(
    src: &[P],
    src_hw: [usize; 2],
    dst: &mut [f32],
    dst_hw: [usize; 2],
) -> Result<(), VisionError> {
    check_size("resize source", src_hw[0], src_hw[1])?;
    check_size("resize destination", dst_hw[0], dst_hw[1])?;
    check_len("resize source", src_hw[0] * src_hw[1], src.len())?;
    check_len("resize destination", dst_hw[0] * dst_hw[1], dst.len())?;
    let [sh, sw] = src_hw;
    let [dh, dw] = dst_hw;
    for (dy, dst_row) in dst.chunks_exact_mut(dw).enumerate() {
        let (y0, y1, fy) = source_taps(dy, sh, dh);
        let (row0, row1) = (&src[y0 * sw..][..sw], &src[y1 * sw..][..sw]);
        for (dx, out) in dst_row.iter_mut().enumerate() {
            let (x0, x1, fx) = source_taps(dx, sw, dw);
            let top = row0[x0].to_f32() * (1.0 - fx) + row0[x1].to_f32() * fx;
            let bottom = row1[x0].to_f32() * (1.0 - fx) + row1[x1].to_f32() * fx;
            *out = top * (1.0 - fy) + bottom * fy;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_averages_two_by_two_blocks() {
        let src: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let mut dst = [0.0f32; 4];
        resize_bilinear(&src, [4, 4], &mut dst, [2, 2]).unwrap();
        // Block (0,0) holds 0, 1, 4, 5.
        assert_eq!(dst, [2.5, 4.5, 10.5, 12.5]);
    }

    #[test]
    fn u8_maps_to_unit_range_and_constant_stays_constant() {
        let src = [255u8; 64 * 64];
        let mut dst = vec![0.0f32; 128 * 128];
        resize_bilinear(&src, [64, 64], &mut dst, [128, 128]).unwrap();
        assert!(dst.iter().all(|&v| (v - 1.0).abs() < 1e-6));
    }

    #[test]
    fn upscaling_a_ramp_interpolates_linearly_inside() {
        let src: Vec<f32> = (0..4).map(|v| v as f32).collect();
        let mut dst = [0.0f32; 8];
        resize_bilinear(&src, [1, 4], &mut dst, [1, 8]).unwrap();
        // Destination 3 maps to source 1.25; the ends clamp.
        assert_eq!(dst, [0.0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.0]);
    }

    #[test]
    fn identity_size_copies() {
        let src: Vec<u8> = (0..=255).collect();
        let mut dst = vec![0.0f32; 256];
        resize_bilinear(&src, [16, 16], &mut dst, [16, 16]).unwrap();
        for (s, d) in src.iter().zip(&dst) {
            assert!((f32::from(*s) / 255.0 - d).abs() < 1e-6);
        }
    }

    #[test]
    fn rejects_mismatched_buffers() {
        let mut dst = [0.0f32; 4];
        assert!(matches!(
            resize_bilinear(&[0u8; 15], [4, 4], &mut dst, [2, 2]),
            Err(VisionError::LengthMismatch { .. })
        ));
        assert!(matches!(
            resize_bilinear(&[0u8; 0], [0, 4], &mut dst, [2, 2]),
            Err(VisionError::EmptyImage { .. })
        ));
    }
}
