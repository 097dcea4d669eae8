//! Raw gaze heatmaps: the gaze points of one frame interval set to one on an image-sized grid,
//! convolved with the paper's all-ones kernel and normalised to `[0, 1]`.
//!
//! The paper defines the kernel as 30 x 30 at 256 x 256. At other resolutions it is scaled with
//! the image: each side is `round(30 * side_px / 256)` (half away from zero, at least 1), which
//! gives 15 at 128 and 8 at 64.
//!
//! The convolution uses the anchor of OpenCV's `filter2D` and of SciPy's
//! `convolve2d(mode="same")`: output `(r, c)` is the sum of the grid over rows
//! `r - kh/2 ..= r - kh/2 + kh - 1` and columns `c - kw/2 ..= c - kw/2 + kw - 1` (integer
//! division). The grid is the plane, not only the image: a point up to `k/2` px before the
//! image or `k - 1 - k/2` px after it still puts the part of its kernel that overlaps the image
//! on the map, as the same point would on a larger screen. With every point on the image this is
//! either library with zero padding; with points off it, a Python reimplementation pads the
//! grid by `k/2` before and `k - 1 - k/2` after each side, convolves and crops.
//! It is computed with two running-sum passes (rows, then columns) over integer counts, so the
//! cost is `O(h * w)` whatever the kernel size, and the box sums are exact.

use crate::error::{VisionError, check_len, check_params};
use russ_core::validate::{Problems, Validate, key};

/// Image side at which the paper defines its kernel, px.
pub const REFERENCE_SIDE_PX: usize = 256;
/// Side of the paper's all-ones kernel at [`REFERENCE_SIDE_PX`], px.
pub const PAPER_KERNEL_PX: usize = 30;

/// Largest heatmap side accepted, px (keeps the integer box sums far from overflow).
const MAX_SIDE_PX: usize = 4096;

/// Kernel side for an image side of `side_px`, scaled from `reference_kernel_px` at 256 px.
pub fn scaled_kernel_px(reference_kernel_px: usize, side_px: usize) -> usize {
    let scaled = reference_kernel_px as f64 * side_px as f64 / REFERENCE_SIDE_PX as f64;
    (scaled.round() as usize).max(1)
}

/// How far past a gaze point its heatmap's centroid lies along a side whose kernel is
/// `kernel_px`, px: with the anchor of the module doc an even kernel reaches one pixel further
/// after its anchor than before it, so the heatmap of a point lies half a pixel past the
/// point (a point anywhere in pixel `p` is at `p + 0.5` on average, its heatmap's centroid at
/// `p + 1`); an odd kernel is centred on the point. Every heatmap of this renderer, the pseudo
/// heatmaps included, lies this far past what it marks.
pub fn centroid_shift_px(kernel_px: usize) -> f32 {
    if kernel_px.is_multiple_of(2) {
        0.5
    } else {
        0.0
    }
}

/// Size of the raw gaze heatmap and its kernel (config section of the gaze service).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeatmapParams {
    /// Heatmap height, px (rows). Default 64, the `lite` estimator's history size.
    pub height_px: usize,
    /// Heatmap width, px (columns). Default 64.
    pub width_px: usize,
    /// Kernel side at a 256 x 256 image, px; scaled to the heatmap size. Default 30 (the paper).
    pub reference_kernel_px: usize,
}

impl Default for HeatmapParams {
    fn default() -> Self {
        Self {
            height_px: 64,
            width_px: 64,
            reference_kernel_px: PAPER_KERNEL_PX,
        }
    }
}

impl Validate for HeatmapParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(key(at, "height_px"), self.height_px, 1, MAX_SIDE_PX);
        problems.range(key(at, "width_px"), self.width_px, 1, MAX_SIDE_PX);
        problems.range(
            key(at, "reference_kernel_px"),
            self.reference_kernel_px,
            1,
            REFERENCE_SIDE_PX,
        );
    }
}

/// Renders raw gaze heatmaps of one size; owns the scratch so rendering never allocates.
#[derive(Debug, Clone)]
pub struct GazeHeatmapper {
    height: usize,
    width: usize,
    kernel_h: usize,
    kernel_w: usize,
    /// 1 where at least one point fell in the pixel, on the heatmap grown by the kernel's
    /// reach on every side ([`Self::padded`]): a point just off the image still puts the part
    /// of its kernel that overlaps the image on the map.
    grid: Vec<u8>,
    /// Horizontal box sums of `grid`.
    row_sums: Vec<u32>,
    /// Running vertical sums of `row_sums`, one per column.
    column_window: Vec<u32>,
    /// Box sums over the padded grid; the heatmap is its crop.
    padded_out: Vec<f32>,
}

impl GazeHeatmapper {
    /// A renderer for `params` (validated here).
    pub fn new(params: &HeatmapParams) -> Result<Self, VisionError> {
        check_params(params, "heatmap")?;
        let (h, w) = (params.height_px, params.width_px);
        let (kh, kw) = (
            scaled_kernel_px(params.reference_kernel_px, h),
            scaled_kernel_px(params.reference_kernel_px, w),
        );
        let padded = (h + kh - 1) * (w + kw - 1);
        Ok(Self {
            height: h,
            width: w,
            kernel_h: kh,
            kernel_w: kw,
            grid: vec![0; padded],
            row_sums: vec![0; padded],
            column_window: vec![0; w + kw - 1],
            padded_out: vec![0.0; padded],
        })
    }

    /// How far off the map, px `[x, y]`, a point may lie and still reach it: the kernel spans
    /// `k/2` pixels before its point and `k - 1 - k/2` after it.
    pub fn reach_px(&self) -> [f32; 2] {
        [(self.kernel_w / 2) as f32, (self.kernel_h / 2) as f32]
    }

    /// The padded grid: `[rows, columns]` and the heatmap's origin in it, `[row, column]`.
    /// With the anchor of the module doc the output at `i` sums the grid over
    /// `i - k/2 ..= i - k/2 + k - 1`, so the points that reach the image lie `k/2` before it to
    /// `k - 1 - k/2` after it along each side.
    fn padded(&self) -> ([usize; 2], [usize; 2]) {
        let (kh, kw) = (self.kernel_h, self.kernel_w);
        (
            [self.height + kh - 1, self.width + kw - 1],
            [kh / 2, kw / 2],
        )
    }

    /// Heatmap height, px.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Heatmap width, px.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Kernel size `[rows, columns]`, px.
    pub fn kernel_px(&self) -> [usize; 2] {
        [self.kernel_h, self.kernel_w]
    }

    /// Renders the heatmap of `points_px` (`[x, y]` continuous pixel coordinates of this heatmap)
    /// into `out` (`height * width`, row-major) and returns how many points reach the image.
    ///
    /// A point sets its pixel `(floor(y), floor(x))` to one; several points in one pixel count
    /// once (the paper sets sampled points "to one"). The convolution is taken over the plane,
    /// not only the image: a point off the image whose kernel still overlaps it (the gaze on a
    /// vessel at the image's edge, a tracker's error beyond it) puts that overlap on the map,
    /// as a point inside near the edge does. Non-finite points and points whose kernel misses
    /// the image are skipped. With no point reaching the image `out` is all zero ("no
    /// attention"); otherwise the map's maximum is one.
    pub fn render(
        &mut self,
        points_px: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<usize, VisionError> {
        check_len("heatmap output", self.height * self.width, out.len())?;
        let ([ph, pw], [top, left]) = self.padded();
        self.grid.fill(0);
        let mut reaching = 0;
        let mut point_rows = [usize::MAX, 0];
        for &[x, y] in points_px {
            // Grid coordinates; `>= 0.0` is false for NaN, which is skipped with the points
            // out of reach.
            let (gx, gy) = (x.floor() + left as f32, y.floor() + top as f32);
            if gx >= 0.0 && gy >= 0.0 && gx < pw as f32 && gy < ph as f32 {
                let row = gy as usize;
                self.grid[row * pw + gx as usize] = 1;
                point_rows = [point_rows[0].min(row), point_rows[1].max(row)];
                reaching += 1;
            }
        }
        if reaching == 0 {
            out.fill(0.0);
            return Ok(0);
        }
        let [first_row, last_row] = box_sum_same(
            &self.grid,
            [ph, pw],
            [self.kernel_h, self.kernel_w],
            point_rows,
            &mut self.row_sums,
            &mut self.column_window,
            &mut self.padded_out,
        );
        // The image's rows that may be non-zero, cropped out of the padded sums (every
        // point kept reaches at least one of them, so the crop's maximum is positive).
        let first = first_row.max(top) - top;
        let last = last_row.min(top + self.height - 1) - top;
        out.fill(0.0);
        let mut max = 0.0f32;
        for r in first..=last {
            let src = &self.padded_out[(r + top) * pw + left..][..self.width];
            out[r * self.width..][..self.width].copy_from_slice(src);
            max = src.iter().fold(max, |m, &v| m.max(v));
        }
        let scale = 1.0 / max;
        for v in out[first * self.width..(last + 1) * self.width].iter_mut() {
            *v *= scale;
        }
        Ok(reaching)
    }
}

/// Box sum of `grid` over a `kernel` window with the "same" anchor described in the module doc,
/// written to `out` as f32; returns the output rows `[first, last]` that may be non-zero. Only grid rows `point_rows[0] ..=
/// point_rows[1]` may hold points: the sums are computed for them and the output rows they
/// reach, the rest of `out` is zero (a frame's gaze covers a small part of the image).
/// Scratch: `row_sums` (h * w) and `column_window` (w).
fn box_sum_same(
    grid: &[u8],
    [h, w]: [usize; 2],
    [kh, kw]: [usize; 2],
    point_rows: [usize; 2],
    row_sums: &mut [u32],
    column_window: &mut [u32],
    out: &mut [f32],
) -> [usize; 2] {
    let [first, last] = point_rows;
    // Window of output index i: input i - before ..= i + after.
    let (before_w, after_w) = (kw / 2, kw - 1 - kw / 2);
    let grid_rows = grid.chunks_exact(w).zip(row_sums.chunks_exact_mut(w));
    for (src, dst) in grid_rows.skip(first).take(last + 1 - first) {
        let mut sum: u32 = src[..after_w.min(w)].iter().map(|&v| u32::from(v)).sum();
        for c in 0..w {
            if c + after_w < w {
                sum += u32::from(src[c + after_w]);
            }
            if c > before_w {
                sum -= u32::from(src[c - before_w - 1]);
            }
            dst[c] = sum;
        }
    }
    let (before_h, after_h) = (kh / 2, kh - 1 - kh / 2);
    // Output rows whose window reaches a point row.
    let out_first = first.saturating_sub(after_h);
    let out_last = (last + before_h).min(h - 1);
    out[..out_first * w].fill(0.0);
    out[(out_last + 1) * w..].fill(0.0);
    let has_points = |row: usize| (first..=last).contains(&row);
    // Adds (or, with `add` false, subtracts) the horizontal sums of `row` to the window.
    let add_row = |window: &mut [u32], row: usize, add: bool| {
        let values = &row_sums[row * w..][..w];
        for (acc, &v) in window.iter_mut().zip(values) {
            if add {
                *acc += v;
            } else {
                *acc -= v;
            }
        }
    };
    // The window of `out_first` minus its last row, which the loop adds.
    column_window.fill(0);
    for row in out_first.saturating_sub(before_h)..(out_first + after_h).min(h) {
        if has_points(row) {
            add_row(column_window, row, true);
        }
    }
    for r in out_first..=out_last {
        if r + after_h < h && has_points(r + after_h) {
            add_row(column_window, r + after_h, true);
        }
        if r > before_h && has_points(r - before_h - 1) {
            add_row(column_window, r - before_h - 1, false);
        }
        for (o, &acc) in out[r * w..][..w].iter_mut().zip(column_window.iter()) {
            *o = acc as f32;
        }
    }
    [out_first, out_last]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_scales_with_the_image() {
        assert_eq!(scaled_kernel_px(30, 256), 30);
        assert_eq!(scaled_kernel_px(30, 128), 15);
        assert_eq!(scaled_kernel_px(30, 64), 8);
        assert_eq!(scaled_kernel_px(30, 4), 1);
    }

    #[test]
    fn a_points_heatmap_lies_the_centroid_shift_past_the_point_with_even_and_odd_kernels() {
        // 30 at 64 px is 8 (even), 28 at 64 px is 7 (odd).
        for (reference, kernel, shift) in [(30, 8, 0.5), (28, 7, 0.0)] {
            let mut hm = GazeHeatmapper::new(&HeatmapParams {
                reference_kernel_px: reference,
                ..HeatmapParams::default()
            })
            .unwrap();
            assert_eq!(hm.kernel_px(), [kernel, kernel]);
            assert_eq!(centroid_shift_px(kernel), shift);
            // Points spread evenly over pixel (20, 30): on average at its centre.
            let points: Vec<[f32; 2]> = (0..16)
                .map(|i| {
                    [
                        20.0 + (i % 4) as f32 * 0.25 + 0.125,
                        30.0 + (i / 4) as f32 * 0.25 + 0.125,
                    ]
                })
                .collect();
            let mut out = vec![0.0; 64 * 64];
            hm.render(&points, &mut out).unwrap();
            let (mut m, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for (i, &v) in out.iter().enumerate() {
                m += v;
                sx += v * ((i % 64) as f32 + 0.5);
                sy += v * ((i / 64) as f32 + 0.5);
            }
            let centroid = [sx / m, sy / m];
            for (c, p) in centroid.into_iter().zip([20.5, 30.5]) {
                assert!(
                    (c - p - shift).abs() < 1e-4,
                    "kernel {kernel}: {centroid:?}"
                );
            }
        }
    }

    #[test]
    fn rejects_bad_params_naming_the_key() {
        let err = GazeHeatmapper::new(&HeatmapParams {
            width_px: 0,
            ..HeatmapParams::default()
        })
        .unwrap_err();
        assert!(err.to_string().contains("heatmap.width_px"), "{err}");
    }

    #[test]
    fn rejects_wrong_output_length() {
        let mut hm = GazeHeatmapper::new(&HeatmapParams::default()).unwrap();
        let mut out = vec![0.0; 10];
        assert!(matches!(
            hm.render(&[[1.0, 1.0]], &mut out),
            Err(VisionError::LengthMismatch { .. })
        ));
    }
}
