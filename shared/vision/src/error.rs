//! The error type of the vision library.

/// Why a vision function refused its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    /// A buffer does not have the number of values its image size implies.
    #[error("{what}: expected {expected} values, got {got}")]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// An image dimension is zero.
    #[error("{what}: image size must be at least 1x1, got {height}x{width}")]
    EmptyImage {
        what: &'static str,
        height: usize,
        width: usize,
    },
    /// A scalar input (pixel spacing, ...) is not finite and positive.
    #[error("{what} must be finite and > 0, got {value}")]
    NotPositive { what: &'static str, value: f64 },
    /// A parameter struct failed validation; the text lists every problem with its key.
    #[error("invalid parameters: {0}")]
    InvalidParams(String),
}

/// Turns validation problems into [`VisionError::InvalidParams`] (or `Ok` when there are none).
pub(crate) fn check_params(
    params: &impl russ_core::validate::Validate,
    at: &str,
) -> Result<(), VisionError> {
    let mut problems = russ_core::validate::Problems::default();
    params.validate(at, &mut problems);
    if problems.is_empty() {
        Ok(())
    } else {
        let text: Vec<String> = problems.0.iter().map(ToString::to_string).collect();
        Err(VisionError::InvalidParams(text.join("; ")))
    }
}

/// Checks that `len` equals `expected`.
pub(crate) fn check_len(
    what: &'static str,
    expected: usize,
    len: usize,
) -> Result<(), VisionError> {
    if expected == len {
        Ok(())
    } else {
        Err(VisionError::LengthMismatch {
            what,
            expected,
            got: len,
        })
    }
}

/// Checks that an image has at least one pixel.
pub(crate) fn check_size(
    what: &'static str,
    height: usize,
    width: usize,
) -> Result<(), VisionError> {
    if height == 0 || width == 0 {
        Err(VisionError::EmptyImage {
            what,
            height,
            width,
        })
    } else {
        Ok(())
    }
}
