//! russ-robot (being written).
