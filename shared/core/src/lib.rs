//! Shared contracts of gaze-russ: message types, the stage clock, latency recording and the
//! configuration schema with its validation.

pub mod validate;
