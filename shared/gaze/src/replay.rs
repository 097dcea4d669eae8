//! Recorded gaze as a CSV file, for replaying a session through the same input path.
//!
//! Format v1, UTF-8 text, one sample per line, `\n` line ends:
//! ```text
//! # gaze-russ gaze replay v1
//! t_ns,screen_x,screen_y,valid
//! 1000000000,0.512,0.430,1
//! 1008333333,,,0
//! ```
//! - line 1: the exact comment above (the format and its version);
//! - line 2: the exact column header;
//! - `t_ns`: tracker timestamp, i64 ns;
//! - `screen_x`, `screen_y`: normalised screen coordinates (0..1, origin top-left, y down), f32
//!   written in Rust's shortest round-trip form; empty when `valid` is 0;
//! - `valid`: 1 for a gaze point, 0 for no gaze (blink, tracking lost).
//!
//! Blank lines and further `#` comment lines are ignored. The reader does not judge values
//! (NaN, range, time order): replayed samples go through [`crate::checks`] like live ones.

use crate::sample::TrackerSample;
use std::io::{BufRead, Write};

/// First line of a replay file.
pub const MAGIC_LINE: &str = "# gaze-russ gaze replay v1";
/// Second line of a replay file.
pub const HEADER_LINE: &str = "t_ns,screen_x,screen_y,valid";

/// Why a replay file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The underlying reader or writer failed.
    #[error("gaze replay I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The first two lines are not the v1 magic and header.
    #[error("not a gaze replay v1 file: line {line} is {found:?}, expected {expected:?}")]
    BadHeader {
        line: usize,
        found: String,
        expected: &'static str,
    },
    /// A data line could not be parsed.
    #[error("gaze replay line {line}: {reason} in {text:?}")]
    BadLine {
        line: usize,
        reason: &'static str,
        text: String,
    },
}

/// Writes a replay file.
#[derive(Debug)]
pub struct ReplayWriter<W: Write> {
    out: W,
}

impl<W: Write> ReplayWriter<W> {
    /// Starts a file on `out` (writes the two header lines).
    pub fn new(mut out: W) -> Result<Self, ReplayError> {
        writeln!(out, "{MAGIC_LINE}\n{HEADER_LINE}")?;
        Ok(Self { out })
    }

    /// Appends one sample; only the combined gaze point is recorded.
    pub fn write(&mut self, sample: &TrackerSample) -> Result<(), ReplayError> {
        if sample.validity.has(crate::sample::Validity::GAZE) {
            let [x, y] = sample.screen_xy;
            writeln!(self.out, "{},{x},{y},1", sample.timestamp_ns)?;
        } else {
            writeln!(self.out, "{},,,0", sample.timestamp_ns)?;
        }
        Ok(())
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> Result<W, ReplayError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Reads a replay file sample by sample (an iterator of results).
#[derive(Debug)]
pub struct ReplayReader<R: BufRead> {
    input: R,
    line: String,
    line_number: usize,
}

impl<R: BufRead> ReplayReader<R> {
    /// Opens `input`, checking the two header lines.
    pub fn new(mut input: R) -> Result<Self, ReplayError> {
        let mut line = String::new();
        for (number, expected) in [(1, MAGIC_LINE), (2, HEADER_LINE)] {
            line.clear();
            input.read_line(&mut line)?;
            let found = line.trim_end_matches(['\n', '\r']);
            if found != expected {
                return Err(ReplayError::BadHeader {
                    line: number,
                    found: found.to_string(),
                    expected,
                });
            }
        }
        Ok(Self {
            input,
            line,
            line_number: 2,
        })
    }

    /// The next sample, `Ok(None)` at the end of the file.
    pub fn next_sample(&mut self) -> Result<Option<TrackerSample>, ReplayError> {
        loop {
            self.line.clear();
            if self.input.read_line(&mut self.line)? == 0 {
                return Ok(None);
            }
            self.line_number += 1;
            let text = self.line.trim_end_matches(['\n', '\r']);
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            return parse_line(text)
                .map(Some)
                .map_err(|reason| ReplayError::BadLine {
                    line: self.line_number,
                    reason,
                    text: text.to_string(),
                });
        }
    }
}

impl<R: BufRead> Iterator for ReplayReader<R> {
    type Item = Result<TrackerSample, ReplayError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_sample().transpose()
    }
}

fn parse_line(text: &str) -> Result<TrackerSample, &'static str> {
    let mut fields = text.split(',');
    let mut field = || fields.next().ok_or("fewer than 4 fields");
    let (t, x, y, valid) = (field()?, field()?, field()?, field()?);
    if fields.next().is_some() {
        return Err("more than 4 fields");
    }
    let timestamp_ns: i64 = t.trim().parse().map_err(|_| "t_ns is not an integer")?;
    match valid.trim() {
        "0" => Ok(TrackerSample::invalid(timestamp_ns)),
        "1" => {
            let x: f32 = x.trim().parse().map_err(|_| "screen_x is not a number")?;
            let y: f32 = y.trim().parse().map_err(|_| "screen_y is not a number")?;
            Ok(TrackerSample::gaze(timestamp_ns, [x, y]))
        }
        _ => Err("valid is neither 0 nor 1"),
    }
}
