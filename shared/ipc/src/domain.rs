//! A domain: one system instance's private namespace of iceoryx2 resources.

use crate::errors::IpcOpenError;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// An isolated set of services. Every file iceoryx2 creates for it starts with
/// `russ_<name>_`, so two systems (or two tests) on one host never share a service.
#[derive(Debug, Clone)]
pub struct Domain {
    name: String,
    config: Config,
}

impl Domain {
    /// `name` must be 1-32 characters of `[A-Za-z0-9_-]`.
    pub fn new(name: &str) -> Result<Self, IpcOpenError> {
        let valid = !name.is_empty()
            && name.len() <= 32
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !valid {
            return Err(IpcOpenError::InvalidDomain(name.to_string()));
        }
        // Start from the built-in defaults, not a config file found in the working directory:
        // the system's behaviour must not depend on where a process was started.
        let mut config = Config::default();
        config.global.prefix = FileName::new(Self::prefix_of(name).as_bytes())
            .map_err(|_| IpcOpenError::InvalidDomain(name.to_string()))?;
        Ok(Domain {
            name: name.to_string(),
            config,
        })
    }

    /// The domain named by `RUSS_DOMAIN`, or `default`.
    pub fn from_env() -> Result<Self, IpcOpenError> {
        Self::new(&std::env::var("RUSS_DOMAIN").unwrap_or_else(|_| "default".to_string()))
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub(crate) fn config(&self) -> &Config {
        &self.config
    }

    fn prefix_of(name: &str) -> String {
        format!("russ_{name}_")
    }

    /// The file-name prefix of this domain's resources.
    pub fn file_prefix(&self) -> String {
        Self::prefix_of(&self.name)
    }

    /// Files of this domain that exist now, in the shared-memory directory and iceoryx2's
    /// root directory (used to prove a clean shutdown).
    pub fn leftover_files(&self) -> Vec<std::path::PathBuf> {
        let prefix = self.file_prefix();
        let root = std::path::PathBuf::from(self.config.global.root_path().to_string());
        let mut found = Vec::new();
        let mut stack = vec![std::path::PathBuf::from("/dev/shm"), root];
        while let Some(dir) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    stack.push(path);
                } else if entry.file_name().to_string_lossy().starts_with(&prefix) {
                    found.push(path);
                }
            }
        }
        found.sort();
        found
    }

    /// Deletes every file of this domain and returns their paths. Only for when no process of
    /// the domain runs any more (after `russ up` stopped its children, or after a test): the
    /// per-domain management segment and the files of SIGKILLed nodes would otherwise stay.
    pub fn remove_leftover_files(&self) -> Vec<std::path::PathBuf> {
        let files = self.leftover_files();
        for path in &files {
            let _ = std::fs::remove_file(path);
        }
        files
    }
}

/// Removes the resources of every dead node of `domain` (processes killed without cleaning
/// up). Returns how many dead nodes were cleaned.
pub fn remove_domain_files(domain: &Domain) -> usize {
    let mut cleaned = 0;
    let _ = Node::<iceoryx2::service::ipc::Service>::list(domain.config(), |state| {
        if let NodeState::Dead(dead) = state
            && dead.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    });
    cleaned
}
