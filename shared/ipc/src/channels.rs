//! Every channel of the system, with its service name and capacities, in one place.

use russ_core::latency::LatencySnapshot;
use russ_core::messages::*;
use std::fmt::Debug;

/// The capacities of a service, fixed when the first process creates it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Samples a late-joining subscriber receives from each publisher's past.
    pub history: usize,
    /// Samples a subscriber can have queued; when full the oldest is replaced.
    pub subscriber_buffer: usize,
    /// Samples a subscriber can hold at once (including ones it still reads from).
    pub subscriber_borrowed: usize,
    /// Samples a publisher can have loaned and not yet sent.
    pub publisher_loans: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
}

/// A per-frame channel: a typed header and a slice payload whose length the [`crate::Shape`] fixes.
pub trait SliceChannel {
    const NAME: &'static str;
    type Header: Debug + Default + Copy + iceoryx2::prelude::ZeroCopySend + 'static;
    type Elem: Debug + Default + Copy + iceoryx2::prelude::ZeroCopySend + 'static;
    const CAPACITY: Capacity;
}

/// A channel of small fixed-size values.
pub trait ValueChannel {
    const NAME: &'static str;
    type Msg: Debug + Default + Copy + iceoryx2::prelude::ZeroCopySend + 'static;
    const CAPACITY: Capacity;
}

/// Per-frame data: one publisher (a second, from a second system on the domain or a service
/// started twice, is refused: a restarted publisher first removes its dead predecessor's port,
/// `Ipc::open`), a few subscribers, a short buffer so a consumer that is briefly late still
/// sees every frame, and the newest frame for a consumer that (re)joins.
const PER_FRAME: Capacity = Capacity {
    history: 1,
    subscriber_buffer: 4,
    subscriber_borrowed: 4,
    publisher_loans: 2,
    max_publishers: 1,
    max_subscribers: 12,
    max_nodes: 24,
};

/// Per-frame data the recorder keeps: as [`PER_FRAME`], with half a second of frames at 30 Hz
/// queued for a consumer that is not run for a while (the recorder on a busy host must not
/// lose one). The windows stay at [`PER_FRAME`]: 2 MB each, and only the estimator reads them.
const PER_FRAME_RECORDED: Capacity = Capacity {
    subscriber_buffer: 16,
    ..PER_FRAME
};

macro_rules! slice_channel {
    ($(#[$doc:meta])* $name:ident, $service:literal, $header:ty, $elem:ty, $cap:expr) => {
        $(#[$doc])*
        pub struct $name;
        impl SliceChannel for $name {
            const NAME: &'static str = $service;
            type Header = $header;
            type Elem = $elem;
            const CAPACITY: Capacity = $cap;
        }
    };
}

macro_rules! value_channel {
    ($(#[$doc:meta])* $name:ident, $service:literal, $msg:ty, $cap:expr) => {
        $(#[$doc])*
        pub struct $name;
        impl ValueChannel for $name {
            const NAME: &'static str = $service;
            type Msg = $msg;
            const CAPACITY: Capacity = $cap;
        }
    };
}

slice_channel!(
    /// B-mode frames from the grabber.
    Frames, "russ/frame", UsFrameHeader, u8, PER_FRAME_RECORDED
);
slice_channel!(
    /// The simulator's per-frame truth, published beside each simulated frame.
    SimTruth, "russ/sim-truth", SimTruthHeader, u8, PER_FRAME_RECORDED
);
slice_channel!(
    /// One raw gaze heatmap per frame.
    GazeHeatmaps, "russ/gaze-heatmap", GazeHeatmapHeader, f32, PER_FRAME_RECORDED
);
slice_channel!(
    /// The estimator's input windows (64 gaze + 64 mask frames).
    HistoryWindows, "russ/history-window", HistoryWindowHeader, f32, PER_FRAME
);
slice_channel!(
    /// Attention heatmaps from the estimator.
    Attention, "russ/attention", AttentionHeader, f32, PER_FRAME_RECORDED
);
slice_channel!(
    /// Segmentation results with the target vessel and the confidence-map result.
    Masks, "russ/mask", VesselMaskHeader, u8, PER_FRAME_RECORDED
);

slice_channel!(
    /// Every vessel of a frame (the segmenter model's mask for an all-zero attention, made by
    /// the vessel-map service), every `models.vessel_map_every_frames`, for the history's drift
    /// correction.
    VesselMaps, "russ/vessel-map", VesselMapHeader, u8, PER_FRAME_RECORDED
);

value_channel!(
    /// Gaze samples as ingested (for recording); a tracker at 133 Hz fills 64 in about 0.5 s.
    GazeSamples,
    "russ/gaze-sample",
    GazeSample,
    Capacity {
        history: 0,
        subscriber_buffer: 64,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 2,
        max_subscribers: 6,
        max_nodes: 16
    }
);
value_channel!(
    /// The controller's robot state; most consumers read the newest, the recorder every one
    /// (128 ms of them at 1 kHz queue while it is not run).
    RobotStates,
    "russ/robot-state",
    RobotState,
    Capacity {
        history: 1,
        subscriber_buffer: 128,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 1,
        max_subscribers: 12,
        max_nodes: 24
    }
);
value_channel!(
    /// The simulated robot's true probe pose, for the renderer.
    ProbeTruths,
    "russ/probe-truth",
    ProbeTruth,
    Capacity {
        history: 1,
        subscriber_buffer: 4,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 1,
        max_subscribers: 4,
        max_nodes: 16
    }
);
value_channel!(
    /// Scan start/stop requests to the controller.
    ScanRequests,
    "russ/scan-request",
    ScanRequest,
    Capacity {
        history: 0,
        subscriber_buffer: 4,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 4,
        max_subscribers: 2,
        max_nodes: 16
    }
);
value_channel!(
    /// Operator requests to the simulated robot application (`russ robot ...`).
    RobotAppRequests,
    "russ/robot-app-request",
    RobotAppRequest,
    Capacity {
        history: 0,
        subscriber_buffer: 4,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 4,
        max_subscribers: 2,
        max_nodes: 16
    }
);
value_channel!(
    /// FRI link conditions of the controller and of robot-sim; a new reader gets each one's last.
    LinkHealths,
    "russ/link-health",
    LinkHealth,
    Capacity {
        history: 1,
        subscriber_buffer: 8,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 2,
        max_subscribers: 8,
        max_nodes: 16
    }
);
value_channel!(
    /// Where the operator display draws the image; a new reader (a restarted gaze service) gets
    /// the last layout.
    DisplayGeometries,
    "russ/display-geometry",
    DisplayGeometry,
    Capacity {
        history: 1,
        subscriber_buffer: 4,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 1,
        max_subscribers: 4,
        max_nodes: 16
    }
);
value_channel!(
    /// Requests to the operator display (`russ display --snapshot`).
    DisplayRequests,
    "russ/display-request",
    DisplayRequest,
    Capacity {
        history: 0,
        subscriber_buffer: 4,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 4,
        max_subscribers: 2,
        max_nodes: 16
    }
);
value_channel!(
    /// The display's answers to requests.
    DisplayReplies,
    "russ/display-reply",
    DisplayReply,
    Capacity {
        history: 0,
        subscriber_buffer: 4,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 1,
        max_subscribers: 4,
        max_nodes: 16
    }
);
value_channel!(
    /// Heartbeats of every service to the supervisor.
    Heartbeats,
    "russ/heartbeat",
    Heartbeat,
    Capacity {
        history: 0,
        subscriber_buffer: 64,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 16,
        max_subscribers: 4,
        max_nodes: 24
    }
);
value_channel!(
    /// Latency tables of every service; a new reader gets each publisher's last one.
    Latency,
    "russ/latency",
    LatencySnapshot,
    Capacity {
        history: 1,
        subscriber_buffer: 32,
        subscriber_borrowed: 2,
        publisher_loans: 2,
        max_publishers: 16,
        max_subscribers: 8,
        max_nodes: 24
    }
);
