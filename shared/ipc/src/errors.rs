//! One error enum per operation.

use thiserror::Error;

/// An iceoryx2 error, kept as the cause.
pub type IceoryxError = Box<dyn std::error::Error + Send + Sync>;

/// Opening this process's node.
#[derive(Debug, Error)]
pub enum IpcOpenError {
    #[error("invalid domain name {0:?}: use 1-32 characters of A-Z, a-z, 0-9, '_' and '-'")]
    InvalidDomain(String),
    #[error("invalid process name {0:?} for an iceoryx2 node")]
    InvalidProcessName(String),
    #[error("cannot create the iceoryx2 node {process:?}: {source}")]
    Node {
        process: String,
        source: IceoryxError,
    },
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
    #[error("channel {service}: another process created it with smaller capacities: {source}")]
    CapacityMismatch {
        service: &'static str,
        source: IceoryxError,
    },
    #[error(
        "channel {service}: the {process} service does not {role} it in the channel graph \
         (shared/ipc/src/graph.rs)"
    )]
    Undeclared {
        service: &'static str,
        process: String,
        role: &'static str,
    },
    #[error(
        "channel {service}: it takes {max} publisher(s) and has them: another process already \
         publishes it (a second system on this domain, or the same service started twice)"
    )]
    PublishersFull { service: &'static str, max: usize },
    #[error("channel {service}: {source}")]
    Other {
        service: &'static str,
        source: IceoryxError,
    },
}

/// Publishing a sample.
#[derive(Debug, Error)]
pub enum SendError {
    #[error("channel {service}: cannot loan a sample: {source}")]
    Loan {
        service: &'static str,
        source: IceoryxError,
    },
    #[error("channel {service}: cannot send: {source}")]
    Send {
        service: &'static str,
        source: IceoryxError,
    },
}

/// Receiving a sample.
#[derive(Debug, Error)]
pub enum ReceiveError {
    #[error("channel {service}: cannot receive: {source}")]
    Receive {
        service: &'static str,
        source: IceoryxError,
    },
    #[error("channel {service}: sample has {found} elements, expected {expected}")]
    LengthMismatch {
        service: &'static str,
        expected: usize,
        found: usize,
    },
}
