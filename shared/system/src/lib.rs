//! The whole config of a gaze-russ system, as `russ check`, `russ up` and the tools read it.
//!
//! Each process reads only its own sections (`russ_config::Common` and the section types of
//! its libraries); this crate composes every section into one schema that rejects unknown keys
//! anywhere, so a typo in any section is caught before a service starts. It depends on every
//! domain library, which is why no service links it. [`loopback`] gives the systems the tools
//! generate their own ports.

pub mod loopback;

use russ_config::{ConfigError, ServiceSpec, Sizes, SupervisorSection, SystemSection};
use russ_core::validate::{Problems, Validate, key};
use russ_ipc::graph::{ExtraService, Graph, SERVICES};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// A whole system: `config/sim.toml` is the simulated default.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SystemConfig {
    pub system: SystemSection,
    pub supervisor: SupervisorSection,
    /// The services `russ up` starts, by name.
    pub services: BTreeMap<String, ServiceSpec>,
    pub sizes: Sizes,
    /// The simulated phantom, probe and scripted sweep (simulation only).
    pub sim: russ_sim::SimSection,
    /// Frame source.
    pub grabber: russ_config::GrabberSection,
    /// Eye-tracker source, gaze heatmaps.
    pub gaze: russ_gaze::GazeSection,
    /// The 64-frame history.
    pub history: russ_perception::HistorySection,
    /// Model runtime, estimator and segmenter.
    pub models: russ_perception::ModelsSection,
    /// FRI link, kinematics, control laws and guards.
    pub robot: russ_robot::config::RobotSection,
    /// Where the recordings go.
    pub recorder: russ_config::RecorderSection,
    /// The operator display's window and overlays.
    pub display: russ_config::DisplaySection,
}

impl Validate for SystemConfig {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.system.validate(&key(at, "system"), p);
        self.supervisor.validate(&key(at, "supervisor"), p);
        self.sizes.validate(&key(at, "sizes"), p);
        self.sim.validate(&key(at, "sim"), p);
        self.grabber.validate(&key(at, "grabber"), p);
        self.gaze.validate(&key(at, "gaze"), p);
        self.history.validate(&key(at, "history"), p);
        self.models.validate(&key(at, "models"), p);
        self.robot.validate(&key(at, "robot"), p);
        self.recorder.validate(&key(at, "recorder"), p);
        self.display.validate(&key(at, "display"), p);
        for (name, spec) in &self.services {
            let at_service = key(&key(at, "services"), name);
            if !SERVICES.contains(&name.as_str()) && spec.command.is_empty() {
                p.push(
                    at_service.clone(),
                    format!("{name:?}"),
                    format!("one of {SERVICES:?}, or any name with a `command`"),
                );
            }
            spec.validate(&at_service, p);
        }
    }
}

impl SystemConfig {
    /// Reads, parses and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        russ_config::load(path)
    }

    /// Parses and validates `text`; `path` only names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        russ_config::parse(text, path)
    }

    /// The channel graph of the enabled services, those a config adds with a `command`
    /// (and its declared channels) included.
    pub fn channel_graph(&self) -> Graph {
        let enabled = self
            .services
            .iter()
            .filter(|(_, spec)| spec.enabled)
            .map(|(name, _)| name.as_str());
        let extra = self
            .services
            .iter()
            // A built-in name with a `command` is a replacement binary of that service.
            .filter(|(name, spec)| spec.enabled && !SERVICES.contains(&name.as_str()))
            .map(|(name, spec)| ExtraService {
                name: name.clone(),
                publishes: spec.publishes.clone(),
                subscribes: spec.subscribes.clone(),
            })
            .collect();
        Graph::new(enabled, extra)
    }

    /// The sections every service reads.
    pub fn common(&self) -> russ_config::Common {
        russ_config::Common {
            system: self.system.clone(),
            sizes: self.sizes.clone(),
            services: self.services.clone(),
        }
    }
}
