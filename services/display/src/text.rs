//! Text in the status strip: the public-domain 8x8 bitmap font of the `font8x8` crate, drawn
//! at twice its size.

use font8x8::{BASIC_FONTS, UnicodeFonts};

/// Pixels per font pixel.
const SCALE: u32 = 2;
/// Width of one character, px.
pub const CHAR_PX: u32 = 8 * SCALE;
/// Height of one line of text, px (the glyph and 4 px of spacing).
pub const LINE_PX: u32 = 8 * SCALE + 4;

/// Draws `text` into `buffer` (`width` px per row, 0RGB) with its top-left corner at `at`, in
/// `color`, cut at `max_x`. Characters the font lacks are drawn as `?`.
pub fn draw(buffer: &mut [u32], width: u32, at: [u32; 2], max_x: u32, text: &str, color: u32) {
    let height = buffer.len() as u32 / width.max(1);
    for (i, ch) in text.chars().enumerate() {
        let x0 = at[0] + i as u32 * CHAR_PX;
        if x0 + CHAR_PX > max_x.min(width) {
            break;
        }
        let glyph = BASIC_FONTS.get(ch).or_else(|| BASIC_FONTS.get('?'));
        let Some(glyph) = glyph else { continue };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8u32 {
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..SCALE {
                    let y = at[1] + row as u32 * SCALE + dy;
                    if y >= height {
                        continue;
                    }
                    let start = (y * width + x0 + col * SCALE) as usize;
                    buffer[start..start + SCALE as usize].fill(color);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_character_sets_pixels_in_its_cell_only() {
        let (w, h) = (64u32, 24u32);
        let mut buffer = vec![0u32; (w * h) as usize];
        draw(&mut buffer, w, [0, 0], w, "H", 0xffffff);
        let set: Vec<(u32, u32)> = (0..w * h)
            .filter(|&i| buffer[i as usize] != 0)
            .map(|i| (i % w, i / w))
            .collect();
        assert!(!set.is_empty());
        assert!(set.iter().all(|&(x, y)| x < CHAR_PX && y < 8 * SCALE));
    }

    #[test]
    fn text_past_the_limit_is_cut() {
        let (w, h) = (40u32, 20u32);
        let mut buffer = vec![0u32; (w * h) as usize];
        draw(&mut buffer, w, [0, 0], w, "HHHHH", 0xffffff);
        // Two whole characters fit in 40 px; the third would reach x = 48.
        assert!((0..h).all(|y| buffer[(y * w + 39) as usize] == 0));
    }
}
