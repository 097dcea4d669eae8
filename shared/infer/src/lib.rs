//! russ-infer (being written).
