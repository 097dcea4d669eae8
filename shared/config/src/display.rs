//! `[display]`: the operator display's window and overlays.

use russ_core::validate::{Problems, Validate, key};
use serde::Deserialize;

/// `[display]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisplaySection {
    /// Size of the window's drawable area at start, px (with `fullscreen`, the monitor's).
    /// Default 1024 x 800.
    pub window_px: [u32; 2],
    /// Where the window's top-left corner goes on the monitor at start, px. Default 40, 40.
    pub position_px: [i32; 2],
    /// A borderless window covering the monitor. Default false.
    pub fullscreen: bool,
    /// The monitor's size, mm, where the X server's figure is wrong (servers often derive it
    /// from an assumed 96 dpi); `[0, 0]` (default): the server's.
    pub monitor_mm: [f64; 2],
    /// Opacity of a heatmap overlay where the map is 1. Default 0.5.
    pub overlay_opacity: f64,
    /// Show the raw gaze heatmap at start (key H toggles it). Default true.
    pub show_heatmap: bool,
    /// Show the estimated attention map at start (key A toggles it). Default false.
    pub show_attention: bool,
    /// A gaze sample older than this is not drawn as the gaze point, ms. Default 200.
    pub gaze_point_max_age_ms: f64,
}

impl Default for DisplaySection {
    fn default() -> Self {
        DisplaySection {
            window_px: [1024, 800],
            position_px: [40, 40],
            fullscreen: false,
            monitor_mm: [0.0, 0.0],
            overlay_opacity: 0.5,
            show_heatmap: true,
            show_attention: false,
            gaze_point_max_age_ms: 200.0,
        }
    }
}

impl Validate for DisplaySection {
    fn validate(&self, at: &str, p: &mut Problems) {
        for (i, axis) in ["width", "height"].into_iter().enumerate() {
            let at_axis = format!("{}[{i}] ({axis})", key(at, "window_px"));
            p.range(at_axis, self.window_px[i], 320, 16384);
            let at_mm = format!("{}[{i}] ({axis})", key(at, "monitor_mm"));
            if self.monitor_mm[i] != 0.0 {
                p.range(at_mm, self.monitor_mm[i], 10.0, 10_000.0);
            }
        }
        p.range(key(at, "overlay_opacity"), self.overlay_opacity, 0.0, 1.0);
        p.range(
            key(at, "gaze_point_max_age_ms"),
            self.gaze_point_max_age_ms,
            1.0,
            10_000.0,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        let mut p = Problems::default();
        DisplaySection::default().validate("display", &mut p);
        assert!(p.is_empty(), "{p:?}");
        let bad = DisplaySection {
            window_px: [100, 800],
            overlay_opacity: 2.0,
            monitor_mm: [5.0, 0.0],
            ..DisplaySection::default()
        };
        bad.validate("display", &mut p);
        let text: Vec<String> = p.0.iter().map(ToString::to_string).collect();
        let text = text.join("\n");
        assert!(text.contains("display.window_px[0] (width)"), "{text}");
        assert!(text.contains("display.overlay_opacity"), "{text}");
        assert!(text.contains("display.monitor_mm[0] (width)"), "{text}");
        assert_eq!(p.0.len(), 3, "{text}");
    }
}
