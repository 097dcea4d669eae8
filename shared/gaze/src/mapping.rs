//! Screen -> image mapping: where the B-mode image sits on the operator's screen.
//!
//! Two sources say where it is: the operator display's published layout
//! ([`ScreenMapping::from_display`], `docs/ARCHITECTURE.md`, operator display), which follows
//! the window as it moves and resizes, and, with no display running, the rectangle of config
//! section `gaze.ingest.screen` ([`ScreenMapping::new`]).

use russ_core::messages::DisplayGeometry;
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

/// The tracker's own screen calibration (config section `gaze.ingest.tracker`): the part of the
/// monitor that its normalised coordinates span, as fractions of the monitor. A tracker
/// calibrated on the whole monitor (the usual setup) has the default, `0, 0, 1, 1`.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerScreenParams {
    pub area_left: f64,
    pub area_top: f64,
    pub area_width: f64,
    pub area_height: f64,
}

impl Default for TrackerScreenParams {
    fn default() -> Self {
        Self {
            area_left: 0.0,
            area_top: 0.0,
            area_width: 1.0,
            area_height: 1.0,
        }
    }
}

impl Validate for TrackerScreenParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(key(at, "area_left"), self.area_left, 0.0, 1.0);
        problems.range(key(at, "area_top"), self.area_top, 0.0, 1.0);
        problems.range(key(at, "area_width"), self.area_width, 1e-3, 1.0);
        problems.range(key(at, "area_height"), self.area_height, 1e-3, 1.0);
    }
}

/// Why a display layout cannot be used for the mapping.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    #[error("the display layout has an empty or non-finite monitor, image or frame size")]
    Unusable,
    #[error(
        "the display draws {drawn:?} px frames, but this service's grid is {grid:?} px \
         (do both run on the same [sizes]?)"
    )]
    FrameSize { drawn: [u32; 2], grid: [usize; 2] },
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

    /// The mapping for the image as the operator display draws it (`geometry`), seen by a
    /// tracker calibrated on `tracker`'s part of the monitor, onto a `width_px x height_px`
    /// grid, which must be the grid the display draws.
    ///
    /// A tracker point `u` lies at monitor pixel `(area_left + u * area_width) * monitor`, and
    /// that at image pixel `(X - image_left) / image_width * width_px` (the same for `y`).
    pub fn from_display(
        geometry: &DisplayGeometry,
        tracker: &TrackerScreenParams,
        width_px: usize,
        height_px: usize,
    ) -> Result<Self, LayoutError> {
        if !geometry.is_usable() {
            return Err(LayoutError::Unusable);
        }
        let drawn = geometry.frame_px;
        if [drawn[0] as usize, drawn[1] as usize] != [width_px, height_px] {
            return Err(LayoutError::FrameSize {
                drawn,
                grid: [width_px, height_px],
            });
        }
        let monitor = [
            f64::from(geometry.monitor_px[0]),
            f64::from(geometry.monitor_px[1]),
        ];
        let area_origin = [tracker.area_left, tracker.area_top];
        let area_size = [tracker.area_width, tracker.area_height];
        let size_px = [width_px as f64, height_px as f64];
        let axis = |i: usize| {
            let image_origin = f64::from(geometry.image_px[i]);
            let image_size = f64::from(geometry.image_px[i + 2]);
            let span_px = area_size[i] * monitor[i];
            let origin = (image_origin - area_origin[i] * monitor[i]) / span_px;
            let scale = span_px * size_px[i] / image_size;
            (origin, scale)
        };
        let ((ox, sx), (oy, sy)) = (axis(0), axis(1));
        Ok(Self {
            origin: [ox, oy],
            scale: [sx, sy],
            size_px,
        })
    }

    /// Pixel coordinates of a screen point, or `None` when it falls off the image
    /// (outside `[0, width) x [0, height)`).
    pub fn to_pixel(&self, screen_xy: [f32; 2]) -> Option<[f32; 2]> {
        self.to_pixel_within(screen_xy, [0.0, 0.0])
    }

    /// Pixel coordinates of a screen point, or `None` when it falls further than `margin_px`
    /// (`[x, y]`) off the image (outside `[-mx, width + mx) x [-my, height + my)`).
    pub fn to_pixel_within(&self, screen_xy: [f32; 2], margin_px: [f32; 2]) -> Option<[f32; 2]> {
        let x = (f64::from(screen_xy[0]) - self.origin[0]) * self.scale[0];
        let y = (f64::from(screen_xy[1]) - self.origin[1]) * self.scale[1];
        let [mx, my] = margin_px.map(f64::from);
        let inside =
            (-mx..self.size_px[0] + mx).contains(&x) && (-my..self.size_px[1] + my).contains(&y);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry() -> DisplayGeometry {
        DisplayGeometry {
            monitor_px: [1920, 1080],
            monitor_mm: [527.0, 296.0],
            window_px: [100, 50, 1000, 800],
            image_px: [300.0, 60.0, 640.0, 480.0],
            frame_px: [256, 256],
            ..DisplayGeometry::default()
        }
    }

    #[test]
    fn a_display_layout_maps_monitor_points_onto_the_drawn_image() {
        let m = ScreenMapping::from_display(&geometry(), &TrackerScreenParams::default(), 256, 256)
            .unwrap();
        // The image's top-left corner and its centre, as a whole-monitor tracker reports them.
        let corner = m.to_pixel([300.0 / 1920.0, 60.0 / 1080.0]).unwrap();
        assert!(corner.iter().all(|c| c.abs() < 1e-3), "{corner:?}");
        let centre = m.to_pixel([620.0 / 1920.0, 300.0 / 1080.0]).unwrap();
        assert!((centre[0] - 128.0).abs() < 1e-3 && (centre[1] - 128.0).abs() < 1e-3);
        // Just left of the image is off it.
        assert_eq!(m.to_pixel([299.0 / 1920.0, 300.0 / 1080.0]), None);
        let back = m.to_screen([128.0, 128.0]);
        assert!((back[0] - 620.0 / 1920.0).abs() < 1e-6);
    }

    #[test]
    fn a_tracker_calibrated_on_part_of_the_monitor_is_mapped_through_its_area() {
        // The tracker spans the right half of the monitor: its u = 0 is monitor x 960.
        let tracker = TrackerScreenParams {
            area_left: 0.5,
            area_width: 0.5,
            ..TrackerScreenParams::default()
        };
        let mut g = geometry();
        g.image_px = [1200.0, 60.0, 640.0, 480.0];
        let m = ScreenMapping::from_display(&g, &tracker, 256, 256).unwrap();
        let u = (1200.0 + 320.0 - 960.0) / 960.0;
        let p = m.to_pixel([u, 300.0 / 1080.0]).unwrap();
        assert!((p[0] - 128.0).abs() < 1e-3, "{p:?}");
    }

    #[test]
    fn a_layout_for_another_grid_or_without_a_size_is_refused() {
        let tracker = TrackerScreenParams::default();
        assert_eq!(
            ScreenMapping::from_display(&geometry(), &tracker, 128, 128),
            Err(LayoutError::FrameSize {
                drawn: [256, 256],
                grid: [128, 128]
            })
        );
        let mut g = geometry();
        g.image_px[2] = 0.0;
        assert_eq!(
            ScreenMapping::from_display(&g, &tracker, 256, 256),
            Err(LayoutError::Unusable)
        );
        g = geometry();
        g.image_px[0] = f32::NAN;
        assert_eq!(
            ScreenMapping::from_display(&g, &tracker, 256, 256),
            Err(LayoutError::Unusable)
        );
    }
}
