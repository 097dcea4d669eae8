//! The pixel types the image functions accept.

/// A pixel read as an f32 intensity: u8 grey levels map to `[0, 1]` (`v / 255`), f32 is taken as
/// is (already an intensity, a probability or a heatmap value).
pub trait Intensity: Copy {
    /// The pixel as f32.
    fn to_f32(self) -> f32;
}

impl Intensity for u8 {
    fn to_f32(self) -> f32 {
        f32::from(self) * (1.0 / 255.0)
    }
}

impl Intensity for f32 {
    fn to_f32(self) -> f32 {
        self
    }
}

/// A pixel of a binary mask: u8 masks are set where non-zero, f32 probability masks where the
/// probability is above 0.5 (the segmenter's sigmoid output; exactly 0.5 is background, and NaN
/// is background).
pub trait BinaryPixel: Copy {
    /// Whether the pixel belongs to the foreground.
    fn is_set(self) -> bool;
}

impl BinaryPixel for u8 {
    fn is_set(self) -> bool {
        self != 0
    }
}

impl BinaryPixel for f32 {
    fn is_set(self) -> bool {
        self > 0.5
    }
}
