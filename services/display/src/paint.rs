//! Painting one picture of the operator display into a 0RGB buffer: the B-mode frame, the
//! heatmap overlays, the mask contours, the gaze point and the status strip. Pure: the window
//! only shows the buffer, and a snapshot writes it.
//!
//! The overlays blend towards a pure colour (`out = grey * (1 - t) + colour * t`), so over a
//! grey B-mode pixel the blend is exact to read back: for the red heatmap `r - g = 255 t`.
//! Contours are drawn in colours that no blend of grey produces.

use crate::layout::{Layout, Rect};
use crate::text;
use russ_vision::mask::{ComponentLabeler, Connectivity};

/// The raw gaze heatmap's colour.
pub const HEATMAP_RGB: [u8; 3] = [255, 0, 0];
/// The estimated attention map's colour.
pub const ATTENTION_RGB: [u8; 3] = [0, 0, 255];
/// The followed vessel's contour, 2 px wide.
pub const FOLLOWED_RGB: [u8; 3] = [0, 255, 0];
/// The other vessels' contours, 1 px wide.
pub const OTHER_RGB: [u8; 3] = [0, 160, 255];
/// The newest gaze point's cross.
pub const GAZE_RGB: [u8; 3] = [255, 255, 0];
/// Around the image.
pub const BACKGROUND: u32 = 0x0010_1010;

/// `[r, g, b]` as 0RGB.
pub const fn rgb(c: [u8; 3]) -> u32 {
    ((c[0] as u32) << 16) | ((c[1] as u32) << 8) | c[2] as u32
}

/// A B-mode frame: `size[0] x size[1]` grey pixels, row-major.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    pub pixels: &'a [u8],
    pub size: [u32; 2],
}

/// A square map (`side x side`, values in `[0, 1]`) over the whole frame.
#[derive(Debug, Clone, Copy)]
pub struct MapView<'a> {
    pub values: &'a [f32],
    pub side: u32,
}

/// A 0/1 vessel mask over the whole frame, with the centroid of the followed component in mask
/// pixels (none: no target).
#[derive(Debug, Clone, Copy)]
pub struct MaskView<'a> {
    pub pixels: &'a [u8],
    pub size: [u32; 2],
    pub target_px: Option<[f32; 2]>,
}

/// One line of the status strip.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusLine {
    pub text: String,
    pub color: u32,
    /// The line's background (a banner is red).
    pub background: u32,
}

/// What one picture shows. Maps and masks whose size does not fit their frame are not drawn.
#[derive(Debug, Clone, Copy, Default)]
pub struct Scene<'a> {
    pub frame: Option<FrameView<'a>>,
    pub heatmap: Option<MapView<'a>>,
    pub attention: Option<MapView<'a>>,
    pub mask: Option<MaskView<'a>>,
    /// The newest gaze point, frame pixels.
    pub gaze_px: Option<[f32; 2]>,
    /// Opacity of a map where it is 1.
    pub opacity: f32,
    pub status: &'a [StatusLine],
}

/// The buffer and the scratch space for painting, sized for the current window and mask.
pub struct Painter {
    buffer: Vec<u32>,
    layout: Option<Layout>,
    labeler: Option<(ComponentLabeler, [u32; 2])>,
    /// The picture at the frame's resolution, as floats and as 0RGB.
    composed: Vec<[f32; 3]>,
    composed_rgb: Vec<u32>,
    /// Per image column and row, the source pixel (frame, then mask) under it; per frame
    /// column and row, the map samples around it. Kept to be refilled, not reallocated.
    columns: Vec<u32>,
    rows: Vec<u32>,
    map_columns: Vec<(usize, usize, f32)>,
    map_rows: Vec<(usize, usize, f32)>,
}

impl Default for Painter {
    fn default() -> Self {
        Self::new()
    }
}

impl Painter {
    pub fn new() -> Self {
        Painter {
            buffer: Vec::new(),
            layout: None,
            labeler: None,
            composed: Vec::new(),
            composed_rgb: Vec::new(),
            columns: Vec::new(),
            rows: Vec::new(),
            map_columns: Vec::new(),
            map_rows: Vec::new(),
        }
    }

    /// The last picture, `layout.window_px` in size, row-major 0RGB.
    pub fn buffer(&self) -> &[u32] {
        &self.buffer
    }

    /// The layout of the last picture.
    pub fn layout(&self) -> Option<Layout> {
        self.layout
    }

    /// Paints `scene` in `layout`.
    pub fn paint(&mut self, layout: Layout, scene: &Scene) {
        let [w, h] = layout.window_px;
        self.buffer.clear();
        self.buffer.resize((w * h) as usize, BACKGROUND);
        self.layout = Some(layout);
        let image = layout.image;
        if image[2] > 0
            && image[3] > 0
            && let Some(frame) = scene.frame
            && frame.pixels.len() == (frame.size[0] * frame.size[1]) as usize
        {
            self.paint_image(w, image, frame, scene);
        }
        self.paint_strip(w, layout.strip, scene.status);
    }

    fn paint_image(&mut self, width: u32, image: Rect, frame: FrameView, scene: &Scene) {
        let [left, top, iw, ih] = image;
        let [fw, fh] = frame.size;
        let fits = |m: &MapView| m.side > 0 && m.values.len() == (m.side * m.side) as usize;
        let heatmap = scene.heatmap.filter(fits);
        let attention = scene.attention.filter(fits);
        let opacity = scene.opacity.clamp(0.0, 1.0);
        // The picture at the frame's resolution first (the maps sampled at the frame pixels'
        // centres), then scaled to the image by the nearest frame pixel: the per-pixel work at
        // the window's resolution is one lookup.
        self.composed.clear();
        self.composed
            .extend(frame.pixels.iter().map(|&g| f32::from(g)).map(|g| [g; 3]));
        for (map, colour) in [(heatmap, HEATMAP_RGB), (attention, ATTENTION_RGB)] {
            let Some(map) = map else { continue };
            bilinear_taps(&mut self.map_columns, fw, map.side);
            bilinear_taps(&mut self.map_rows, fh, map.side);
            let side = map.side as usize;
            for (y, &(y0, y1, ay)) in self.map_rows.iter().enumerate() {
                for (x, &(x0, x1, ax)) in self.map_columns.iter().enumerate() {
                    let v = |xx: usize, yy: usize| map.values[yy * side + xx];
                    let value = (v(x0, y0) * (1.0 - ax) + v(x1, y0) * ax) * (1.0 - ay)
                        + (v(x0, y1) * (1.0 - ax) + v(x1, y1) * ax) * ay;
                    let t = if value.is_finite() {
                        opacity * value.clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let px = &mut self.composed[y * fw as usize + x];
                    for (p, c) in px.iter_mut().zip(colour) {
                        *p = *p * (1.0 - t) + f32::from(c) * t;
                    }
                }
            }
        }
        self.composed_rgb.clear();
        self.composed_rgb.extend(
            self.composed
                .iter()
                .map(|px| rgb(px.map(|v| v.round().clamp(0.0, 255.0) as u8))),
        );
        nearest_taps(&mut self.columns, iw, fw);
        nearest_taps(&mut self.rows, ih, fh);
        for (y, &src_row) in self.rows.iter().enumerate() {
            let out_row = ((top + y as u32) * width + left) as usize;
            let src = &self.composed_rgb[src_row as usize * fw as usize..][..fw as usize];
            let out = &mut self.buffer[out_row..out_row + iw as usize];
            for (o, &c) in out.iter_mut().zip(&self.columns) {
                *o = src[c as usize];
            }
        }
        if let Some(mask) = scene.mask {
            self.paint_contours(width, image, mask);
        }
        if let Some([gx, gy]) = scene.gaze_px
            && gx.is_finite()
            && gy.is_finite()
        {
            let x = left as f32 + gx * iw as f32 / fw as f32;
            let y = top as f32 + gy * ih as f32 / fh as f32;
            self.paint_cross(width, image, [x, y]);
        }
    }

    /// Outlines each component of the mask inside its own pixels: the followed one 2 px wide,
    /// the others 1 px.
    fn paint_contours(&mut self, width: u32, image: Rect, mask: MaskView) {
        let [mw, mh] = mask.size;
        if mw == 0 || mh == 0 || mask.pixels.len() != (mw * mh) as usize {
            return;
        }
        if self
            .labeler
            .as_ref()
            .is_none_or(|(_, size)| *size != mask.size)
        {
            let Ok(labeler) = ComponentLabeler::new(mh as usize, mw as usize) else {
                return;
            };
            self.labeler = Some((labeler, mask.size));
        }
        let Some((labeler, _)) = self.labeler.as_mut() else {
            return;
        };
        if labeler.label(mask.pixels, Connectivity::Eight).is_err() {
            return;
        }
        let followed = mask
            .target_px
            .and_then(|p| labeler.nearest_to(p))
            .map(|c| c.label);
        let labels = labeler.labels();
        let [left, top, iw, ih] = image;
        nearest_taps(&mut self.columns, iw, mw);
        nearest_taps(&mut self.rows, ih, mh);
        let (column, row) = (&self.columns, &self.rows);
        let label_at = |x: i64, y: i64| -> u32 {
            if x < 0 || y < 0 || x >= i64::from(iw) || y >= i64::from(ih) {
                0
            } else {
                labels[(row[y as usize] * mw + column[x as usize]) as usize]
            }
        };
        // Only the window pixels over each component's bounding box (and a margin for the
        // 2 px reach) can be on its outline.
        let to_image = |m: u32, size: u32, image_size: u32| {
            (u64::from(m) * u64::from(image_size) / u64::from(size)) as i64
        };
        for component in labeler.components() {
            let [bx0, by0, bx1, by1] = component.bbox_px;
            let is_followed = Some(component.label) == followed;
            let reach = if is_followed { 2 } else { 1 };
            let colour = rgb(if is_followed { FOLLOWED_RGB } else { OTHER_RGB });
            let x_range = (to_image(bx0, mw, iw) - 1).max(0)
                ..(to_image(bx1 + 1, mw, iw) + 1).min(i64::from(iw));
            let y_range = (to_image(by0, mh, ih) - 1).max(0)
                ..(to_image(by1 + 1, mh, ih) + 1).min(i64::from(ih));
            for y in y_range {
                for x in x_range.clone() {
                    let label = label_at(x, y);
                    if label != component.label {
                        continue;
                    }
                    let edge = (1..=reach).any(|d| {
                        label_at(x - d, y) != label
                            || label_at(x + d, y) != label
                            || label_at(x, y - d) != label
                            || label_at(x, y + d) != label
                    });
                    if edge {
                        let i = ((top + y as u32) * width + left + x as u32) as usize;
                        self.buffer[i] = colour;
                    }
                }
            }
        }
    }

    /// A cross with 8 px arms, 2 px thick, centred on `at` (window pixels), cut at the image.
    fn paint_cross(&mut self, width: u32, image: Rect, at: [f32; 2]) {
        let [left, top, iw, ih] = image;
        let (cx, cy) = (at[0].floor() as i64, at[1].floor() as i64);
        let inside = |x: i64, y: i64| {
            x >= i64::from(left)
                && y >= i64::from(top)
                && x < i64::from(left + iw)
                && y < i64::from(top + ih)
        };
        for d in -8i64..=8 {
            for t in 0..2i64 {
                for (x, y) in [(cx + d, cy + t), (cx + t, cy + d)] {
                    if inside(x, y) {
                        self.buffer[(y as u32 * width + x as u32) as usize] = rgb(GAZE_RGB);
                    }
                }
            }
        }
    }

    fn paint_strip(&mut self, width: u32, strip: Rect, lines: &[StatusLine]) {
        let [_, top, w, h] = strip;
        for (i, line) in lines.iter().enumerate() {
            let y0 = top + 4 + i as u32 * text::LINE_PX;
            if y0 + text::LINE_PX > top + h {
                break;
            }
            for y in y0.saturating_sub(2)..y0 + text::LINE_PX - 2 {
                let start = (y * width) as usize;
                self.buffer[start..start + w as usize].fill(line.background);
            }
            text::draw(&mut self.buffer, width, [8, y0], w, &line.text, line.color);
        }
    }
}

/// Into `taps`, for each of `out` pixels spanning the same extent as `size` source pixels: the
/// source pixel under its centre. Reuses the buffer: no allocation once it is large enough.
fn nearest_taps(taps: &mut Vec<u32>, out: u32, size: u32) {
    taps.clear();
    taps.extend((0..out).map(|i| {
        let at = (f64::from(i) + 0.5) * f64::from(size) / f64::from(out);
        (at as u32).min(size - 1)
    }));
}

/// Into `taps`, for each of `size` pixels spanning the same extent as a `side`-sample map: the
/// two map samples around its centre and the weight of the second (edges clamped).
fn bilinear_taps(taps: &mut Vec<(usize, usize, f32)>, size: u32, side: u32) {
    let last = (side - 1) as f32;
    taps.clear();
    taps.extend((0..size).map(|i| {
        let at = ((i as f32 + 0.5) * side as f32 / size as f32 - 0.5).clamp(0.0, last);
        let lo = at as usize;
        (lo, (lo + 1).min(side as usize - 1), at - lo as f32)
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(px: u32, shift: u32) -> f32 {
        ((px >> shift) & 0xff) as f32
    }

    #[test]
    fn the_heatmap_blend_reads_back_exactly_over_any_grey() {
        let frame: Vec<u8> = (0..64 * 64).map(|i| (i * 37 % 251) as u8).collect();
        let heat = vec![0.6f32; 16 * 16];
        let layout = Layout::new([400, 400], [64, 64], [1.0, 1.0]);
        let mut painter = Painter::new();
        painter.paint(
            layout,
            &Scene {
                frame: Some(FrameView {
                    pixels: &frame,
                    size: [64, 64],
                }),
                heatmap: Some(MapView {
                    values: &heat,
                    side: 16,
                }),
                opacity: 0.5,
                ..Scene::default()
            },
        );
        let [left, top, iw, ih] = layout.image;
        for (x, y) in [(0, 0), (iw / 2, ih / 3), (iw - 1, ih - 1)] {
            let px = painter.buffer()[((top + y) * 400 + left + x) as usize];
            let t = (channel(px, 16) - channel(px, 8)) / 255.0;
            assert!((t - 0.3).abs() < 1.0 / 255.0, "{t}");
            assert_eq!(channel(px, 8), channel(px, 0));
        }
    }

    #[test]
    fn the_followed_vessel_is_outlined_thick_and_the_other_thin_on_their_edges() {
        // Two 8 x 8 squares in a 32 x 32 mask; the target is the right one.
        let mut mask = vec![0u8; 32 * 32];
        for y in 12..20 {
            for x in 4..12 {
                mask[y * 32 + x] = 1;
            }
            for x in 20..28 {
                mask[y * 32 + x] = 1;
            }
        }
        let frame = vec![100u8; 32 * 32];
        let layout = Layout::new([320, 320 + crate::layout::STRIP_PX], [32, 32], [1.0, 1.0]);
        assert_eq!(layout.image, [0, 0, 320, 320]);
        let mut painter = Painter::new();
        painter.paint(
            layout,
            &Scene {
                frame: Some(FrameView {
                    pixels: &frame,
                    size: [32, 32],
                }),
                mask: Some(MaskView {
                    pixels: &mask,
                    size: [32, 32],
                    target_px: Some([24.0, 16.0]),
                }),
                ..Scene::default()
            },
        );
        let at = |x: u32, y: u32| painter.buffer()[(y * 320 + x) as usize];
        // 10 window px per mask px: the right square spans x 200..280, y 120..200.
        assert_eq!(at(200, 160), rgb(FOLLOWED_RGB));
        assert_eq!(at(201, 160), rgb(FOLLOWED_RGB));
        assert_eq!(at(202, 160), rgb([100, 100, 100]));
        assert_eq!(at(199, 160), rgb([100, 100, 100]));
        // The left square: 1 px.
        assert_eq!(at(40, 160), rgb(OTHER_RGB));
        assert_eq!(at(41, 160), rgb([100, 100, 100]));
        assert_eq!(at(119, 160), rgb(OTHER_RGB));
    }

    #[test]
    fn maps_and_masks_of_the_wrong_size_are_not_drawn() {
        let frame = vec![50u8; 16 * 16];
        let layout = Layout::new([320, 400], [16, 16], [1.0, 1.0]);
        let mut painter = Painter::new();
        painter.paint(
            layout,
            &Scene {
                frame: Some(FrameView {
                    pixels: &frame,
                    size: [16, 16],
                }),
                heatmap: Some(MapView {
                    values: &[1.0; 10],
                    side: 4,
                }),
                mask: Some(MaskView {
                    pixels: &[1; 10],
                    size: [4, 4],
                    target_px: None,
                }),
                opacity: 1.0,
                ..Scene::default()
            },
        );
        let [left, top, iw, ih] = layout.image;
        for y in top..top + ih {
            for x in left..left + iw {
                assert_eq!(painter.buffer()[(y * 320 + x) as usize], rgb([50, 50, 50]));
            }
        }
    }
}
