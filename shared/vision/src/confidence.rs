//! Scan-line confidence map and confidence-weighted centreline (paper III-C).
//!
//! Per column (scan line) `X`, with `f(I) = I^2` and `I` in `[0, 1]`:
//! ```text
//! C(X, Y) = 1 - sum_{y < Y} f(I(X, y)) / sum_{all y} f(I(X, y))
//! x_c     = sum_{Omega} x C y / sum_{Omega} C y        (Omega: the region of interest)
//! d_c     = x_c - X_c                                    (X_c = width / 2, the image centreline)
//! theta_c = atan(d_c / R)                                (R = 0.10 m)
//! ```
//! The discrete cumulative sum is exclusive (`y < Y`), so the row at the transducer has full
//! confidence 1 and confidence falls as the column's signal energy is used up with depth.
//! Coordinates are pixel centres (`x = column + 0.5`, `y = row + 0.5`, `y` measured from the top
//! row, i.e. from the transducer), so the depth weight `y` never vanishes.
//!
//! A column with (almost) no signal at all, such as a scan line whose piece of the transducer has
//! lost contact, would make the ratio `0 / 0`. Its confidence is defined as 0 everywhere: there is
//! nothing to trust in it. "Almost" is a mean `f(I)` below `dark_column_mean_energy`, because the
//! ratio is scale-invariant and would otherwise give a noise-only column full confidence.
//!
//! Cost: two row-major passes over the image, `O(width * height)`, no allocation per frame.

use crate::error::{VisionError, check_len, check_params, check_size};
use crate::pixel::Intensity;
use russ_core::validate::{Problems, Validate, key};

/// Parameters of the confidence-driven orientation correction (config section
/// `vision.confidence`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConfidenceParams {
    /// Radius of curvature `R` of `theta_c = atan(d_c / R)`, m. Default 0.10 (the paper's
    /// empirical choice: smaller values made the motion fluctuate).
    pub radius_of_curvature_m: f64,
    /// Top edge of the region `Omega`, as a fraction of the image height (0 = transducer). Default 0.
    pub roi_top_frac: f64,
    /// Bottom edge of `Omega`, fraction of the height, exclusive. Default 1.
    pub roi_bottom_frac: f64,
    /// Left edge of `Omega`, fraction of the width. Default 0.
    pub roi_left_frac: f64,
    /// Right edge of `Omega`, fraction of the width, exclusive. Default 1.
    pub roi_right_frac: f64,
    /// A column whose mean `f(I) = I^2` is below this is treated as carrying no signal
    /// (confidence 0), dimensionless in `[0, 1]`. Default 1e-4 (an RMS intensity of 0.01, about
    /// 2.5 grey levels of 255).
    pub dark_column_mean_energy: f64,
}

impl Default for ConfidenceParams {
    fn default() -> Self {
        Self {
            radius_of_curvature_m: 0.10,
            roi_top_frac: 0.0,
            roi_bottom_frac: 1.0,
            roi_left_frac: 0.0,
            roi_right_frac: 1.0,
            dark_column_mean_energy: 1e-4,
        }
    }
}

impl Validate for ConfidenceParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(
            key(at, "radius_of_curvature_m"),
            self.radius_of_curvature_m,
            1e-3,
            10.0,
        );
        for (name, value) in [
            ("roi_top_frac", self.roi_top_frac),
            ("roi_bottom_frac", self.roi_bottom_frac),
            ("roi_left_frac", self.roi_left_frac),
            ("roi_right_frac", self.roi_right_frac),
        ] {
            problems.range(key(at, name), value, 0.0, 1.0);
        }
        if self.roi_top_frac >= self.roi_bottom_frac {
            problems.push(
                key(at, "roi_bottom_frac"),
                self.roi_bottom_frac,
                format!("a value > roi_top_frac = {}", self.roi_top_frac),
            );
        }
        if self.roi_left_frac >= self.roi_right_frac {
            problems.push(
                key(at, "roi_right_frac"),
                self.roi_right_frac,
                format!("a value > roi_left_frac = {}", self.roi_left_frac),
            );
        }
        problems.range(
            key(at, "dark_column_mean_energy"),
            self.dark_column_mean_energy,
            0.0,
            1.0,
        );
    }
}

/// The confidence-weighted centreline of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfidenceResult {
    /// Confidence-weighted centreline `x_c`, px (pixel-centre coordinates, 0 = left edge).
    pub x_c_px: f32,
    /// `d_c = x_c - X_c` converted to mm; positive when the confident part lies right of centre.
    pub d_c_mm: f32,
    /// Correction angle `theta_c = atan(d_c / R)`, rad, same sign as `d_c`.
    pub theta_c_rad: f32,
    /// Mean confidence over the region, in `[0, 1]`. 0 means no usable signal at all (probe off
    /// the skin); then `x_c = X_c` and `d_c = theta_c = 0`, since there is no tilt to infer.
    pub mean_confidence: f32,
}

/// Computes confidence maps of one image size; owns the map and the per-column scratch.
#[derive(Debug, Clone)]
pub struct ConfidenceMapper {
    height: usize,
    width: usize,
    radius_of_curvature_m: f64,
    dark_column_total: f64,
    /// Region rows `[top, bottom)` and columns `[left, right)`, px.
    rows: [usize; 2],
    cols: [usize; 2],
    /// The confidence map; during [`compute`](Self::compute) first the pixel energies.
    map: Vec<f32>,
    /// Column energy totals in pass 1, cumulative energies in pass 2.
    column_total: Vec<f32>,
    column_base: Vec<f32>,
    column_inverse_total: Vec<f32>,
}

/// `I` in `[0, 1]`: u8 grey levels / 255, f32 clamped, NaN as 0.
fn clamped_intensity<P: Intensity>(p: P) -> f32 {
    let i = p.to_f32();
    if i.is_nan() { 0.0 } else { i.clamp(0.0, 1.0) }
}

/// Pixel range `[lo, hi)` of a fractional range of `n` pixels, never empty.
fn frac_range(lo: f64, hi: f64, n: usize) -> [usize; 2] {
    let start = ((lo * n as f64).round() as usize).min(n - 1);
    let end = ((hi * n as f64).round() as usize).clamp(start + 1, n);
    [start, end]
}

impl ConfidenceMapper {
    /// A mapper for `height x width` frames with `params` (validated here).
    pub fn new(
        height: usize,
        width: usize,
        params: &ConfidenceParams,
    ) -> Result<Self, VisionError> {
        check_size("confidence map", height, width)?;
        check_params(params, "confidence")?;
        Ok(Self {
            height,
            width,
            radius_of_curvature_m: params.radius_of_curvature_m,
            dark_column_total: params.dark_column_mean_energy * height as f64,
            rows: frac_range(params.roi_top_frac, params.roi_bottom_frac, height),
            cols: frac_range(params.roi_left_frac, params.roi_right_frac, width),
            map: vec![0.0; height * width],
            column_total: vec![0.0; width],
            column_base: vec![0.0; width],
            column_inverse_total: vec![0.0; width],
        })
    }

    /// The confidence map of the last frame, row-major `height * width`, values in `[0, 1]`.
    pub fn map(&self) -> &[f32] {
        &self.map
    }

    /// Computes the map of `pixels` (row-major `height * width`, u8 grey levels or f32
    /// intensities, clamped to `[0, 1]` with NaN as 0 so one bad pixel cannot poison the map) and
    /// its centreline; `pixel_spacing_x_mm` is the lateral pixel
    /// size used to express `d_c` in mm.
    pub fn compute<P: Intensity>(
        &mut self,
        pixels: &[P],
        pixel_spacing_x_mm: f64,
    ) -> Result<ConfidenceResult, VisionError> {
        check_len(
            "confidence map frame",
            self.height * self.width,
            pixels.len(),
        )?;
        if !(pixel_spacing_x_mm.is_finite() && pixel_spacing_x_mm > 0.0) {
            return Err(VisionError::NotPositive {
                what: "pixel spacing x (mm)",
                value: pixel_spacing_x_mm,
            });
        }
        let w = self.width;
        // Pass 1: the energy f(I) = I^2 of every pixel, kept in `map` for pass 2, and the total
        // of every column.
        self.column_total.fill(0.0);
        for (row, energy_row) in pixels.chunks_exact(w).zip(self.map.chunks_exact_mut(w)) {
            for ((total, &p), e) in self.column_total.iter_mut().zip(row).zip(energy_row) {
                let i = clamped_intensity(p);
                *e = i * i;
                *total += *e;
            }
        }
        // Per column: C = base - cumulative * inverse_total, with base 1 for a column with
        // signal and 0 (and inverse 0) for a dark one, whose confidence is 0 everywhere.
        for ((total, base), inverse) in self
            .column_total
            .iter()
            .zip(self.column_base.iter_mut())
            .zip(self.column_inverse_total.iter_mut())
        {
            let has_signal = f64::from(*total) > self.dark_column_total && *total > 0.0;
            (*base, *inverse) = if has_signal {
                (1.0, 1.0 / *total)
            } else {
                (0.0, 0.0)
            };
        }
        // Pass 2: the exclusive cumulative energy turns into confidence in place; the region's
        // sums use that the depth weight y is constant along a row.
        self.column_total.fill(0.0);
        let cumulative = &mut self.column_total;
        let [left, right] = self.cols;
        let column_centres = (left..right).map(|c| c as f32 + 0.5);
        let (mut weighted_x, mut weight, mut confidence_sum) = (0.0f64, 0.0f64, 0.0f64);
        for (r, map_row) in self.map.chunks_exact_mut(w).enumerate() {
            for (((m, cum), base), inverse) in map_row
                .iter_mut()
                .zip(cumulative.iter_mut())
                .zip(&self.column_base)
                .zip(&self.column_inverse_total)
            {
                let energy = *m;
                *m = (base - *cum * inverse).max(0.0);
                *cum += energy;
            }
            if (self.rows[0]..self.rows[1]).contains(&r) {
                let region = &map_row[left..right];
                let row_sum: f32 = region.iter().sum();
                let row_x: f32 = region
                    .iter()
                    .zip(column_centres.clone())
                    .map(|(c, x)| c * x)
                    .sum();
                let y = r as f64 + 0.5;
                weighted_x += y * f64::from(row_x);
                weight += y * f64::from(row_sum);
                confidence_sum += f64::from(row_sum);
            }
        }
        let region_px = ((self.rows[1] - self.rows[0]) * (self.cols[1] - self.cols[0])) as f64;
        let centre_x = w as f64 / 2.0;
        let x_c = if weight > 0.0 {
            weighted_x / weight
        } else {
            centre_x
        };
        let d_c_mm = (x_c - centre_x) * pixel_spacing_x_mm;
        Ok(ConfidenceResult {
            x_c_px: x_c as f32,
            d_c_mm: d_c_mm as f32,
            theta_c_rad: (d_c_mm * 1e-3 / self.radius_of_curvature_m).atan() as f32,
            mean_confidence: (confidence_sum / region_px) as f32,
        })
    }
}
