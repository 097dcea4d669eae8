//! russ-sim (being written).
