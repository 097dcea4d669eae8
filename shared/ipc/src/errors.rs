//! One error enum per operation.

use thiserror::Error;

/// Opening this process's node.
#[derive(Debug, Error)]
pub enum IpcOpenError {
    #[error("invalid domain name {0:?}: use 1-32 characters of A-Z, a-z, 0-9, '_' and '-'")]
    InvalidDomain(String),
    #[error("invalid process name {0:?} for an iceoryx2 node")]
    InvalidProcessName(String),
    #[error("cannot create the iceoryx2 node {process:?}: {detail}")]
    Node { process: String, detail: String },
}

/// Opening a channel (service plus port).
#[derive(Debug, Error)]
pub enum ChannelOpenError {
    #[error(
        "channel {service}: another process uses a different shape (this process expects {expected}); \
         check that every service reads the same image and tensor sizes from the config"
    )]
    ShapeMismatch {
        service: &'static str,
        expected: String,
    },
    #[error(
        "channel {service}: another process uses a different message type or layout; \
         rebuild all services from the same source"
    )]
    TypeMismatch { service: &'static str },
    #[error("channel {service}: another process created it with smaller capacities: {detail}")]
    CapacityMismatch {
        service: &'static str,
        detail: String,
    },
    #[error("channel {service}: {detail}")]
    Other {
        service: &'static str,
        detail: String,
    },
}

/// Publishing a sample.
#[derive(Debug, Error)]
pub enum SendError {
    #[error("channel {service}: cannot loan a sample: {detail}")]
    Loan {
        service: &'static str,
        detail: String,
    },
    #[error("channel {service}: cannot send: {detail}")]
    Send {
        service: &'static str,
        detail: String,
    },
}

/// Receiving a sample.
#[derive(Debug, Error)]
pub enum ReceiveError {
    #[error("channel {service}: cannot receive: {detail}")]
    Receive {
        service: &'static str,
        detail: String,
    },
    #[error("channel {service}: sample has {found} elements, expected {expected}")]
    LengthMismatch {
        service: &'static str,
        expected: usize,
        found: usize,
    },
}
