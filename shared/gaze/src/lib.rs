//! russ-gaze (being written).
