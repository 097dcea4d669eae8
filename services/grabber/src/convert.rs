//! Frame conversion for captured video: region of interest, grey levels, resizing.
//!
//! A UVC grabber delivers the whole scanner screen (`YUYV` or `GREY`); the B-mode image is a
//! rectangle inside it. [`convert_frame`] crops that rectangle, takes the luma (the scanner's
//! B-mode display is grey, so the luma is the displayed intensity) and resizes it bilinearly
//! to the configured frame size, straight into the output buffer (no allocation).

use russ_config::{Roi, V4l2Format};
use thiserror::Error;

/// Why a captured buffer cannot be converted.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum ConvertError {
    #[error(
        "captured buffer has {got} bytes, a {width}x{height} {format:?} frame needs {expected}"
    )]
    BufferSize {
        format: V4l2Format,
        width: usize,
        height: usize,
        got: usize,
        expected: usize,
    },
    #[error("region of interest {roi:?} does not fit in the {width}x{height} captured frame")]
    RoiOutside {
        roi: Roi,
        width: usize,
        height: usize,
    },
    #[error("output buffer has {got} pixels, {expected} expected")]
    OutputSize { got: usize, expected: usize },
}

/// A captured frame as the device delivers it.
#[derive(Debug, Clone, Copy)]
pub struct RawFrame<'a> {
    pub format: V4l2Format,
    pub width: usize,
    pub height: usize,
    /// Bytes per row (the driver may pad rows).
    pub stride: usize,
    pub data: &'a [u8],
}

impl RawFrame<'_> {
    fn bytes_per_pixel(&self) -> usize {
        match self.format {
            V4l2Format::Yuyv => 2,
            V4l2Format::Grey => 1,
        }
    }

    /// Grey level of pixel `(x, y)`; YUYV stores luma in every even byte.
    #[inline]
    fn luma(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.stride + x * self.bytes_per_pixel()]
    }
}

/// The ROI in pixels, with zero width/height meaning "to the edge"; checked against the frame.
pub fn resolve_roi(
    roi: &Roi,
    width: usize,
    height: usize,
) -> Result<(usize, usize, usize, usize), ConvertError> {
    let (x, y) = (roi.x as usize, roi.y as usize);
    let w = if roi.width == 0 {
        width.saturating_sub(x)
    } else {
        roi.width as usize
    };
    let h = if roi.height == 0 {
        height.saturating_sub(y)
    } else {
        roi.height as usize
    };
    if w == 0 || h == 0 || x + w > width || y + h > height {
        return Err(ConvertError::RoiOutside {
            roi: *roi,
            width,
            height,
        });
    }
    Ok((x, y, w, h))
}

/// Checks that `raw` holds a whole frame and that `roi` fits in it; returns the resolved ROI
/// `(x, y, width, height)`.
pub fn check_frame(
    raw: &RawFrame,
    roi: &Roi,
) -> Result<(usize, usize, usize, usize), ConvertError> {
    let min_stride = raw.width * raw.bytes_per_pixel();
    let expected = if raw.height == 0 {
        0
    } else {
        raw.stride.max(min_stride) * (raw.height - 1) + min_stride
    };
    if raw.stride < min_stride || raw.data.len() < expected {
        return Err(ConvertError::BufferSize {
            format: raw.format,
            width: raw.width,
            height: raw.height,
            got: raw.data.len(),
            expected,
        });
    }
    resolve_roi(roi, raw.width, raw.height)
}

/// Crops `roi` out of `raw`, converts to grey and resizes bilinearly (pixel centres aligned)
/// into `out` (`out_width x out_height`, row-major). Writes nothing on error.
pub fn convert_frame(
    raw: &RawFrame,
    roi: &Roi,
    out: &mut [u8],
    out_width: usize,
    out_height: usize,
) -> Result<(), ConvertError> {
    if out.len() != out_width * out_height {
        return Err(ConvertError::OutputSize {
            got: out.len(),
            expected: out_width * out_height,
        });
    }
    let (x0, y0, w, h) = check_frame(raw, roi)?;
    resample(
        |x, y| raw.luma(x0 + x, y0 + y),
        (w, h),
        out,
        (out_width, out_height),
    );
    Ok(())
}

/// Bilinear resize of a grey image (`src` row-major, `src_size = (width, height)`) into `out`.
pub fn resize_gray(src: &[u8], src_size: (usize, usize), out: &mut [u8], out_size: (usize, usize)) {
    debug_assert_eq!(src.len(), src_size.0 * src_size.1);
    debug_assert_eq!(out.len(), out_size.0 * out_size.1);
    resample(|x, y| src[y * src_size.0 + x], src_size, out, out_size);
}

/// Bilinear resampling of the `(w, h)` image `at(x, y)` onto `out`, pixel centres aligned, edges
/// clamped. Identical sizes copy exactly.
fn resample(
    at: impl Fn(usize, usize) -> u8,
    (w, h): (usize, usize),
    out: &mut [u8],
    (ow, oh): (usize, usize),
) {
    let sx = w as f32 / ow as f32;
    let sy = h as f32 / oh as f32;
    // Source coordinate of an output pixel centre, clamped into the source's sample range.
    let source = |i: usize, scale: f32, n: usize| {
        let s = ((i as f32 + 0.5) * scale - 0.5).clamp(0.0, (n - 1) as f32);
        let i0 = s as usize;
        (i0, (i0 + 1).min(n - 1), s - i0 as f32)
    };
    for (oy, row) in out.chunks_exact_mut(ow).enumerate() {
        let (y0, y1, fy) = source(oy, sy, h);
        for (ox, px) in row.iter_mut().enumerate() {
            let (x0, x1, fx) = source(ox, sx, w);
            let top = at(x0, y0) as f32 * (1.0 - fx) + at(x1, y0) as f32 * fx;
            let bottom = at(x0, y1) as f32 * (1.0 - fx) + at(x1, y1) as f32 * fx;
            *px = (top * (1.0 - fy) + bottom * fy).round() as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A YUYV frame whose luma is `f(x, y)` and whose chroma bytes are a constant that must not
    /// leak into the grey levels.
    fn yuyv(width: usize, height: usize, stride: usize, f: impl Fn(usize, usize) -> u8) -> Vec<u8> {
        let mut data = vec![0u8; stride * height];
        for y in 0..height {
            for x in 0..width {
                data[y * stride + 2 * x] = f(x, y);
                data[y * stride + 2 * x + 1] = 200;
            }
        }
        data
    }

    #[test]
    fn yuyv_roi_same_size_is_the_exact_luma() {
        let (w, h, stride) = (8, 6, 20);
        let data = yuyv(w, h, stride, |x, y| (10 * x + y) as u8);
        let raw = RawFrame {
            format: V4l2Format::Yuyv,
            width: w,
            height: h,
            stride,
            data: &data,
        };
        let roi = Roi {
            x: 2,
            y: 1,
            width: 4,
            height: 3,
        };
        let mut out = vec![0u8; 12];
        convert_frame(&raw, &roi, &mut out, 4, 3).unwrap();
        let expected: Vec<u8> = (1..4)
            .flat_map(|y| (2..6).map(move |x| (10 * x + y) as u8))
            .collect();
        assert_eq!(out, expected);
    }

    #[test]
    fn grey_full_frame_downscale_averages() {
        // 4x2 -> 2x1: every output pixel sits between four source pixels.
        let data = [0u8, 100, 50, 150, 100, 200, 150, 250];
        let raw = RawFrame {
            format: V4l2Format::Grey,
            width: 4,
            height: 2,
            stride: 4,
            data: &data,
        };
        let mut out = [0u8; 2];
        convert_frame(&raw, &Roi::default(), &mut out, 2, 1).unwrap();
        assert_eq!(out, [100, 150]);
    }

    #[test]
    fn upscale_is_monotonic_on_a_ramp() {
        let src: Vec<u8> = (0..4).map(|x| x * 80).collect();
        let mut out = vec![0u8; 16];
        resize_gray(&src, (4, 1), &mut out, (16, 1));
        assert!(out.windows(2).all(|p| p[0] <= p[1]), "{out:?}");
        assert_eq!((out[0], out[15]), (0, 240));
    }

    #[test]
    fn bad_buffers_and_rois_are_named() {
        let data = vec![0u8; 10];
        let raw = RawFrame {
            format: V4l2Format::Yuyv,
            width: 4,
            height: 2,
            stride: 8,
            data: &data,
        };
        let mut out = [0u8; 4];
        assert!(matches!(
            convert_frame(&raw, &Roi::default(), &mut out, 2, 2),
            Err(ConvertError::BufferSize {
                got: 10,
                expected: 16,
                ..
            })
        ));
        let data = vec![0u8; 16];
        let raw = RawFrame { data: &data, ..raw };
        let roi = Roi {
            x: 3,
            y: 0,
            width: 2,
            height: 0,
        };
        let err = convert_frame(&raw, &roi, &mut out, 2, 2).unwrap_err();
        assert!(matches!(err, ConvertError::RoiOutside { .. }), "{err}");
        assert!(matches!(
            convert_frame(&raw, &Roi::default(), &mut out[..3], 2, 2),
            Err(ConvertError::OutputSize {
                got: 3,
                expected: 4
            })
        ));
    }
}
