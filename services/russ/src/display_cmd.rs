//! `russ display --snapshot FILE.png`: asks the running operator display for what its window
//! shows; `russ demo` takes one per scan phase the same way.

use russ_core::messages::{DisplayRequest, fixed_text, text_of};
use russ_core::monotonic_ns;
use russ_ipc::{ChannelOpenError, Ipc, ReceiveError, SendError, channels};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Why a snapshot was not written.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    #[error("the snapshot path {0} is longer than a request carries (255 bytes) or not UTF-8")]
    Path(PathBuf),
    #[error("cannot resolve the snapshot's folder {path}: {source}")]
    Folder {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Send(#[from] SendError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error("no operator display is running (nobody took the request)")]
    NoDisplay,
    #[error("the display did not answer within {0:?}")]
    Timeout(Duration),
    #[error("the display refused: {0}")]
    Refused(String),
}

/// Asks the display for a snapshot to `path` (made absolute here) and waits for its answer.
pub fn snapshot(ipc: &Ipc, path: &Path, timeout: Duration) -> Result<String, SnapshotError> {
    let path = absolute(path)?;
    let text = path
        .to_str()
        .ok_or_else(|| SnapshotError::Path(path.clone()))?;
    let (field, whole) = fixed_text(text);
    if !whole || text.len() >= field.len() {
        return Err(SnapshotError::Path(path.clone()));
    }
    let replies = ipc.value_subscriber::<channels::DisplayReplies>()?;
    let requests = ipc.value_publisher::<channels::DisplayRequests>()?;
    let id = (u64::from(std::process::id()) << 32) ^ monotonic_ns();
    let request = DisplayRequest {
        t_ns: monotonic_ns(),
        id,
        kind: DisplayRequest::SNAPSHOT,
        path: field,
    };
    let deadline = Instant::now() + timeout;
    // A publisher created just now may not be connected to the display yet: send until
    // somebody takes it.
    while requests.send(request)? == 0 {
        if Instant::now() >= deadline {
            return Err(SnapshotError::NoDisplay);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    while Instant::now() < deadline {
        while let Some(reply) = replies.receive()? {
            if reply.id != id {
                continue;
            }
            let message = text_of(&reply.message).unwrap_or("?").to_string();
            return if reply.ok != 0 {
                Ok(message)
            } else {
                Err(SnapshotError::Refused(message))
            };
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Err(SnapshotError::Timeout(timeout))
}

fn absolute(path: &Path) -> Result<PathBuf, SnapshotError> {
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let folder = std::fs::canonicalize(&folder).map_err(|source| SnapshotError::Folder {
        path: folder.clone(),
        source,
    })?;
    let name = path
        .file_name()
        .ok_or_else(|| SnapshotError::Path(path.to_path_buf()))?;
    Ok(folder.join(name))
}
