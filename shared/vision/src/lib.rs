//! russ-vision (being written).
