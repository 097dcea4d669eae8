//! Screen -> image mapping: where the B-mode image sits on the operator's screen.

use russ_core::validate::{Problems, Validate, key};

/// The image's rectangle on the screen, in normalised screen coordinates (0..1, origin top-left,
/// y down), as laid out by the operator's display (config section `gaze.screen`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScreenMappingParams {
    /// Left edge of the image, fraction of the screen width. Default 0.25.
    pub image_left: f64,
    /// Top edge of the image, fraction of the screen height. Default 0.1.
    pub image_top: f64,
    /// Image width, fraction of the screen width. Default 0.5.
    pub image_width: f64,
    /// Image height, fraction of the screen height. Default 0.8 (a square image on a 16:10
    /// screen: 0.5 * 16 = 0.8 * 10).
    pub image_height: f64,
}

impl Default for ScreenMappingParams {
    fn default() -> Self {
        Self {
            image_left: 0.25,
            image_top: 0.1,
            image_width: 0.5,
            image_height: 0.8,
        }
    }
}

impl Validate for ScreenMappingParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(key(at, "image_left"), self.image_left, 0.0, 1.0);
        problems.range(key(at, "image_top"), self.image_top, 0.0, 1.0);
        problems.range(key(at, "image_width"), self.image_width, 1e-3, 1.0);
        problems.range(key(at, "image_height"), self.image_height, 1e-3, 1.0);
        // The small tolerance lets a full-screen layout (0 + 1) through despite rounding.
        if self.image_left + self.image_width > 1.0 + 1e-9 {
            problems.push(
                key(at, "image_width"),
                self.image_width,
                format!("at most 1 - image_left = {}", 1.0 - self.image_left),
            );
        }
        if self.image_top + self.image_height > 1.0 + 1e-9 {
            problems.push(
                key(at, "image_height"),
                self.image_height,
                format!("at most 1 - image_top = {}", 1.0 - self.image_top),
            );
        }
    }
}

/// Maps normalised screen coordinates to continuous pixel coordinates `[x, y]` of an image grid
/// of `width_px x height_px` (the frame's, or directly the heatmap's), and back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenMapping {
    origin: [f64; 2],
    /// Pixels per unit of normalised screen coordinate, `[x, y]`.
    scale: [f64; 2],
    size_px: [f64; 2],
}

impl ScreenMapping {
    /// The mapping for `params` onto a `width_px x height_px` grid. `params` must be valid
    /// (see [`Validate`]); the sizes must be at least 1.
    pub fn new(params: &ScreenMappingParams, width_px: usize, height_px: usize) -> Self {
        let size_px = [width_px.max(1) as f64, height_px.max(1) as f64];
        Self {
            origin: [params.image_left, params.image_top],
            scale: [
                size_px[0] / params.image_width,
                size_px[1] / params.image_height,
            ],
            size_px,
        }
    }

    /// Pixel coordinates of a screen point, or `None` when it falls off the image
    /// (outside `[0, width) x [0, height)`).
    pub fn to_pixel(&self, screen_xy: [f32; 2]) -> Option<[f32; 2]> {
        let x = (f64::from(screen_xy[0]) - self.origin[0]) * self.scale[0];
        let y = (f64::from(screen_xy[1]) - self.origin[1]) * self.scale[1];
        let inside = (0.0..self.size_px[0]).contains(&x) && (0.0..self.size_px[1]).contains(&y);
        inside.then_some([x as f32, y as f32])
    }

    /// Screen coordinates of a pixel point (the inverse of [`to_pixel`](Self::to_pixel), also
    /// for points off the image), used to feed simulated gaze through the tracker path.
    pub fn to_screen(&self, pixel_xy: [f32; 2]) -> [f32; 2] {
        [
            (f64::from(pixel_xy[0]) / self.scale[0] + self.origin[0]) as f32,
            (f64::from(pixel_xy[1]) / self.scale[1] + self.origin[1]) as f32,
        ]
    }
}
