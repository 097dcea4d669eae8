//! The recorder: every channel of a running system into one MCAP file, with Foxglove's
//! well-known schemas (protobuf) where they fit and the project's own records for the rest:
//! JSON with a JSON Schema derived from the record type, which Foxglove shows as it shows any
//! message and `russ report` reads back with the same types (`docs/ARCHITECTURE.md`,
//! recording). The file's `russ.config` metadata holds the system config it ran with.
//!
//! | topic | schema | from |
//! |---|---|---|
//! | `/frame` | `foxglove.RawImage` (mono8) | `russ/frame` |
//! | `/probe` | `foxglove.FrameTransform` (`base` -> `probe`) | the frame's probe pose |
//! | `/frame/info` | [`FrameRecord`] | the frame's header: sequence, capture, stage stamps |
//! | `/gaze/heatmap` | `foxglove.RawImage` (32FC1) | `russ/gaze-heatmap` |
//! | `/gaze/sample` | [`GazeSampleRecord`] | `russ/gaze-sample` |
//! | `/attention` | `foxglove.RawImage` (32FC1) | `russ/attention` |
//! | `/mask` | `foxglove.RawImage` (mono8, vessel 255) | `russ/mask` |
//! | `/mask/result` | [`MaskRecord`] | the mask's header: target, confidence, gaze, stamps |
//! | `/vessel-map` | `foxglove.RawImage` (mono8, vessel 255) | `russ/vessel-map`: every vessel of each `models.vessel_map_every_frames`-th frame |
//! | `/robot/state` | [`RobotStateRecord`] | `russ/robot-state` (every one, 1 kHz) |
//! | `/link/health` | [`LinkHealthRecord`] | `russ/link-health` |
//! | `/latency` | [`LatencyRecord`] (one per row) | `russ/latency` |
//! | `/events` | `foxglove.Log` | session changes, service starts and restarts, gaps |
//! | `/sim/truth` | [`SimTruthRecord`] | `russ/sim-truth`: the simulator's vessels per frame |
//! | `/sim/operator` | [`OperatorRecord`] | the simulated operator's intention per frame |
//!
//! Log times are wall-clock (CLOCK_REALTIME) nanoseconds, which Foxglove shows as dates: a
//! monotonic time moved by the offset between the two clocks taken when the recorder started.
//! Topics with one producer in order are logged at the sample's own time (a frame's capture, a
//! robot state's cycle, a gaze sample's); those with several producers (link health, latency,
//! events) at the time the recorder received them, so that every topic's log times increase;
//! every record keeps its producer's monotonic time too.
//!
//! The recorder subscribes like any consumer: a publisher never waits for it (iceoryx2
//! overwrites the oldest sample of a full buffer). Frames and raw gaze heatmaps come one per
//! frame sequence number, so a gap in their sequence is a sample the recorder lost: `lost` in
//! the counters line (with what the writer's queue refused; the goal is 0). The other topics'
//! producers skip by design (a segmenter behind takes the newest frame, a controller answers
//! the newest monitoring message), so their gaps (`gaps_*`) are counted but say nothing of the
//! recorder; for them a drain that found the channel's buffer full (`full_*`) is the sign that
//! one may have been overwritten.

pub mod playback;

use crossbeam_channel::{Receiver, Sender};
use foxglove::messages::{FrameTransform, Log, Quaternion, RawImage, Timestamp, Vector3};
use foxglove::{Channel, Context, McapWriterHandle};
use russ_core::Stage;
use russ_core::clock::Trace;
use russ_core::latency::name_str;
use russ_core::messages::{LINK_CONDITION_SLOTS, RobotState};
use russ_ipc::{
    ChannelOpenError, Ipc, Shape, SliceChannel, SliceSubscriber, ValueChannel, ValueSubscriber,
    channels,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why the recorder could not start or write.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error("cannot serve the recording live on {addr} (recorder.live): {source}")]
    Live {
        addr: SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error("cannot create the recording {path}: {source}")]
    Create {
        path: PathBuf,
        source: foxglove::FoxgloveError,
    },
    #[error("recorder writer thread: {0}")]
    Thread(String),
    #[error("cannot finish the recording {path}: {source}")]
    Close {
        path: PathBuf,
        source: foxglove::FoxgloveError,
    },
}

/// The stage stamps of a trace, `[received, done]` per stage in `Stage` order, monotonic ns.
fn stamps(trace: &Trace) -> [u64; 2 * Stage::COUNT] {
    std::array::from_fn(|i| {
        let s = trace.stamps[i / 2];
        if i % 2 == 0 { s.received_ns } else { s.done_ns }
    })
}

/// `/frame/info`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameRecord {
    pub seq: u64,
    pub capture_ns: u64,
    /// `[received, done]` per stage (grabber, gaze, history, estimator, segmenter, controller, display).
    pub stamps_ns: [u64; 2 * Stage::COUNT],
    pub width: u32,
    pub height: u32,
    pub pixel_spacing_mm: [f32; 2],
    pub probe_position_m: [f64; 3],
    pub probe_orientation_xyzw: [f64; 4],
    pub pose_valid: bool,
    pub source: u8,
}

/// `/gaze/sample`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GazeSampleRecord {
    pub t_ns: u64,
    pub x_px: f32,
    pub y_px: f32,
    pub valid: bool,
}

/// `/mask/result`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MaskRecord {
    pub seq: u64,
    pub capture_ns: u64,
    pub stamps_ns: [u64; 2 * Stage::COUNT],
    pub target_found: bool,
    pub target_area_mm2: f32,
    pub target_centroid_px: [f32; 2],
    /// `[lateral from the image centre, depth]`.
    pub target_centroid_mm: [f32; 2],
    pub confidence_x_c_px: f32,
    pub confidence_d_c_mm: f32,
    pub confidence_theta_c_rad: f32,
    pub confidence_mean: f32,
    pub stale_attention: bool,
    pub gaze_silent: bool,
    pub gaze_silent_for_ns: u64,
}

/// `/robot/state`: the controller's view at one FRI cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RobotStateRecord {
    pub t_ns: u64,
    pub fri_sequence: u32,
    pub session_state: u8,
    pub quality: u8,
    pub safety_state: u8,
    pub scan_state: u8,
    pub measured_q_rad: [f64; 7],
    pub commanded_q_rad: [f64; 7],
    pub external_torque_nm: [f64; 7],
    pub probe_position_m: [f64; 3],
    pub probe_orientation_xyzw: [f64; 4],
    pub force_z_n: f64,
    pub force_setpoint_n: f64,
    pub scanned_m: f64,
    pub vision_age_ns: u64,
    pub gaze_silent: bool,
    pub gaze_silent_for_ns: u64,
    pub lost_packets: u64,
    pub guard_interventions: u64,
}

/// `/link/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LinkHealthRecord {
    pub t_ns: u64,
    pub pid: u32,
    /// 1: the controller, 2: robot-sim.
    pub side: u8,
    /// Counts by link condition (`docs/ARCHITECTURE.md`, link conditions).
    pub counts: [u64; LINK_CONDITION_SLOTS],
    pub replies_on_time: u64,
    pub replies_late: u64,
    pub replies_missing: u64,
    pub schedule_overruns: u64,
    pub session_drops: u64,
}

/// `/latency`: one row of a service's latency table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LatencyRecord {
    pub t_ns: u64,
    pub process: String,
    pub pid: u32,
    pub row: String,
    pub count: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    pub misses: u64,
    pub budget_ns: u64,
}

/// One vessel of [`SimTruthRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VesselRecord {
    pub id: u8,
    pub area_px: u32,
    pub centroid_px: [f32; 2],
    /// `[lateral from the image centre, depth]`.
    pub centroid_mm: [f32; 2],
}

/// `/sim/truth`: the vessels the simulator rendered into frame `seq`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SimTruthRecord {
    pub seq: u64,
    pub capture_ns: u64,
    pub vessels: Vec<VesselRecord>,
}

/// `/sim/operator`: what the simulated operator meant while frame `seq` was shown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct OperatorRecord {
    pub seq: u64,
    pub capture_ns: u64,
    pub intended_vessel: u8,
    pub glancing: bool,
}

/// The metadata record holding the config a recording ran with (key `toml`).
pub const CONFIG_METADATA: &str = "russ.config";

/// Samples written, sequence gaps and full buffers of one topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicCount {
    pub written: u64,
    /// Sequence numbers skipped.
    pub gaps: u64,
    /// Drains that found the channel's buffer full (samples may have been overwritten).
    pub full: u64,
    newest: Option<u64>,
    drains: u64,
}

impl TopicCount {
    /// Counts a sample with sequence `seq`: a jump forward by more than one is a gap; a
    /// sequence that starts again lower (a restarted producer) is a new run, not a gap.
    fn take(&mut self, seq: u64) -> u64 {
        let gap = match self.newest {
            Some(newest) if seq > newest + 1 => seq - newest - 1,
            _ => 0,
        };
        self.newest = Some(seq);
        self.written += 1;
        self.gaps += gap;
        gap
    }

    fn take_unsequenced(&mut self) {
        self.written += 1;
    }

    /// Ends a drain that received `n` samples from a buffer of `capacity`. The first drain
    /// that received any does not count: it also holds what the channel keeps for a subscriber that joins late.
    fn drained(&mut self, n: usize, capacity: usize) {
        if n >= capacity && self.drains > 0 {
            self.full += 1;
        }
        if n > 0 {
            self.drains += 1;
        }
    }
}

/// What was written and lost, per topic.
#[derive(Debug, Clone, Default)]
pub struct RecorderCounts {
    pub frames: TopicCount,
    pub heatmaps: TopicCount,
    pub attention: TopicCount,
    pub masks: TopicCount,
    pub vessel_maps: TopicCount,
    pub robot_states: TopicCount,
    pub gaze_samples: TopicCount,
    pub link_health: TopicCount,
    pub latency_rows: TopicCount,
    pub events: TopicCount,
    pub sim_truth: TopicCount,
    pub operator: TopicCount,
    /// Heartbeats are not recorded; their drains count full buffers (a restart may have gone
    /// unnoticed).
    pub heartbeats: TopicCount,
    /// Samples dropped because the writer thread was [`QUEUE_ENTRIES`] behind.
    pub queue_full: u64,
    /// Samples that could not be received from a channel.
    pub receive_errors: u64,
}

impl RecorderCounts {
    /// Samples the recorder lost for certain: frames, heatmaps and simulator truths missing
    /// from their sequence, and entries the writer's queue refused.
    pub fn lost(&self) -> u64 {
        self.frames.gaps + self.heatmaps.gaps + self.sim_truth.gaps + self.queue_full
    }
}

impl std::fmt::Display for RecorderCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "recorder counters: frames={} heatmaps={} attention={} masks={} vessel_maps={} robot_states={} \
             gaze_samples={} link_health={} latency_rows={} events={} sim_truth={} operator={} \
             gaps_frames={} gaps_heatmaps={} gaps_sim_truth={} gaps_attention={} gaps_masks={} gaps_vessel_maps={} gaps_robot_states={} \
             full_frames={} full_heatmaps={} full_attention={} full_masks={} full_vessel_maps={} \
             full_robot_states={} full_gaze_samples={} full_heartbeats={} queue_full={} \
             receive_errors={} lost={}",
            self.frames.written,
            self.heatmaps.written,
            self.attention.written,
            self.masks.written,
            self.vessel_maps.written,
            self.robot_states.written,
            self.gaze_samples.written,
            self.link_health.written,
            self.latency_rows.written,
            self.events.written,
            self.sim_truth.written,
            self.operator.written,
            self.frames.gaps,
            self.heatmaps.gaps,
            self.sim_truth.gaps,
            self.attention.gaps,
            self.masks.gaps,
            self.vessel_maps.gaps,
            self.robot_states.gaps,
            self.frames.full,
            self.heatmaps.full,
            self.attention.full,
            self.masks.full,
            self.vessel_maps.full,
            self.robot_states.full,
            self.gaze_samples.full,
            self.heartbeats.full,
            self.queue_full,
            self.receive_errors,
            self.lost()
        )
    }
}

/// The sizes of the recorded channels, from `[sizes]`.
#[derive(Debug, Clone, Copy)]
pub struct RecordedSizes {
    pub frame: Shape,
    pub heatmap: Shape,
    pub mask: Shape,
}

struct Topics {
    frame: Channel<RawImage>,
    probe: Channel<FrameTransform>,
    frame_info: Channel<FrameRecord>,
    heatmap: Channel<RawImage>,
    gaze_sample: Channel<GazeSampleRecord>,
    attention: Channel<RawImage>,
    mask: Channel<RawImage>,
    mask_result: Channel<MaskRecord>,
    vessel_map: Channel<RawImage>,
    robot_state: Channel<RobotStateRecord>,
    link_health: Channel<LinkHealthRecord>,
    latency: Channel<LatencyRecord>,
    events: Channel<Log>,
    sim_truth: Channel<SimTruthRecord>,
    operator: Channel<OperatorRecord>,
}

/// One sample on its way to the writer thread, with its log time (wall-clock ns).
enum Entry {
    Frame(Box<RawImage>, u64),
    Probe(Box<FrameTransform>, u64),
    FrameInfo(Box<FrameRecord>, u64),
    Heatmap(Box<RawImage>, u64),
    GazeSample(Box<GazeSampleRecord>, u64),
    Attention(Box<RawImage>, u64),
    Mask(Box<RawImage>, u64),
    MaskResult(Box<MaskRecord>, u64),
    VesselMap(Box<RawImage>, u64),
    RobotState(Box<RobotStateRecord>, u64),
    LinkHealth(Box<LinkHealthRecord>, u64),
    Latency(Box<LatencyRecord>, u64),
    Event(Box<Log>, u64),
    SimTruth(Box<SimTruthRecord>, u64),
    Operator(Box<OperatorRecord>, u64),
}

/// The writer thread's nice value: encoding and compressing yield to every other service, while
/// the receiving thread, which only copies, runs at the process's own priority so that no
/// channel buffer overflows while the host is busy.
const WRITER_NICE: i32 = 10;

/// Entries the receiving side may be ahead of the writer: at 1 kHz of robot states and 30 Hz
/// of everything else, about 3 s.
const QUEUE_ENTRIES: usize = 4096;

impl Topics {
    /// Logs every entry until the receiving side closes the queue.
    fn write(self, queue: Receiver<Entry>) {
        // SAFETY: setpriority on the calling thread (who = 0 is the caller's thread id on
        // Linux); no pointers involved.
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, WRITER_NICE) } != 0 {
            tracing::warn!(
                "writer thread keeps the process's priority: setpriority: {}",
                std::io::Error::last_os_error()
            );
        }
        for entry in queue {
            match entry {
                Entry::Frame(m, t) => self.frame.log_with_time(&m, t),
                Entry::Probe(m, t) => self.probe.log_with_time(&m, t),
                Entry::FrameInfo(m, t) => self.frame_info.log_with_time(&m, t),
                Entry::Heatmap(m, t) => self.heatmap.log_with_time(&m, t),
                Entry::GazeSample(m, t) => self.gaze_sample.log_with_time(&m, t),
                Entry::Attention(m, t) => self.attention.log_with_time(&m, t),
                Entry::Mask(m, t) => self.mask.log_with_time(&m, t),
                Entry::MaskResult(m, t) => self.mask_result.log_with_time(&m, t),
                Entry::VesselMap(m, t) => self.vessel_map.log_with_time(&m, t),
                Entry::RobotState(m, t) => self.robot_state.log_with_time(&m, t),
                Entry::LinkHealth(m, t) => self.link_health.log_with_time(&m, t),
                Entry::Latency(m, t) => self.latency.log_with_time(&m, t),
                Entry::Event(m, t) => self.events.log_with_time(&m, t),
                Entry::SimTruth(m, t) => self.sim_truth.log_with_time(&m, t),
                Entry::Operator(m, t) => self.operator.log_with_time(&m, t),
            }
        }
    }
}

struct Inputs {
    frames: SliceSubscriber<channels::Frames>,
    heatmaps: SliceSubscriber<channels::GazeHeatmaps>,
    attention: SliceSubscriber<channels::Attention>,
    masks: SliceSubscriber<channels::Masks>,
    vessel_maps: SliceSubscriber<channels::VesselMaps>,
    gaze_samples: ValueSubscriber<channels::GazeSamples>,
    robot_states: ValueSubscriber<channels::RobotStates>,
    link_health: ValueSubscriber<channels::LinkHealths>,
    latency: ValueSubscriber<channels::Latency>,
    heartbeats: ValueSubscriber<channels::Heartbeats>,
    sim_truth: SliceSubscriber<channels::SimTruth>,
}

/// An open recording: this side receives and copies, a writer thread encodes, compresses and
/// writes, so that neither a slow disk nor a chunk's compression keeps the channels waiting.
pub struct Recorder {
    path: PathBuf,
    /// Kept for the channels' lifetime: they log into this context's sinks.
    _context: Arc<Context>,
    /// The live server, while the recorder runs (dropping the handle would not stop it).
    _live: Option<foxglove::WebSocketServerHandle>,
    writer: McapWriterHandle<BufWriter<File>>,
    queue: Sender<Entry>,
    writer_thread: std::thread::JoinHandle<()>,
    inputs: Inputs,
    /// CLOCK_REALTIME minus CLOCK_MONOTONIC at the start, ns.
    offset_ns: i128,
    counts: RecorderCounts,
    /// The session state of the newest robot state, for the session events.
    session_state: Option<u8>,
    /// Each service's pid, for the start and restart events.
    pids: BTreeMap<String, u32>,
}

fn realtime_ns() -> i128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128)
}

impl Recorder {
    /// Creates the MCAP file at `path`, with `config_toml` (the system config the recorded
    /// services run with) as its [`CONFIG_METADATA`], and subscribes to every channel on `ipc`;
    /// with `live`, also serves every topic on that address over the Foxglove WebSocket
    /// protocol.
    pub fn open(
        ipc: &Ipc,
        sizes: RecordedSizes,
        config_toml: &str,
        path: &Path,
        live: Option<SocketAddr>,
    ) -> Result<Self, RecorderError> {
        let inputs = Inputs {
            frames: ipc.subscriber::<channels::Frames>(sizes.frame)?,
            heatmaps: ipc.subscriber::<channels::GazeHeatmaps>(sizes.heatmap)?,
            attention: ipc.subscriber::<channels::Attention>(sizes.mask)?,
            masks: ipc.subscriber::<channels::Masks>(sizes.mask)?,
            vessel_maps: ipc.subscriber::<channels::VesselMaps>(sizes.mask)?,
            gaze_samples: ipc.value_subscriber::<channels::GazeSamples>()?,
            robot_states: ipc.value_subscriber::<channels::RobotStates>()?,
            link_health: ipc.value_subscriber::<channels::LinkHealths>()?,
            latency: ipc.value_subscriber::<channels::Latency>()?,
            heartbeats: ipc.value_subscriber::<channels::Heartbeats>()?,
            sim_truth: ipc.subscriber::<channels::SimTruth>(sizes.frame)?,
        };
        let context = Context::new();
        let options = foxglove::McapWriteOptions::default()
            .compression(Some(foxglove::McapCompression::Lz4))
            .chunk_size(Some(4 << 20));
        let writer = context
            .mcap_writer_with_options(options)
            .create_new_buffered_file(path)
            .map_err(|source| RecorderError::Create {
                path: path.to_path_buf(),
                source,
            })?;
        writer
            .write_metadata(
                CONFIG_METADATA,
                BTreeMap::from([("toml".to_string(), config_toml.to_string())]),
            )
            .map_err(|source| RecorderError::Create {
                path: path.to_path_buf(),
                source,
            })?;
        // Before the channels, so that a client that connects sees every one advertised.
        let live = live
            .map(|addr| {
                let server = foxglove::WebSocketServer::new()
                    .name("gaze-russ")
                    .bind(addr.ip().to_string(), addr.port())
                    .context(&context)
                    .start_blocking()
                    .map_err(|source| RecorderError::Live { addr, source })?;
                tracing::info!(
                    "serving the recorded topics live on ws://{}:{} (Foxglove: open connection)",
                    addr.ip(),
                    server.port()
                );
                Ok::<_, RecorderError>(server)
            })
            .transpose()?;
        let channel = |topic: &str| context.channel_builder(topic);
        let topics = Topics {
            frame: channel("/frame").build(),
            probe: channel("/probe").build(),
            frame_info: channel("/frame/info").build(),
            heatmap: channel("/gaze/heatmap").build(),
            gaze_sample: channel("/gaze/sample").build(),
            attention: channel("/attention").build(),
            mask: channel("/mask").build(),
            mask_result: channel("/mask/result").build(),
            vessel_map: channel("/vessel-map").build(),
            robot_state: channel("/robot/state").build(),
            link_health: channel("/link/health").build(),
            latency: channel("/latency").build(),
            events: channel("/events").build(),
            sim_truth: channel("/sim/truth").build(),
            operator: channel("/sim/operator").build(),
        };
        let (queue, entries) = crossbeam_channel::bounded(QUEUE_ENTRIES);
        let writer_thread = std::thread::Builder::new()
            .name("recorder-writer".into())
            .spawn(move || topics.write(entries))
            .map_err(|e| RecorderError::Thread(e.to_string()))?;
        let mut recorder = Recorder {
            path: path.to_path_buf(),
            _context: context,
            _live: live,
            writer,
            queue,
            writer_thread,
            inputs,
            offset_ns: realtime_ns() - russ_core::monotonic_ns() as i128,
            counts: RecorderCounts::default(),
            session_state: None,
            pids: BTreeMap::new(),
        };
        recorder.event(
            russ_core::monotonic_ns(),
            2,
            &format!("recording started: {}", path.display()),
        );
        Ok(recorder)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn counts(&self) -> &RecorderCounts {
        &self.counts
    }

    /// Wall-clock ns of a monotonic time.
    fn wall_ns(&self, monotonic_ns: u64) -> u64 {
        (monotonic_ns as i128 + self.offset_ns).max(0) as u64
    }

    fn stamp(&self, monotonic_ns: u64) -> Timestamp {
        let ns = self.wall_ns(monotonic_ns);
        Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
    }

    /// Hands `entry` to the writer thread; a full queue (the writer far behind) drops it and
    /// counts it.
    fn send(&mut self, entry: Entry) {
        if self.queue.try_send(entry).is_err() {
            self.counts.queue_full += 1;
        }
    }

    /// `level`: foxglove's Log levels (2 info, 3 warning).
    fn event(&mut self, t_ns: u64, level: i32, message: &str) {
        let log = Log {
            timestamp: Some(self.stamp(t_ns)),
            level,
            message: message.to_string(),
            name: "russ-recorder".into(),
            ..Log::default()
        };
        let wall = self.wall_ns(russ_core::monotonic_ns());
        self.send(Entry::Event(Box::new(log), wall));
        self.counts.events.take_unsequenced();
    }

    fn image(&self, t_ns: u64, width: u32, height: u32, encoding: &str, data: Vec<u8>) -> RawImage {
        let bytes_per_px = if encoding == "32FC1" { 4 } else { 1 };
        RawImage {
            timestamp: Some(self.stamp(t_ns)),
            frame_id: "probe".into(),
            width,
            height,
            encoding: encoding.into(),
            step: width * bytes_per_px,
            data: data.into(),
        }
    }

    /// Writes everything queued on every channel; returns how many samples that was.
    pub fn step(&mut self) -> u64 {
        let before = self.written();
        self.take_frames();
        self.take_heatmaps();
        self.take_attention();
        self.take_masks();
        self.take_vessel_maps();
        self.take_sim_truth();
        self.take_values();
        self.written() - before
    }

    fn written(&self) -> u64 {
        let c = &self.counts;
        c.frames.written
            + c.heatmaps.written
            + c.attention.written
            + c.masks.written
            + c.vessel_maps.written
            + c.robot_states.written
            + c.gaze_samples.written
            + c.link_health.written
            + c.latency_rows.written
            + c.events.written
            + c.sim_truth.written
            + c.operator.written
    }

    fn receive_error(&mut self, what: &str, e: impl std::fmt::Display) {
        self.counts.receive_errors += 1;
        if self.counts.receive_errors == 1 {
            tracing::warn!("cannot receive {what}: {e} (counted from now on)");
        }
    }

    fn take_frames(&mut self) {
        let mut n = 0;
        loop {
            let frame = match self.inputs.frames.receive() {
                Ok(Some(frame)) => frame,
                Ok(None) => break,
                Err(e) => return self.receive_error("a frame", e),
            };
            n += 1;
            let h = *frame.header();
            let t = h.trace.capture_ns;
            let gap = self.counts.frames.take(h.trace.seq);
            let image = self.image(t, h.width, h.height, "mono8", frame.payload().to_vec());
            drop(frame);
            let wall = self.wall_ns(t);
            self.send(Entry::Frame(Box::new(image), wall));
            let [px, py, pz] = h.probe_pose.position_m;
            let [qx, qy, qz, qw] = h.probe_pose.orientation_xyzw;
            if h.pose_valid != 0 {
                let transform = FrameTransform {
                    timestamp: Some(self.stamp(t)),
                    parent_frame_id: "base".into(),
                    child_frame_id: "probe".into(),
                    translation: Some(Vector3 {
                        x: px,
                        y: py,
                        z: pz,
                    }),
                    rotation: Some(Quaternion {
                        x: qx,
                        y: qy,
                        z: qz,
                        w: qw,
                    }),
                };
                self.send(Entry::Probe(Box::new(transform), wall));
            }
            let info = FrameRecord {
                seq: h.trace.seq,
                capture_ns: t,
                stamps_ns: stamps(&h.trace),
                width: h.width,
                height: h.height,
                pixel_spacing_mm: h.pixel_spacing_mm,
                probe_position_m: h.probe_pose.position_m,
                probe_orientation_xyzw: h.probe_pose.orientation_xyzw,
                pose_valid: h.pose_valid != 0,
                source: h.source,
            };
            self.send(Entry::FrameInfo(Box::new(info), wall));
            if gap > 0 {
                self.event(
                    t,
                    3,
                    &format!("{gap} frame(s) before {} not recorded", h.trace.seq),
                );
            }
        }
        self.counts
            .frames
            .drained(n, channels::Frames::CAPACITY.subscriber_buffer);
    }

    fn take_heatmaps(&mut self) {
        let mut n = 0;
        loop {
            let heatmap = match self.inputs.heatmaps.receive() {
                Ok(Some(heatmap)) => heatmap,
                Ok(None) => break,
                Err(e) => return self.receive_error("a gaze heatmap", e),
            };
            n += 1;
            let h = *heatmap.header();
            self.counts.heatmaps.take(h.trace.seq);
            let data = f32_bytes(heatmap.payload());
            drop(heatmap);
            let image = self.image(h.trace.capture_ns, h.width, h.height, "32FC1", data);
            let wall = self.wall_ns(h.trace.capture_ns);
            self.send(Entry::Heatmap(Box::new(image), wall));
            if h.operator.intended_vessel != 0 {
                self.counts.operator.take(h.trace.seq);
                let record = OperatorRecord {
                    seq: h.trace.seq,
                    capture_ns: h.trace.capture_ns,
                    intended_vessel: h.operator.intended_vessel,
                    glancing: h.operator.glancing != 0,
                };
                self.send(Entry::Operator(Box::new(record), wall));
            }
        }
        self.counts
            .heatmaps
            .drained(n, channels::GazeHeatmaps::CAPACITY.subscriber_buffer);
    }

    fn take_attention(&mut self) {
        let mut n = 0;
        loop {
            let map = match self.inputs.attention.receive() {
                Ok(Some(map)) => map,
                Ok(None) => break,
                Err(e) => return self.receive_error("an attention map", e),
            };
            n += 1;
            let h = *map.header();
            self.counts.attention.take(h.trace.seq);
            let data = f32_bytes(map.payload());
            drop(map);
            let image = self.image(h.trace.capture_ns, h.width, h.height, "32FC1", data);
            let wall = self.wall_ns(h.trace.capture_ns);
            self.send(Entry::Attention(Box::new(image), wall));
        }
        self.counts
            .attention
            .drained(n, channels::Attention::CAPACITY.subscriber_buffer);
    }

    fn take_masks(&mut self) {
        let mut n = 0;
        loop {
            let mask = match self.inputs.masks.receive() {
                Ok(Some(mask)) => mask,
                Ok(None) => break,
                Err(e) => return self.receive_error("a mask", e),
            };
            n += 1;
            let h = *mask.header();
            self.counts.masks.take(h.trace.seq);
            let data = vessels_mono8(mask.payload());
            drop(mask);
            let t = h.trace.capture_ns;
            let image = self.image(t, h.width, h.height, "mono8", data);
            let wall = self.wall_ns(t);
            self.send(Entry::Mask(Box::new(image), wall));
            let result = MaskRecord {
                seq: h.trace.seq,
                capture_ns: t,
                stamps_ns: stamps(&h.trace),
                target_found: h.target.found != 0,
                target_area_mm2: h.target.area_mm2,
                target_centroid_px: h.target.centroid_px,
                target_centroid_mm: h.target.centroid_mm,
                confidence_x_c_px: h.confidence.x_c_px,
                confidence_d_c_mm: h.confidence.d_c_mm,
                confidence_theta_c_rad: h.confidence.theta_c_rad,
                confidence_mean: h.confidence.mean_confidence,
                stale_attention: h.stale_attention != 0,
                gaze_silent: h.gaze.silent != 0,
                gaze_silent_for_ns: h.gaze.silent_for_ns,
            };
            self.send(Entry::MaskResult(Box::new(result), wall));
        }
        self.counts
            .masks
            .drained(n, channels::Masks::CAPACITY.subscriber_buffer);
    }

    fn take_vessel_maps(&mut self) {
        let mut n = 0;
        loop {
            let map = match self.inputs.vessel_maps.receive() {
                Ok(Some(map)) => map,
                Ok(None) => break,
                Err(e) => return self.receive_error("a vessel map", e),
            };
            n += 1;
            let h = *map.header();
            // Maps come for every `every_frames`-th frame only: gaps of the schedule are none.
            self.counts
                .vessel_maps
                .take(h.trace.seq / u64::from(h.every_frames.max(1)));
            let data = vessels_mono8(map.payload());
            drop(map);
            let t = h.trace.capture_ns;
            let image = self.image(t, h.width, h.height, "mono8", data);
            let wall = self.wall_ns(t);
            self.send(Entry::VesselMap(Box::new(image), wall));
        }
        self.counts
            .vessel_maps
            .drained(n, channels::VesselMaps::CAPACITY.subscriber_buffer);
    }

    fn take_sim_truth(&mut self) {
        let mut n = 0;
        loop {
            let truth = match self.inputs.sim_truth.receive() {
                Ok(Some(truth)) => truth,
                Ok(None) => break,
                Err(e) => return self.receive_error("a simulator truth", e),
            };
            n += 1;
            let h = *truth.header();
            drop(truth);
            self.counts.sim_truth.take(h.trace.seq);
            let count = (h.n_vessels as usize).min(h.vessels.len());
            let record = SimTruthRecord {
                seq: h.trace.seq,
                capture_ns: h.trace.capture_ns,
                vessels: h.vessels[..count]
                    .iter()
                    .map(|v| VesselRecord {
                        id: v.id,
                        area_px: v.area_px,
                        centroid_px: v.centroid_px,
                        centroid_mm: v.centroid_mm,
                    })
                    .collect(),
            };
            let wall = self.wall_ns(h.trace.capture_ns);
            self.send(Entry::SimTruth(Box::new(record), wall));
        }
        self.counts
            .sim_truth
            .drained(n, channels::SimTruth::CAPACITY.subscriber_buffer);
    }

    /// Everything queued on the value channel `input` picks, the drain counted on `topic`.
    fn drain<C: ValueChannel>(
        &mut self,
        input: fn(&Inputs) -> &ValueSubscriber<C>,
        topic: fn(&mut RecorderCounts) -> &mut TopicCount,
        what: &str,
    ) -> Vec<C::Msg> {
        let mut got = Vec::new();
        loop {
            match input(&self.inputs).receive() {
                Ok(Some(message)) => got.push(message),
                Ok(None) => break,
                Err(e) => {
                    self.receive_error(what, e);
                    break;
                }
            }
        }
        topic(&mut self.counts).drained(got.len(), C::CAPACITY.subscriber_buffer);
        got
    }

    fn take_values(&mut self) {
        for state in self.drain(
            |i| &i.robot_states,
            |c| &mut c.robot_states,
            "a robot state",
        ) {
            self.robot_state(&state);
        }
        for s in self.drain(
            |i| &i.gaze_samples,
            |c| &mut c.gaze_samples,
            "a gaze sample",
        ) {
            self.counts.gaze_samples.take_unsequenced();
            let record = GazeSampleRecord {
                t_ns: s.t_ns,
                x_px: s.x_px,
                y_px: s.y_px,
                valid: s.valid != 0,
            };
            let wall = self.wall_ns(s.t_ns);
            self.send(Entry::GazeSample(Box::new(record), wall));
        }
        let received = self.wall_ns(russ_core::monotonic_ns());
        for h in self.drain(
            |i| &i.link_health,
            |c| &mut c.link_health,
            "a link health report",
        ) {
            self.counts.link_health.take_unsequenced();
            let record = LinkHealthRecord {
                t_ns: h.t_ns,
                pid: h.pid,
                side: h.side,
                counts: h.counts,
                replies_on_time: h.replies_on_time,
                replies_late: h.replies_late,
                replies_missing: h.replies_missing,
                schedule_overruns: h.schedule_overruns,
                session_drops: h.session_drops,
            };
            self.send(Entry::LinkHealth(Box::new(record), received));
        }
        for snapshot in self.drain(|i| &i.latency, |c| &mut c.latency_rows, "a latency table") {
            for row in snapshot.rows() {
                self.counts.latency_rows.take_unsequenced();
                let record = LatencyRecord {
                    t_ns: snapshot.t_ns,
                    process: name_str(&snapshot.process).to_string(),
                    pid: snapshot.pid,
                    row: name_str(&row.name).to_string(),
                    count: row.count,
                    p50_ns: row.p50_ns,
                    p90_ns: row.p90_ns,
                    p99_ns: row.p99_ns,
                    p999_ns: row.p999_ns,
                    max_ns: row.max_ns,
                    misses: row.misses,
                    budget_ns: snapshot.budget_ns,
                };
                self.send(Entry::Latency(Box::new(record), received));
            }
        }
        for beat in self.drain(|i| &i.heartbeats, |c| &mut c.heartbeats, "a heartbeat") {
            let name = name_str(&beat.service).to_string();
            match self.pids.insert(name.clone(), beat.pid) {
                None => self.event(beat.t_ns, 2, &format!("{name} running (pid {})", beat.pid)),
                Some(old) if old != beat.pid => self.event(
                    beat.t_ns,
                    3,
                    &format!("{name} restarted (pid {old} -> {})", beat.pid),
                ),
                Some(_) => {}
            }
        }
    }

    fn robot_state(&mut self, s: &RobotState) {
        let gap = self.counts.robot_states.take(u64::from(s.fri_sequence));
        let record = RobotStateRecord {
            t_ns: s.t_ns,
            fri_sequence: s.fri_sequence,
            session_state: s.session_state,
            quality: s.quality,
            safety_state: s.safety_state,
            scan_state: s.scan_state,
            measured_q_rad: s.measured_q_rad,
            commanded_q_rad: s.commanded_q_rad,
            external_torque_nm: s.external_torque_nm,
            probe_position_m: s.probe_pose.position_m,
            probe_orientation_xyzw: s.probe_pose.orientation_xyzw,
            force_z_n: s.force_z_n,
            force_setpoint_n: s.force_setpoint_n,
            scanned_m: s.scanned_m,
            vision_age_ns: s.vision_age_ns,
            gaze_silent: s.gaze_silent != 0,
            gaze_silent_for_ns: s.gaze_silent_for_ns,
            lost_packets: s.lost_packets,
            guard_interventions: s.guard_interventions,
        };
        let wall = self.wall_ns(s.t_ns);
        self.send(Entry::RobotState(Box::new(record), wall));
        if gap > 0 && gap < 1_000_000 {
            self.event(s.t_ns, 3, &format!("{gap} robot state(s) not recorded"));
        }
        if self.session_state != Some(s.session_state) {
            if let Some(from) = self.session_state {
                self.event(
                    s.t_ns,
                    2,
                    &format!("FRI session state {from} -> {}", s.session_state),
                );
            }
            self.session_state = Some(s.session_state);
        }
    }

    /// Writes what is still queued and finishes the file (its index and footer).
    pub fn close(mut self) -> Result<RecorderCounts, RecorderError> {
        self.step();
        let Recorder {
            path,
            writer,
            counts,
            queue,
            writer_thread,
            ..
        } = self;
        drop(queue);
        writer_thread
            .join()
            .map_err(|_| RecorderError::Thread("the writer thread panicked".into()))?;
        writer
            .close()
            .map_err(|source| RecorderError::Close { path, source })?;
        Ok(counts)
    }
}

/// A 0/1 vessel mask as 0/255 mono8, so that the image panel shows the vessels.
fn vessels_mono8(mask: &[u8]) -> Vec<u8> {
    mask.iter().map(|&v| v.saturating_mul(255)).collect()
}

fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The file name of a recording started now: `recording-<unix seconds>.mcap`.
pub fn recording_file_name() -> String {
    format!("recording-{}.mcap", realtime_ns() / 1_000_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recorder's topics with Foxglove's image schema, and the fields of those with the
    /// project's records.
    fn recorded(topic: &str) -> Option<Vec<String>> {
        let fields = |schema: schemars::Schema| {
            schema.as_value()["properties"]
                .as_object()
                .map(|p| p.keys().cloned().collect::<Vec<_>>())
                .unwrap_or_default()
        };
        match topic {
            "/frame" | "/gaze/heatmap" | "/attention" | "/mask" | "/vessel-map" => Some(Vec::new()),
            "/frame/info" => Some(fields(schemars::schema_for!(FrameRecord))),
            "/mask/result" => Some(fields(schemars::schema_for!(MaskRecord))),
            "/robot/state" => Some(fields(schemars::schema_for!(RobotStateRecord))),
            "/link/health" => Some(fields(schemars::schema_for!(LinkHealthRecord))),
            "/events" => Some(Vec::new()),
            _ => None,
        }
    }

    #[test]
    fn the_shipped_foxglove_layout_shows_only_recorded_topics_and_fields() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../../../config/foxglove-layout.json")).unwrap();
        let panels = layout["configById"].as_object().unwrap();
        let mut checked = 0;
        for (id, config) in panels {
            let image = config["imageMode"]["imageTopic"].as_str();
            let log = config["topicToRender"].as_str();
            for topic in image.into_iter().chain(log) {
                assert!(recorded(topic).is_some(), "{id}: {topic} is not recorded");
                checked += 1;
            }
            for path in config["paths"].as_array().into_iter().flatten() {
                let value = path["value"].as_str().unwrap();
                let (topic, field) = value.split_once('.').unwrap();
                let field = field.split('[').next().unwrap();
                let fields =
                    recorded(topic).unwrap_or_else(|| panic!("{id}: {topic} is not recorded"));
                assert!(
                    fields.iter().any(|f| f == field),
                    "{id}: {topic} has no {field}: {fields:?}"
                );
                checked += 1;
            }
        }
        assert!(checked >= 8, "{checked} topics and paths in the layout");
    }

    #[test]
    fn gaps_in_a_sequence_are_counted_and_a_restart_is_none() {
        let mut t = TopicCount::default();
        for seq in [0, 1, 2, 5, 6, 0, 1] {
            t.take(seq);
        }
        assert_eq!((t.written, t.gaps), (7, 2));
    }

    #[test]
    fn a_full_drain_counts_except_the_first_one_that_brought_anything() {
        let mut t = TopicCount::default();
        t.drained(0, 4);
        t.drained(4, 4);
        assert_eq!(t.full, 0, "the first drain holds the channel's history");
        t.drained(3, 4);
        t.drained(4, 4);
        t.drained(5, 4);
        assert_eq!(t.full, 2);
    }
}
