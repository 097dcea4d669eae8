//! `[sim]` and `[grabber]`: the simulated scene and the frame source.

use russ_core::validate::{Problems, Validate, key};
use russ_sim::{ContactParams, PhantomParams, ProbeParams, RenderParams, SweepParams};
use serde::Deserialize;

/// The simulated arm scan (DESIGN.md section 6).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimSection {
    pub phantom: PhantomParams,
    pub probe: ProbeParams,
    pub render: RenderParams,
    /// The scripted sweep the grabber follows when no robot simulator publishes a pose.
    pub sweep: SweepParams,
    pub contact: ContactParams,
}

impl Validate for SimSection {
    fn validate(&self, at: &str, p: &mut Problems) {
        self.phantom.validate(&key(at, "phantom"), p);
        self.probe.validate(&key(at, "probe"), p);
        self.render.validate(&key(at, "render"), p);
        self.sweep.validate(&key(at, "sweep"), p);
        self.contact.validate(&key(at, "contact"), p);
    }
}

/// Where frames come from.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GrabberSection {}

impl Validate for GrabberSection {
    fn validate(&self, _at: &str, _p: &mut Problems) {}
}
