//! A gaze sample as the tracker reports it.

/// Validity bits of a sample (the `validity` field of the datagram).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Validity(pub u32);

impl Validity {
    /// The combined gaze point `screen_xy` is valid (clear during blinks and tracking loss).
    pub const GAZE: u32 = 1 << 0;
    /// The left-eye fields are valid.
    pub const LEFT_EYE: u32 = 1 << 1;
    /// The right-eye fields are valid.
    pub const RIGHT_EYE: u32 = 1 << 2;
    /// Bits defined in format v1; any other bit set makes a sample invalid.
    pub const DEFINED: u32 = Self::GAZE | Self::LEFT_EYE | Self::RIGHT_EYE;

    /// Whether every bit of `bits` is set.
    pub fn has(self, bits: u32) -> bool {
        self.0 & bits == bits
    }
}

/// Per-eye data, meaningful only where the matching [`Validity`] bit is set.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EyeSample {
    /// Gaze point of this eye, normalised screen coordinates (0..1, origin top-left).
    pub screen_xy: [f32; 2],
    /// Pupil diameter, mm.
    pub pupil_mm: f32,
}

/// One tracker sample, in the tracker's clock and normalised screen coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackerSample {
    /// Tracker timestamp, ns, on the tracker's own clock (aligned to the host by
    /// [`crate::clock::ClockAligner`]).
    pub timestamp_ns: i64,
    /// Combined gaze point, normalised screen coordinates: x right, y down, origin top-left,
    /// `[0, 1]` on screen.
    pub screen_xy: [f32; 2],
    /// Which fields are valid.
    pub validity: Validity,
    /// Left eye.
    pub left: EyeSample,
    /// Right eye.
    pub right: EyeSample,
}

impl TrackerSample {
    /// A sample with only the combined gaze point, valid.
    pub fn gaze(timestamp_ns: i64, screen_xy: [f32; 2]) -> Self {
        Self {
            timestamp_ns,
            screen_xy,
            validity: Validity(Validity::GAZE),
            ..Self::default()
        }
    }

    /// A sample that reports no gaze (blink, tracking lost).
    pub fn invalid(timestamp_ns: i64) -> Self {
        Self {
            timestamp_ns,
            ..Self::default()
        }
    }
}
