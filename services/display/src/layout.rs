//! Where things go in the window: the B-mode image, as large as fits with its physical aspect
//! ratio kept, above the status strip.

/// Height of the status strip at the bottom of the window, px.
pub const STRIP_PX: u32 = 4 * crate::text::LINE_PX + 8;

/// A pixel rectangle `[left, top, width, height]` in window pixels; integral, so that every
/// window pixel is either in the image or not.
pub type Rect = [u32; 4];

/// The window's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub window_px: [u32; 2],
    /// The image; empty when the window has no room for it.
    pub image: Rect,
    /// The status strip.
    pub strip: Rect,
}

impl Layout {
    /// The layout of a `window_px` window showing `frame_px` frames of pixel spacing
    /// `spacing_mm` (`[lateral, depth]`): the image keeps the aspect of the imaged area, so a
    /// deeper setting of the scanner gives a narrower image.
    pub fn new(window_px: [u32; 2], frame_px: [u32; 2], spacing_mm: [f32; 2]) -> Layout {
        let [w, h] = window_px;
        let strip_h = STRIP_PX.min(h);
        let area = [w, h - strip_h];
        let spacing = if spacing_mm.iter().all(|s| s.is_finite() && *s > 0.0) {
            spacing_mm
        } else {
            [1.0, 1.0]
        };
        let aspect = (frame_px[0].max(1) as f64 * f64::from(spacing[0]))
            / (frame_px[1].max(1) as f64 * f64::from(spacing[1]));
        let (iw, ih) = if f64::from(area[0]) >= f64::from(area[1]) * aspect {
            ((f64::from(area[1]) * aspect).round() as u32, area[1])
        } else {
            (area[0], (f64::from(area[0]) / aspect).round() as u32)
        };
        let (iw, ih) = (iw.min(area[0]), ih.min(area[1]));
        Layout {
            window_px,
            image: [(area[0] - iw) / 2, (area[1] - ih) / 2, iw, ih],
            strip: [0, h - strip_h, w, strip_h],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_fills_the_room_above_the_strip_with_its_aspect_kept() {
        let wide = Layout::new([1200, 800], [256, 256], [0.2, 0.2]);
        let room = 800 - STRIP_PX;
        assert_eq!(wide.image, [(1200 - room) / 2, 0, room, room]);
        assert_eq!(wide.strip, [0, room, 1200, STRIP_PX]);
        let tall = Layout::new([600, 1000], [256, 256], [0.2, 0.2]);
        assert_eq!(tall.image[2], 600);
        assert_eq!(tall.image[3], 600);
        // Twice the depth per pixel: the image is twice as tall as wide.
        let deep = Layout::new([1200, 800], [256, 256], [0.1, 0.2]);
        assert_eq!(deep.image[3], room);
        assert_eq!(deep.image[2], (f64::from(room) / 2.0).round() as u32);
    }

    #[test]
    fn a_window_smaller_than_the_strip_has_an_empty_image() {
        let tiny = Layout::new([320, 40], [256, 256], [0.2, 0.2]);
        assert_eq!(tiny.image[3], 0);
        assert_eq!(tiny.strip[3], 40);
    }
}
