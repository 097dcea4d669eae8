//! The channel graph: who publishes and who subscribes to every channel, declared once.
//!
//! [`CHANNELS`] is the only place that says which service opens which channel. The service
//! runtime refuses a port that a built-in service has not declared here
//! ([`ChannelOpenError::Undeclared`](crate::ChannelOpenError::Undeclared)), so the table cannot
//! drift from the code; `russ check` checks a config's services against it ([`Graph::problems`])
//! and `russ graph` prints it ([`Graph::text`], [`Graph::dot`]).
//!
//! Participants are the built-in services ([`SERVICES`]), the `russ` tools (names starting
//! with `russ `, e.g. `russ scan`), and services a config adds with a `command`, which declare
//! their channels in the config (`publishes`, `subscribes`).

use std::fmt::Write as _;

/// The built-in services; each is the binary `russ-<name>`.
pub const SERVICES: [&str; 10] = [
    "grabber",
    "gaze",
    "history",
    "estimator",
    "segmenter",
    "vessel-map",
    "controller",
    "robot-sim",
    "recorder",
    "display",
];

/// How much a subscriber depends on a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Without a publisher the subscriber cannot do its job (`russ check` refuses the config).
    Required,
    /// The subscriber works without it (a fallback, a simulation side channel, requests).
    Optional,
}

/// One subscription.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Subscription {
    pub by: &'static str,
    pub need: Need,
}

const fn req(by: &'static str) -> Subscription {
    Subscription {
        by,
        need: Need::Required,
    }
}

const fn opt(by: &'static str) -> Subscription {
    Subscription {
        by,
        need: Need::Optional,
    }
}

/// One channel and its participants.
#[derive(Debug, Clone, Copy)]
pub struct ChannelSpec {
    /// The iceoryx2 service name (`channels::*::NAME`).
    pub name: &'static str,
    /// What one sample is.
    pub carries: &'static str,
    pub publishers: &'static [&'static str],
    pub subscribers: &'static [Subscription],
    /// More than one publisher is the design (one per service, or both ends of the FRI link);
    /// otherwise a second publisher is a configuration error.
    pub many_publishers: bool,
}

/// Every channel of the system, in pipeline order.
pub const CHANNELS: &[ChannelSpec] = &[
    ChannelSpec {
        name: "russ/frame",
        carries: "B-mode frame",
        publishers: &["grabber"],
        subscribers: &[
            req("gaze"),
            req("segmenter"),
            req("vessel-map"),
            opt("recorder"),
            opt("display"),
        ],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/sim-truth",
        carries: "simulator truth of a frame",
        publishers: &["grabber"],
        subscribers: &[opt("gaze"), opt("recorder"), opt("russ demo")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/gaze-sample",
        carries: "gaze sample",
        publishers: &["gaze"],
        subscribers: &[opt("recorder"), opt("display")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/gaze-heatmap",
        carries: "raw gaze heatmap of a frame",
        publishers: &["gaze"],
        subscribers: &[req("history"), opt("recorder"), opt("display")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/history-window",
        carries: "64-frame gaze/mask window",
        publishers: &["history"],
        subscribers: &[req("estimator")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/attention",
        carries: "attention map",
        publishers: &["estimator"],
        subscribers: &[
            opt("segmenter"),
            opt("recorder"),
            opt("grabber"),
            opt("display"),
        ],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/mask",
        carries: "vessel mask, target, confidence",
        publishers: &["segmenter"],
        subscribers: &[
            req("controller"),
            opt("history"),
            opt("russ experiment"),
            opt("recorder"),
            opt("grabber"),
            opt("russ replay"),
            opt("russ demo"),
            opt("display"),
        ],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/vessel-map",
        carries: "every vessel of a frame, for the drift correction",
        publishers: &["vessel-map"],
        subscribers: &[opt("history"), opt("recorder")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/scan-request",
        carries: "scan start/stop/resume",
        publishers: &["russ scan", "russ bench", "display"],
        subscribers: &[opt("controller")],
        many_publishers: true,
    },
    ChannelSpec {
        name: "russ/robot-state",
        carries: "robot state",
        publishers: &["controller"],
        subscribers: &[
            opt("grabber"),
            opt("russ scan"),
            opt("russ robot"),
            opt("russ bench"),
            opt("russ experiment"),
            opt("recorder"),
            opt("display"),
        ],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/robot-app-request",
        carries: "operator request to the robot application",
        publishers: &["russ robot"],
        subscribers: &[opt("robot-sim")],
        many_publishers: true,
    },
    ChannelSpec {
        name: "russ/probe-truth",
        carries: "simulated probe pose",
        publishers: &["robot-sim"],
        subscribers: &[opt("grabber"), opt("russ experiment")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/link-health",
        carries: "FRI link conditions",
        publishers: &["controller", "robot-sim"],
        subscribers: &[
            opt("russ status"),
            opt("russ robot"),
            opt("russ bench"),
            opt("recorder"),
        ],
        many_publishers: true,
    },
    ChannelSpec {
        name: "russ/display-geometry",
        carries: "where the display draws the image",
        publishers: &["display"],
        subscribers: &[opt("gaze"), opt("russ display")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/display-request",
        carries: "snapshot request to the display",
        publishers: &["russ display", "russ demo"],
        subscribers: &[opt("display")],
        many_publishers: true,
    },
    ChannelSpec {
        name: "russ/display-reply",
        carries: "the display's answer to a request",
        publishers: &["display"],
        subscribers: &[opt("russ display"), opt("russ demo")],
        many_publishers: false,
    },
    ChannelSpec {
        name: "russ/heartbeat",
        carries: "heartbeat",
        publishers: &SERVICES,
        subscribers: &[opt("russ up"), opt("recorder")],
        many_publishers: true,
    },
    ChannelSpec {
        name: "russ/latency",
        carries: "latency table",
        publishers: &SERVICES,
        subscribers: &[
            opt("russ latency"),
            opt("russ bench"),
            opt("recorder"),
            opt("display"),
        ],
        many_publishers: true,
    },
];

/// Whether a port is for sending or receiving.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Publish,
    Subscribe,
}

/// The declaration of `channel`, if it is a channel of the system.
pub fn spec(channel: &str) -> Option<&'static ChannelSpec> {
    CHANNELS.iter().find(|c| c.name == channel)
}

/// Whether process `process` may open `channel` in `role`: any process that is not a built-in
/// service (tools, test peers) may; a built-in service only as [`CHANNELS`] declares.
pub fn permits(process: &str, channel: &str, role: Role) -> bool {
    if !SERVICES.contains(&process) {
        return true;
    }
    spec(channel).is_some_and(|c| match role {
        Role::Publish => c.publishers.contains(&process),
        Role::Subscribe => c.subscribers.iter().any(|s| s.by == process),
    })
}

/// A service a config adds (`[services.NAME] command = [...]`) with its declared channels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExtraService {
    pub name: String,
    pub publishes: Vec<String>,
    /// Subscriptions of an added service are taken as required.
    pub subscribes: Vec<String>,
}

/// What is wrong with a set of services.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GraphProblem {
    /// A required subscription that no running service publishes.
    NoPublisher {
        subscriber: String,
        channel: &'static str,
    },
    /// Two services publishing a single-publisher channel.
    TwoPublishers {
        channel: &'static str,
        publishers: Vec<String>,
    },
    /// An added service names a channel that does not exist.
    UnknownChannel { service: String, channel: String },
}

impl std::fmt::Display for GraphProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GraphProblem::NoPublisher {
                subscriber,
                channel,
            } => write!(
                f,
                "{subscriber} subscribes to {channel}, which no enabled service publishes"
            ),
            GraphProblem::TwoPublishers {
                channel,
                publishers,
            } => write!(
                f,
                "{channel} has one publisher by design, but {} would publish it",
                publishers.join(" and ")
            ),
            GraphProblem::UnknownChannel { service, channel } => write!(
                f,
                "service {service} declares channel {channel:?}, which does not exist (known: {})",
                CHANNELS
                    .iter()
                    .map(|c| c.name)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
}

/// The channels between one system's services: the built-in ones it runs and the ones its
/// config adds.
#[derive(Debug, Clone)]
pub struct Graph {
    builtin: Vec<&'static str>,
    extra: Vec<ExtraService>,
}

/// One channel's participants in a [`Graph`].
struct Edges {
    spec: &'static ChannelSpec,
    publishers: Vec<String>,
    subscribers: Vec<(String, Need)>,
}

impl Graph {
    /// The graph of the built-in services `enabled` (others are ignored) and `extra`.
    pub fn new<'a>(enabled: impl IntoIterator<Item = &'a str>, extra: Vec<ExtraService>) -> Self {
        let enabled: Vec<&str> = enabled.into_iter().collect();
        let builtin = SERVICES
            .iter()
            .copied()
            .filter(|s| enabled.contains(s))
            .collect();
        Graph { builtin, extra }
    }

    /// Every built-in service and nothing else.
    pub fn full() -> Self {
        Graph::new(SERVICES, Vec::new())
    }

    fn runs(&self, who: &str) -> bool {
        self.builtin.contains(&who) || who.starts_with("russ ")
    }

    fn edges(&self) -> Vec<Edges> {
        CHANNELS
            .iter()
            .map(|spec| {
                let mut publishers: Vec<String> = spec
                    .publishers
                    .iter()
                    .filter(|p| self.runs(p))
                    .map(|p| p.to_string())
                    .collect();
                let mut subscribers: Vec<(String, Need)> = spec
                    .subscribers
                    .iter()
                    .filter(|s| self.runs(s.by))
                    .map(|s| (s.by.to_string(), s.need))
                    .collect();
                for extra in &self.extra {
                    if extra.publishes.iter().any(|c| c == spec.name) {
                        publishers.push(extra.name.clone());
                    }
                    if extra.subscribes.iter().any(|c| c == spec.name) {
                        subscribers.push((extra.name.clone(), Need::Required));
                    }
                }
                Edges {
                    spec,
                    publishers,
                    subscribers,
                }
            })
            .collect()
    }

    /// Required subscriptions nobody publishes, second publishers of single-publisher
    /// channels, and channels of added services that do not exist.
    pub fn problems(&self) -> Vec<GraphProblem> {
        let mut problems = Vec::new();
        for extra in &self.extra {
            for channel in extra.publishes.iter().chain(&extra.subscribes) {
                if spec(channel).is_none() {
                    problems.push(GraphProblem::UnknownChannel {
                        service: extra.name.clone(),
                        channel: channel.clone(),
                    });
                }
            }
        }
        for edges in self.edges() {
            let services: Vec<String> = edges
                .publishers
                .iter()
                .filter(|p| !p.starts_with("russ "))
                .cloned()
                .collect();
            if !edges.spec.many_publishers && services.len() > 1 {
                problems.push(GraphProblem::TwoPublishers {
                    channel: edges.spec.name,
                    publishers: services,
                });
            }
            for (subscriber, need) in &edges.subscribers {
                if *need == Need::Required && edges.publishers.is_empty() {
                    problems.push(GraphProblem::NoPublisher {
                        subscriber: subscriber.clone(),
                        channel: edges.spec.name,
                    });
                }
            }
        }
        problems
    }

    /// One line per channel: `publishers -> channel (what) -> subscribers`; optional
    /// subscribers in brackets.
    pub fn text(&self) -> String {
        let mut out = String::new();
        for edges in self.edges() {
            let publishers = if edges.publishers.is_empty() {
                "(nobody)".to_string()
            } else {
                edges.publishers.join(", ")
            };
            let subscribers = if edges.subscribers.is_empty() {
                "(nobody yet)".to_string()
            } else {
                edges
                    .subscribers
                    .iter()
                    .map(|(s, need)| match need {
                        Need::Required => s.clone(),
                        Need::Optional => format!("[{s}]"),
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let _ = writeln!(
                out,
                "{publishers} -> {} ({}) -> {subscribers}",
                edges.spec.name, edges.spec.carries
            );
        }
        out
    }

    /// The graph in Graphviz `dot`: processes as boxes (tools as ellipses), channels as
    /// labelled edges, optional subscriptions dashed. The heartbeat and latency channels,
    /// which every service publishes, are left out to keep the data flow readable.
    pub fn dot(&self) -> String {
        let mut out = String::from(
            "digraph gaze_russ {\n  rankdir=LR;\n  node [shape=box, fontname=\"Helvetica\"];\n  edge [fontname=\"Helvetica\", fontsize=10];\n",
        );
        let mut nodes: Vec<String> = Vec::new();
        let mut lines = String::new();
        for edges in self.edges() {
            if matches!(edges.spec.name, "russ/heartbeat" | "russ/latency") {
                continue;
            }
            for p in &edges.publishers {
                for (s, need) in &edges.subscribers {
                    let style = match need {
                        Need::Required => "",
                        Need::Optional => ", style=dashed",
                    };
                    let _ = writeln!(
                        lines,
                        "  \"{p}\" -> \"{s}\" [label=\"{}\"{style}];",
                        edges.spec.name
                    );
                }
            }
            for who in edges
                .publishers
                .iter()
                .chain(edges.subscribers.iter().map(|(s, _)| s))
            {
                if !nodes.contains(who) {
                    nodes.push(who.clone());
                }
            }
        }
        for node in &nodes {
            let shape = if node.starts_with("russ ") {
                " [shape=ellipse]"
            } else {
                ""
            };
            let _ = writeln!(out, "  \"{node}\"{shape};");
        }
        out.push_str(&lines);
        out.push_str("}\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_system_has_no_problems() {
        assert_eq!(Graph::full().problems(), vec![]);
    }

    #[test]
    fn every_declared_participant_is_a_service_or_a_tool() {
        for c in CHANNELS {
            for who in c
                .publishers
                .iter()
                .chain(c.subscribers.iter().map(|s| &s.by))
            {
                assert!(
                    SERVICES.contains(who) || who.starts_with("russ "),
                    "{}: {who}",
                    c.name
                );
            }
            if !c.many_publishers {
                let services = c.publishers.iter().filter(|p| SERVICES.contains(p));
                assert!(
                    services.count() <= 1,
                    "{} has two service publishers",
                    c.name
                );
            }
        }
    }

    #[test]
    fn a_required_channel_without_its_publisher_is_named() {
        let graph = Graph::new(SERVICES.iter().copied().filter(|s| *s != "grabber"), vec![]);
        let problems = graph.problems();
        for subscriber in ["gaze", "segmenter"] {
            assert!(
                problems.contains(&GraphProblem::NoPublisher {
                    subscriber: subscriber.into(),
                    channel: "russ/frame"
                }),
                "{problems:?}"
            );
        }
        // Optional subscriptions (the grabber's probe truth in a lab without robot-sim) are
        // not problems.
        let lab = Graph::new(
            SERVICES.iter().copied().filter(|s| *s != "robot-sim"),
            vec![],
        );
        assert_eq!(lab.problems(), vec![]);
    }

    #[test]
    fn an_added_publisher_of_a_single_publisher_channel_is_refused() {
        let bridge = ExtraService {
            name: "frame-bridge".into(),
            publishes: vec!["russ/frame".into()],
            subscribes: vec!["russ/robot-stat".into()],
        };
        let problems = Graph::new(SERVICES, vec![bridge.clone()]).problems();
        assert!(problems.contains(&GraphProblem::TwoPublishers {
            channel: "russ/frame",
            publishers: vec!["grabber".into(), "frame-bridge".into()],
        }));
        assert!(problems.contains(&GraphProblem::UnknownChannel {
            service: "frame-bridge".into(),
            channel: "russ/robot-stat".into(),
        }));
        // In place of the built-in grabber it is fine.
        let replaced = ExtraService {
            subscribes: vec![],
            ..bridge
        };
        let graph = Graph::new(
            SERVICES.iter().copied().filter(|s| *s != "grabber"),
            vec![replaced],
        );
        assert_eq!(graph.problems(), vec![]);
        assert!(
            graph
                .text()
                .contains("frame-bridge -> russ/frame (B-mode frame) -> gaze, segmenter")
        );
    }

    #[test]
    fn services_may_open_only_what_they_declare() {
        assert!(permits("segmenter", "russ/frame", Role::Subscribe));
        assert!(!permits("segmenter", "russ/frame", Role::Publish));
        assert!(!permits("controller", "russ/probe-truth", Role::Subscribe));
        assert!(permits("russ-scan-42", "russ/scan-request", Role::Publish));
        assert!(permits("grabber", "russ/heartbeat", Role::Publish));
    }

    #[test]
    fn dot_names_every_data_channel_once_per_edge() {
        let dot = Graph::full().dot();
        assert!(dot.starts_with("digraph gaze_russ {"));
        assert!(dot.contains("\"grabber\" -> \"segmenter\" [label=\"russ/frame\"];"));
        assert!(
            dot.contains(
                "\"estimator\" -> \"segmenter\" [label=\"russ/attention\", style=dashed];"
            )
        );
        assert!(!dot.contains("russ/heartbeat"));
        assert!(dot.trim_end().ends_with('}'));
    }
}
