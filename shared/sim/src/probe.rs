//! Linear probe geometry.
//!
//! # Probe frame
//! Origin at the centre of the probe face (the tip), metres. `x` lateral in the image plane
//! (image columns increase with `x`), `y` along the scan (elevation, out of the image plane),
//! `z` into the tissue (depth, image rows increase with `z`). A probe standing upright on the
//! arm crest scanning toward the wrist is the rotation by pi about the phantom `y` axis
//! (`z_probe = -z_phantom`, `x_probe = -x_phantom`).
//!
//! # Image frame
//! Pixel `(column, row)` has its centre at probe-frame
//! `x = ((column + 0.5) / width - 0.5) * aperture`, `z = (row + 0.5) / height * depth`. Positions
//! in the image frame in mm are these probe-frame `(x, z)`, so `x = 0` is the image centre line.

use russ_core::validate::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

const MM: f64 = 1e-3;

/// Parameters of the linear probe and its image.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ProbeParams {
    /// Lateral width of the transducer array (= image width), mm.
    pub aperture_mm: f64,
    /// Imaging depth (= image height), mm.
    pub depth_mm: f64,
    /// Image width, pixels (= scan lines).
    pub width_px: usize,
    /// Image height, pixels.
    pub height_px: usize,
    /// Width of the probe face in elevation (along probe `y`), mm.
    pub elevation_mm: f64,
    /// Points sampled across the elevation width per scan line for contact, 1.
    pub elevation_samples: usize,
}

impl Default for ProbeParams {
    fn default() -> Self {
        ProbeParams {
            aperture_mm: 38.0,
            depth_mm: 40.0,
            width_px: 256,
            height_px: 256,
            elevation_mm: 4.0,
            elevation_samples: 5,
        }
    }
}

impl Validate for ProbeParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "aperture_mm"), self.aperture_mm, 10.0, 80.0);
        p.range(key(at, "depth_mm"), self.depth_mm, 10.0, 120.0);
        p.range(key(at, "width_px"), self.width_px, 16, 2048);
        p.range(key(at, "height_px"), self.height_px, 16, 2048);
        p.range(key(at, "elevation_mm"), self.elevation_mm, 0.5, 20.0);
        p.range(key(at, "elevation_samples"), self.elevation_samples, 1, 32);
    }
}

impl ProbeParams {
    /// Lateral pixel size, mm.
    pub fn lateral_pixel_mm(&self) -> f64 {
        self.aperture_mm / self.width_px as f64
    }

    /// Axial pixel size, mm.
    pub fn axial_pixel_mm(&self) -> f64 {
        self.depth_mm / self.height_px as f64
    }

    /// Probe-frame `x` of the centre of scan line `column` out of `lines`, m.
    pub fn line_x_m(&self, column: usize, lines: usize) -> f64 {
        ((column as f64 + 0.5) / lines as f64 - 0.5) * self.aperture_mm * MM
    }

    /// Probe-frame depth `z` of the centre of image row `row`, m.
    pub fn row_depth_m(&self, row: usize) -> f64 {
        (row as f64 + 0.5) * self.axial_pixel_mm() * MM
    }

    /// Probe-frame `y` of elevation sample `k`, m.
    pub fn elevation_y_m(&self, k: usize) -> f64 {
        ((k as f64 + 0.5) / self.elevation_samples as f64 - 0.5) * self.elevation_mm * MM
    }

    /// Converts image-frame mm `(x, z)` to pixel coordinates `(column, row)` (continuous, pixel
    /// centres at integer + 0.5).
    pub fn mm_to_px(&self, x_mm: f64, z_mm: f64) -> (f64, f64) {
        (
            (x_mm / self.aperture_mm + 0.5) * self.width_px as f64,
            z_mm / self.axial_pixel_mm(),
        )
    }

    /// Converts pixel coordinates `(column, row)` to image-frame mm `(x, z)`.
    pub fn px_to_mm(&self, col: f64, row: f64) -> (f64, f64) {
        (
            (col / self.width_px as f64 - 0.5) * self.aperture_mm,
            row * self.axial_pixel_mm(),
        )
    }
}
