//! Gaze datagram format v1: gaze samples from a tracker bridge over UDP.
//!
//! Binary, little-endian, fixed layout; see `DATAGRAM.md` beside `Cargo.toml` for the byte table.
//! A datagram is a 16-byte header followed by `sample_count` samples of 44 bytes each, and
//! nothing else: its length is exactly `16 + 44 * sample_count`.
//!
//! | offset | size | field | value |
//! |---|---|---|---|
//! | 0 | 4 | magic | `b"GZRS"` |
//! | 4 | 2 | version | u16, 1 |
//! | 6 | 2 | flags | u16, 0 (no flag defined in v1; others are refused) |
//! | 8 | 4 | sequence | u32, datagram counter of the sender, +1 per datagram, wraps |
//! | 12 | 2 | sample_count | u16, 1..=32 |
//! | 14 | 2 | reserved | u16, 0 |
//!
//! Sample (at `16 + 44 i`):
//!
//! | offset | size | field | value |
//! |---|---|---|---|
//! | 0 | 8 | timestamp_ns | i64, tracker clock, ns |
//! | 8 | 4 | x | f32, normalised screen x (0..1, origin top-left) |
//! | 12 | 4 | y | f32, normalised screen y (0..1, down) |
//! | 16 | 4 | validity | u32 bits: 0 gaze, 1 left eye, 2 right eye; others must be 0 |
//! | 20 | 12 | left eye | f32 x, f32 y, f32 pupil diameter mm |
//! | 32 | 12 | right eye | f32 x, f32 y, f32 pupil diameter mm |
//!
//! 32 samples make 1424 bytes, inside one 1500-byte Ethernet frame; at 133 Hz a bridge sending
//! one datagram per sample uses 8 KiB/s. Timestamps are i64 ns so they share the unit of the host
//! clock and cannot overflow within 292 years.
//!
//! [`decode`] checks structure only and returns a [`DatagramError`] naming the first failure; the
//! values of the samples are checked by [`crate::checks::SampleChecker`], which counts each
//! rejection.

use crate::sample::{EyeSample, TrackerSample, Validity};

/// First four bytes of every datagram.
pub const MAGIC: [u8; 4] = *b"GZRS";
/// The format version this module reads and writes.
pub const VERSION: u16 = 1;
/// Header size, bytes.
pub const HEADER_LEN: usize = 16;
/// Size of one sample, bytes.
pub const SAMPLE_LEN: usize = 44;
/// Most samples one datagram may carry.
pub const MAX_SAMPLES: usize = 32;
/// Largest valid datagram, bytes.
pub const MAX_DATAGRAM_LEN: usize = HEADER_LEN + MAX_SAMPLES * SAMPLE_LEN;

/// Why a datagram was refused as a whole.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DatagramError {
    /// Shorter than the header.
    #[error("gaze datagram of {len} bytes is shorter than the {HEADER_LEN}-byte header")]
    TooShort { len: usize },
    /// The first four bytes are not `GZRS`.
    #[error("gaze datagram has bad magic {found:02x?} (expected \"GZRS\")")]
    BadMagic { found: [u8; 4] },
    /// A version other than 1.
    #[error("gaze datagram version {found} is not supported (this build reads version {VERSION})")]
    UnsupportedVersion { found: u16 },
    /// Header flags or the reserved header field are not zero.
    #[error("gaze datagram header flags {flags:#06x} / reserved {reserved:#06x} must be 0 in v1")]
    UnknownHeaderFlags { flags: u16, reserved: u16 },
    /// A sample count of 0 or above [`MAX_SAMPLES`].
    #[error("gaze datagram sample count {count} is outside 1..={MAX_SAMPLES}")]
    BadSampleCount { count: u16 },
    /// Fewer bytes than the sample count needs.
    #[error("gaze datagram truncated: {count} samples need {expected} bytes, got {got}")]
    Truncated {
        count: u16,
        expected: usize,
        got: usize,
    },
    /// More bytes than the sample count needs.
    #[error("gaze datagram has trailing bytes: {count} samples need {expected} bytes, got {got}")]
    TrailingBytes {
        count: u16,
        expected: usize,
        got: usize,
    },
}

/// Why samples could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// 0 or more than [`MAX_SAMPLES`] samples.
    #[error("a gaze datagram carries 1..={MAX_SAMPLES} samples, got {count}")]
    SampleCount { count: usize },
}

/// The header fields a receiver uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatagramHeader {
    /// Sender's datagram counter.
    pub sequence: u32,
    /// Samples in the datagram.
    pub sample_count: u16,
}

/// Encodes `samples` as one datagram with `sequence` into `out` (cleared first; reuse it to
/// avoid allocating).
pub fn encode(
    sequence: u32,
    samples: &[TrackerSample],
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    if samples.is_empty() || samples.len() > MAX_SAMPLES {
        return Err(EncodeError::SampleCount {
            count: samples.len(),
        });
    }
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&sequence.to_le_bytes());
    out.extend_from_slice(&(samples.len() as u16).to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    for s in samples {
        out.extend_from_slice(&s.timestamp_ns.to_le_bytes());
        out.extend_from_slice(&s.screen_xy[0].to_le_bytes());
        out.extend_from_slice(&s.screen_xy[1].to_le_bytes());
        out.extend_from_slice(&s.validity.0.to_le_bytes());
        for eye in [&s.left, &s.right] {
            out.extend_from_slice(&eye.screen_xy[0].to_le_bytes());
            out.extend_from_slice(&eye.screen_xy[1].to_le_bytes());
            out.extend_from_slice(&eye.pupil_mm.to_le_bytes());
        }
    }
    Ok(())
}

/// Little-endian field readers over a slice whose length was checked by the caller.
fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_bits(u32_at(b, at))
}

/// Decodes the structure of one datagram and appends its samples to `out` (nothing is appended
/// when it is refused). Sample values are not judged here; see the module doc.
pub fn decode(bytes: &[u8], out: &mut Vec<TrackerSample>) -> Result<DatagramHeader, DatagramError> {
    if bytes.len() < HEADER_LEN {
        return Err(DatagramError::TooShort { len: bytes.len() });
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(DatagramError::BadMagic { found: magic });
    }
    let version = u16_at(bytes, 4);
    if version != VERSION {
        return Err(DatagramError::UnsupportedVersion { found: version });
    }
    let (flags, reserved) = (u16_at(bytes, 6), u16_at(bytes, 14));
    if flags != 0 || reserved != 0 {
        return Err(DatagramError::UnknownHeaderFlags { flags, reserved });
    }
    let sequence = u32_at(bytes, 8);
    let count = u16_at(bytes, 12);
    if count == 0 || usize::from(count) > MAX_SAMPLES {
        return Err(DatagramError::BadSampleCount { count });
    }
    let expected = HEADER_LEN + usize::from(count) * SAMPLE_LEN;
    if bytes.len() < expected {
        return Err(DatagramError::Truncated {
            count,
            expected,
            got: bytes.len(),
        });
    }
    if bytes.len() > expected {
        return Err(DatagramError::TrailingBytes {
            count,
            expected,
            got: bytes.len(),
        });
    }
    for s in bytes[HEADER_LEN..].chunks_exact(SAMPLE_LEN) {
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&s[..8]);
        let eye = |at: usize| EyeSample {
            screen_xy: [f32_at(s, at), f32_at(s, at + 4)],
            pupil_mm: f32_at(s, at + 8),
        };
        out.push(TrackerSample {
            timestamp_ns: i64::from_le_bytes(ts),
            screen_xy: [f32_at(s, 8), f32_at(s, 12)],
            validity: Validity(u32_at(s, 16)),
            left: eye(20),
            right: eye(32),
        });
    }
    Ok(DatagramHeader {
        sequence,
        sample_count: count,
    })
}
