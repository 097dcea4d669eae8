//! One raw gaze heatmap per ultrasound frame from the gaze points of its interval.

use russ_gaze::{BinningCounters, FrameBinner, GazePoint};
use russ_vision::{GazeHeatmapper, HeatmapParams, VisionError};

/// Gaze points waiting for their frame, at most (a 133 Hz tracker fills it in about 7.7 s).
pub const PENDING_POINTS: usize = 1024;

/// What went into one heatmap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameHeatmap {
    /// Gaze points whose time fell in the frame's interval.
    pub points: usize,
    /// Of those, the ones that landed on the heatmap grid.
    pub on_map: usize,
}

/// Bins gaze points (in frame pixels) into frame intervals and renders each interval at the
/// heatmap's resolution. Allocates only in `new`.
#[derive(Debug, Clone)]
pub struct HeatmapBuilder {
    binner: FrameBinner,
    heatmapper: GazeHeatmapper,
    /// Heatmap pixels per frame pixel, `[x, y]`.
    scale: [f32; 2],
    interval: Vec<GazePoint>,
    scaled: Vec<[f32; 2]>,
}

impl HeatmapBuilder {
    /// A builder for frames of `frame_wh_px = [width, height]` and square heatmaps of
    /// `side_px`, whose frame intervals span at most `max_interval_ns`.
    pub fn new(
        frame_wh_px: [u32; 2],
        side_px: usize,
        reference_kernel_px: usize,
        max_interval_ns: i64,
    ) -> Result<Self, VisionError> {
        let heatmapper = GazeHeatmapper::new(&HeatmapParams {
            height_px: side_px,
            width_px: side_px,
            reference_kernel_px,
        })?;
        let [w, h] = frame_wh_px;
        if w == 0 || h == 0 {
            return Err(VisionError::EmptyImage {
                what: "gaze frame",
                height: h as usize,
                width: w as usize,
            });
        }
        Ok(Self {
            binner: FrameBinner::new(PENDING_POINTS, max_interval_ns),
            heatmapper,
            scale: [side_px as f32 / w as f32, side_px as f32 / h as f32],
            interval: Vec::with_capacity(PENDING_POINTS),
            scaled: Vec::with_capacity(PENDING_POINTS),
        })
    }

    /// How far off the frame, frame px `[x, y]`, a gaze point still reaches the heatmap.
    pub fn reach_frame_px(&self) -> [f32; 2] {
        let [rx, ry] = self.heatmapper.reach_px();
        [rx / self.scale[0], ry / self.scale[1]]
    }

    /// Values of one heatmap (`side * side`).
    pub fn heatmap_len(&self) -> usize {
        self.heatmapper.height() * self.heatmapper.width()
    }

    /// Adds a gaze point (pixel coordinates of the frame), in arrival order.
    pub fn add_point(&mut self, point: GazePoint) {
        self.binner.push(point);
    }

    /// Renders into `out` the heatmap of the frame captured at `capture_ns` (host ns): its
    /// points are those after the previous frame's capture and up to this one; none gives an
    /// all-zero map.
    pub fn render_frame(
        &mut self,
        capture_ns: i64,
        out: &mut [f32],
    ) -> Result<FrameHeatmap, VisionError> {
        self.interval.clear();
        let points = self.binner.close_frame(capture_ns, &mut self.interval);
        self.scaled.clear();
        let [sx, sy] = self.scale;
        self.scaled.extend(
            self.interval
                .iter()
                .map(|p| [p.pixel_xy[0] * sx, p.pixel_xy[1] * sy]),
        );
        let on_map = self.heatmapper.render(&self.scaled, out)?;
        Ok(FrameHeatmap { points, on_map })
    }

    pub fn binning_counters(&self) -> BinningCounters {
        self.binner.counters()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(host_ns: i64, pixel_xy: [f32; 2]) -> GazePoint {
        GazePoint { host_ns, pixel_xy }
    }

    #[test]
    fn points_are_scaled_from_frame_pixels_and_binned_by_capture_time() {
        // Frames 256 x 128 px, heatmaps 16 x 16: x / 16, y / 8.
        let mut b = HeatmapBuilder::new([256, 128], 16, 30, 1_000_000_000).unwrap();
        let mut out = vec![f32::NAN; b.heatmap_len()];
        assert_eq!(
            b.render_frame(1_000, &mut out).unwrap(),
            FrameHeatmap {
                points: 0,
                on_map: 0
            }
        );
        assert!(out.iter().all(|&v| v == 0.0));
        b.add_point(point(1_500, [200.0, 100.0]));
        b.add_point(point(2_500, [8.0, 4.0]));
        let made = b.render_frame(2_000, &mut out).unwrap();
        assert_eq!((made.points, made.on_map), (1, 1));
        // (200 / 16, 100 / 8) = (12.5, 12.5): pixel (row 12, column 12) is the peak.
        assert_eq!(out[12 * 16 + 12], 1.0);
        assert_eq!(out[0], 0.0);
        let made = b.render_frame(3_000, &mut out).unwrap();
        assert_eq!((made.points, made.on_map), (1, 1));
        assert_eq!(out[0], 1.0);
    }

    #[test]
    fn a_point_off_the_frame_within_the_kernels_reach_lands_on_the_heatmap() {
        // Frames 256 x 256 px, heatmaps 64 x 64 (kernel 8 px: it reaches 4 heatmap px, 16
        // frame px, before its point).
        let mut b = HeatmapBuilder::new([256, 256], 64, 30, 1_000_000_000).unwrap();
        assert_eq!(b.reach_frame_px(), [16.0, 16.0]);
        let mut out = vec![f32::NAN; b.heatmap_len()];
        // 6 frame px above the top edge: heatmap row -1.5, so its kernel covers rows 0 ..= 2.
        b.add_point(point(1_500, [128.0, -6.0]));
        let made = b.render_frame(2_000, &mut out).unwrap();
        assert_eq!((made.points, made.on_map), (1, 1));
        assert_eq!(out[2 * 64 + 32], 1.0);
        assert_eq!(out[3 * 64 + 32], 0.0);
    }
}
