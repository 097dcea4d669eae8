//! The gaze service as a [`Service`]: each frame's gaze samples (simulated, UDP or replayed)
//! go out one by one on `GazeSamples`, and one raw gaze heatmap per frame on `GazeHeatmaps`.
//! Prints a `gaze counters: ...` line every few seconds and when it stops.

use crate::{
    GazeStats, HeatmapBuilder, InputError, RecordingInput, ReplayInput, SimInput, UdpInput,
};
use russ_core::latency::LatencyRecorder;
use russ_core::messages::{DisplayGeometry, GazeSample, OperatorTruthSlot};
use russ_core::{Stage, monotonic_ns};
use russ_gaze::presence::{PresenceChange, PresenceTracker};
use russ_gaze::{
    FrameGeometry, GazeIngest, GazeParamsError, GazePoint, GazeSection, GazeSource, OperatorParams,
    ScreenMapping, TrackerScreenParams,
};
use russ_ipc::{
    ChannelOpenError, Shape, SlicePublisher, SliceSubscriber, ValuePublisher, ValueSubscriber,
    channels,
};
use russ_service::{Context, Reporter, STEP_WAIT, Service, Step};
use std::time::Duration;

/// How long a simulated frame waits for its truth, which the grabber sends right after it.
const TRUTH_WAIT: Duration = Duration::from_millis(10);

russ_service::sections! {
    /// The sections the gaze service reads.
    pub struct GazeConfig {
        gaze: GazeSection,
    }
}

/// Why the gaze service could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Params(#[from] GazeParamsError),
    #[error(transparent)]
    Heatmap(#[from] russ_vision::VisionError),
    #[error("gaze.udp_bind: {0}")]
    UdpBind(std::net::AddrParseError),
    #[error("cannot read the gaze socket's address: {0}")]
    LocalAddress(std::io::Error),
}

/// The configured source with what it needs.
enum Input {
    Sim {
        sim: Box<SimInput>,
        truths: Box<SliceSubscriber<channels::SimTruth>>,
    },
    Udp(Box<UdpInput>),
    Replay(Box<ReplayInput>),
    Recording(Box<RecordingInput>),
}

pub struct GazeService {
    input: Input,
    ingest: GazeIngest,
    builder: HeatmapBuilder,
    frames: SliceSubscriber<channels::Frames>,
    heatmaps: SlicePublisher<channels::GazeHeatmaps>,
    samples: ValuePublisher<channels::GazeSamples>,
    /// The operator display's layouts; the newest usable one maps the tracker's coordinates.
    layouts: ValueSubscriber<channels::DisplayGeometries>,
    layout: Option<DisplayGeometry>,
    tracker: TrackerScreenParams,
    frame_grid: [usize; 2],
    side: u32,
    max_interval_ns: i64,
    latency: LatencyRecorder,
    stats: GazeStats,
    reporter: Reporter,
    points: Vec<GazePoint>,
    intended: Option<u8>,
    /// The simulated operator's truth of the newest frame (zero unless simulated).
    operator: OperatorTruthSlot,
    replay_done_reported: bool,
    seen_at_last_frame: u64,
    presence: PresenceTracker,
    /// Live minus recorded capture time of the frame being served (source `recording`; else 0):
    /// published samples are moved onto the live clock by it.
    recorded_clock_shift_ns: i64,
}

fn now_i64() -> i64 {
    i64::try_from(monotonic_ns()).unwrap_or(i64::MAX)
}

impl Service for GazeService {
    const NAME: &'static str = "gaze";
    type Config = GazeConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: GazeConfig) -> Result<Self, ServiceError> {
        let sizes = ctx.common.sizes.clone();
        let gaze = config.gaze;
        let frame_shape = Shape::image(sizes.frame_width, sizes.frame_height);
        let side = sizes.history_size;
        let max_interval_ns = (gaze.max_interval_ms * 1e6) as i64;
        // Gaze is mapped onto the frame's pixel grid (what `GazeSample` carries) and scaled to
        // the heatmap's when a frame's heatmap is rendered.
        let builder = HeatmapBuilder::new(
            [sizes.frame_width, sizes.frame_height],
            side as usize,
            gaze.reference_kernel_px,
            max_interval_ns,
        )?;
        let ingest = GazeIngest::new(
            &gaze.ingest,
            sizes.frame_width as usize,
            sizes.frame_height as usize,
        )?
        .with_image_margin_px(builder.reach_frame_px());
        let frames = ctx.ipc.subscriber::<channels::Frames>(frame_shape)?;
        let heatmaps = ctx
            .ipc
            .publisher::<channels::GazeHeatmaps>(Shape::image(side, side))?;
        let samples = ctx.ipc.value_publisher::<channels::GazeSamples>()?;
        let layouts = ctx.ipc.value_subscriber::<channels::DisplayGeometries>()?;
        let input = open_input(ctx, &gaze, frame_shape, &gaze.operator)?;
        tracing::info!(
            "source {:?}, frames {}x{}, heatmaps {side}x{side}",
            gaze.source,
            sizes.frame_width,
            sizes.frame_height
        );
        Ok(GazeService {
            input,
            ingest,
            builder,
            frames,
            heatmaps,
            samples,
            layouts,
            layout: None,
            tracker: gaze.ingest.tracker.clone(),
            frame_grid: [sizes.frame_width as usize, sizes.frame_height as usize],
            side,
            max_interval_ns,
            latency: LatencyRecorder::new(ctx.budget_ns()),
            stats: GazeStats::default(),
            reporter: Reporter::default(),
            points: Vec::with_capacity(crate::heatmap::PENDING_POINTS),
            intended: None,
            operator: OperatorTruthSlot::default(),
            replay_done_reported: false,
            seen_at_last_frame: 0,
            presence: PresenceTracker::new(gaze.silence_ms),
            recorded_clock_shift_ns: 0,
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        self.follow_display();
        self.poll_udp();
        self.forward();
        loop {
            let frame = match self.frames.receive() {
                Ok(Some(frame)) => frame,
                Ok(None) => break,
                Err(e) => {
                    self.stats.channel_errors += 1;
                    self.reporter.warn("frame receive", e);
                    break;
                }
            };
            let received_ns = monotonic_ns();
            let header = *frame.header();
            drop(frame);
            let frame_time_ns = self.frame_time_ns(&header);
            self.take_samples_for(&header, frame_time_ns);
            self.forward();
            self.publish_heatmap(&header, frame_time_ns, received_ns);
        }
        self.stats.ingest = self.ingest.counters();
        self.stats.binning = self.builder.binning_counters();
        self.frames.wait(STEP_WAIT);
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(&self.latency)
    }

    fn counters(&self) -> Option<String> {
        Some(self.stats.to_string())
    }
}

/// Opens the configured gaze source.
fn open_input(
    ctx: &Context,
    gaze: &GazeSection,
    frame_shape: Shape,
    operator: &OperatorParams,
) -> Result<Input, ServiceError> {
    Ok(match gaze.source {
        GazeSource::Sim => Input::Sim {
            sim: Box::new(SimInput::new(operator)?),
            truths: Box::new(ctx.ipc.subscriber::<channels::SimTruth>(frame_shape)?),
        },
        GazeSource::Udp => {
            let addr = gaze.udp_bind.parse().map_err(ServiceError::UdpBind)?;
            let udp = UdpInput::bind(addr)?;
            let bound = udp.local_addr().map_err(ServiceError::LocalAddress)?;
            tracing::info!("listening for gaze datagrams v1 on udp {bound}");
            Input::Udp(Box::new(udp))
        }
        GazeSource::Replay => {
            let replay = ReplayInput::open(&gaze.replay_file)?;
            tracing::info!("replaying {}", gaze.replay_file);
            Input::Replay(Box::new(replay))
        }
        GazeSource::Recording => {
            let recording = RecordingInput::open(std::path::Path::new(&gaze.recording_file))?;
            tracing::info!(
                "replaying the {} gaze samples of {}",
                recording.len(),
                gaze.recording_file
            );
            Input::Recording(Box::new(recording))
        }
    })
}

impl GazeService {
    /// Takes the operator display's newest layout into the screen mapping. Samples already
    /// mapped keep the layout they were looked at with.
    fn follow_display(&mut self) {
        let newest = match self.layouts.receive_latest() {
            Ok(Some(geometry)) => geometry,
            Ok(None) => return,
            Err(e) => {
                self.stats.channel_errors += 1;
                self.reporter.warn("display layout receive", e);
                return;
            }
        };
        if self.layout.is_some_and(|l| l.same_layout(&newest)) {
            return;
        }
        let [width, height] = self.frame_grid;
        match ScreenMapping::from_display(&newest, &self.tracker, width, height) {
            Ok(mapping) => {
                self.ingest.set_mapping(mapping);
                self.stats.display_layouts += 1;
                let [x, y, w, h] = newest.image_px;
                tracing::info!(
                    "gaze mapped by the display's layout {} (pid {}): image at {x:.0},{y:.0} \
                     {w:.0}x{h:.0} px of a {}x{} px monitor",
                    newest.revision,
                    newest.pid,
                    newest.monitor_px[0],
                    newest.monitor_px[1]
                );
            }
            Err(e) => {
                self.stats.display_layouts_refused += 1;
                self.reporter.warn("display layout refused", e);
            }
        }
        self.layout = Some(newest);
    }

    /// Reads every queued tracker datagram (source `udp`).
    fn poll_udp(&mut self) {
        if let Input::Udp(udp) = &mut self.input {
            let reporter = &mut self.reporter;
            udp.poll(&mut self.ingest, now_i64, &mut self.points, |p| {
                reporter.warn("gaze datagram", p)
            });
            self.stats.socket_errors = udp.socket_errors;
            self.stats.kernel_drops = udp.kernel_drops;
        }
    }

    /// The time that closes the frame's gaze interval: its capture, on the recorded clock for
    /// a recording.
    fn frame_time_ns(&mut self, header: &russ_core::messages::UsFrameHeader) -> i64 {
        let capture_ns = i64::try_from(header.trace.capture_ns).unwrap_or(i64::MAX);
        match &mut self.input {
            Input::Recording(recording) => {
                let recorded = recording.frame_time_ns(header.trace.seq, capture_ns);
                self.recorded_clock_shift_ns = capture_ns - recorded;
                recorded
            }
            _ => capture_ns,
        }
    }

    /// Takes the source's samples up to the frame's time into `points`.
    fn take_samples_for(&mut self, header: &russ_core::messages::UsFrameHeader, capture_ns: i64) {
        match &mut self.input {
            Input::Recording(recording) => {
                recording.play_until(capture_ns, &mut self.points);
                if let Some(slot) = recording.operator(header.trace.seq) {
                    self.operator = slot;
                }
                self.stats.recorded_samples = recording.played;
                self.stats.unrecorded_frames = recording.unknown_frames;
                if recording.finished() && !self.replay_done_reported {
                    tracing::info!(
                        "the recording's gaze is played; heatmaps are empty from now on"
                    );
                    self.replay_done_reported = true;
                }
            }
            Input::Udp(_) => self.poll_udp(),
            Input::Replay(replay) => {
                let reporter = &mut self.reporter;
                replay.play_until(capture_ns, &mut self.ingest, &mut self.points, |path, e| {
                    reporter.warn("gaze replay line", format_args!("{path}: {e}"))
                });
                self.stats.replay_bad_lines = replay.bad_lines;
                if replay.finished() && !self.replay_done_reported {
                    tracing::info!("replay finished; heatmaps are empty from now on");
                    self.replay_done_reported = true;
                }
            }
            Input::Sim { sim, truths } => {
                if !take_truth(
                    sim,
                    truths,
                    header.trace.seq,
                    &mut self.stats,
                    &mut self.reporter,
                ) {
                    self.stats.truth_late += 1;
                }
                let geometry = FrameGeometry {
                    size_px: [header.width as f32, header.height as f32],
                    spacing_mm: header.pixel_spacing_mm,
                };
                let truth = sim.step(
                    capture_ns,
                    geometry,
                    self.max_interval_ns,
                    &mut self.ingest,
                    &mut self.points,
                );
                if let Some(t) = truth {
                    self.operator = OperatorTruthSlot {
                        intended_vessel: t.intended_vessel,
                        glancing: u8::from(t.glancing),
                    };
                }
                if let Some(truth) = truth
                    && self.intended != Some(truth.intended_vessel)
                {
                    self.intended = Some(truth.intended_vessel);
                    tracing::info!(
                        "operator intends vessel {} from frame {} (visible: {})",
                        truth.intended_vessel,
                        header.trace.seq,
                        truth.intended_visible
                    );
                }
            }
        }
    }

    /// Renders and publishes the frame's heatmap.
    fn publish_heatmap(
        &mut self,
        header: &russ_core::messages::UsFrameHeader,
        capture_ns: i64,
        received_ns: u64,
    ) {
        let seen = self.ingest.counters().samples_seen() + self.stats.recorded_samples;
        let samples_in_frame = seen - self.seen_at_last_frame;
        self.seen_at_last_frame = seen;
        let mut trace = header.trace;
        trace.set_received(Stage::Gaze, received_ns);
        let counters = self.ingest.counters();
        let usable =
            counters.samples_accepted + counters.samples_off_image + self.stats.recorded_samples;
        // Judged at the frame's time, not when this loop got to it, so that the presence
        // depends on the gaze alone and a replay repeats it.
        let (gaze, change) = self
            .presence
            .update(usable, u64::try_from(capture_ns).unwrap_or(0));
        self.stats.silences = self.presence.silences;
        match change {
            Some(PresenceChange::SilenceBegan { silent_for_ns }) => tracing::warn!(
                "gaze silent: {}; the operator's intention is unknown, and heatmaps say so \
                 (the controller acts as robot.controller.on_gaze_silence says)",
                if silent_for_ns == u64::MAX {
                    "no usable sample from the tracker yet".to_string()
                } else {
                    format!("no usable sample for {} ms", silent_for_ns / 1_000_000)
                }
            ),
            Some(PresenceChange::GazeBack { silent_for_ns }) if silent_for_ns != u64::MAX => {
                tracing::info!(
                    "gaze back after {} ms of silence",
                    silent_for_ns / 1_000_000
                )
            }
            Some(PresenceChange::GazeBack { .. }) => tracing::info!("gaze: first usable sample"),
            None => {}
        }
        let (builder, side, operator) = (&mut self.builder, self.side, self.operator);
        let mut rendered = None;
        let sent = self.heatmaps.publish(|h, payload| {
            let made = builder.render_frame(capture_ns, payload);
            trace.set_done(Stage::Gaze, monotonic_ns());
            h.trace = trace;
            h.width = side;
            h.height = side;
            h.n_samples = u32::try_from(samples_in_frame).unwrap_or(u32::MAX);
            h.gaze = gaze;
            h.operator = operator;
            if let Ok(made) = &made {
                h.n_valid = made.on_map as u32;
            }
            rendered = Some(made);
        });
        match rendered {
            Some(Ok(made)) if made.on_map > 0 => self.stats.heatmaps_with_gaze += 1,
            // The payload length is the channel's shape, which the builder was made for.
            Some(Err(e)) => self.reporter.warn("heatmap", e),
            _ => {}
        }
        match sent {
            Ok(_) => {
                self.stats.heatmaps += 1;
                self.latency.record_stage(Stage::Gaze, &trace);
            }
            Err(e) => {
                self.stats.channel_errors += 1;
                self.reporter.warn("heatmap publish", e);
            }
        }
    }

    /// Hands the new gaze points to the heatmap builder and publishes each as a `GazeSample`.
    fn forward(&mut self) {
        for point in self.points.drain(..) {
            self.builder.add_point(point);
            let sample = GazeSample {
                t_ns: u64::try_from(point.host_ns + self.recorded_clock_shift_ns).unwrap_or(0),
                x_px: point.pixel_xy[0],
                y_px: point.pixel_xy[1],
                valid: 1,
            };
            if let Err(e) = self.samples.send(sample) {
                self.stats.channel_errors += 1;
                self.reporter.warn("gaze sample publish", e);
            }
        }
    }
}

/// Takes the newest simulator truth into `sim`, waiting briefly for the one of frame `seq`;
/// returns whether that one is in use.
fn take_truth(
    sim: &mut SimInput,
    truths: &SliceSubscriber<channels::SimTruth>,
    seq: u64,
    stats: &mut GazeStats,
    reporter: &mut Reporter,
) -> bool {
    for attempt in 0..2 {
        match truths.receive_latest() {
            Ok(Some(truth)) => sim.set_truth(truth.header()),
            Ok(None) => {}
            Err(e) => {
                stats.channel_errors += 1;
                reporter.warn("simulator truth receive", e);
            }
        }
        if sim.truth_seq().is_some_and(|s| s >= seq) {
            return true;
        }
        if attempt == 0 {
            truths.wait(TRUTH_WAIT);
        }
    }
    false
}
