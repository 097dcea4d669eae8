//! The display as a [`Service`]: takes the newest sample of each channel it shows, paints and
//! presents a picture for every new frame (and a few times a second for the strip alone),
//! publishes the image's layout on the monitor whenever it changes, turns keys into scan
//! requests and answers snapshot requests.
//!
//! It never holds up a producer: every channel is read to its newest sample without waiting,
//! and a frame that a newer one replaced before it was painted is counted as dropped, as are
//! frames that the channel's queue replaced while the display was busy.

use crate::layout::Layout;
use crate::paint::{FrameView, MapView, MaskView, Painter, Scene};
use crate::snapshot;
use crate::status::{self, StatusInputs};
use crate::window::{DisplayWindow, WindowError};
use russ_config::DisplaySection;
use russ_core::latency::{LatencyRecorder, LatencyRow, SequenceGaps, name_str};
use russ_core::messages::{
    DisplayGeometry, DisplayReply, DisplayRequest, GazeSample, RobotState, ScanRequest,
    UsFrameHeader, VesselMaskHeader, fixed_text, text_of,
};
use russ_core::{Stage, monotonic_ns};
use russ_ipc::{
    ChannelOpenError, Shape, SliceChannel, SliceSubscriber, ValuePublisher, ValueSubscriber,
    channels,
};
use russ_service::{Context, Reporter, Service, Step};
use std::fmt;
use std::path::Path;
use std::time::Duration;

/// Longest wait for a frame in one step: window events are handled at least this often.
const EVENT_WAIT: Duration = Duration::from_millis(10);
/// Without new frames the strip is repainted this often, ns.
const STRIP_REFRESH_NS: u64 = 250_000_000;

russ_service::sections! {
    /// The sections the display reads: its own, and the controller's vision age limit, which
    /// says when the banner reports stale vision.
    pub struct DisplayConfig {
        display: DisplaySection,
        robot: russ_robot::config::RobotSection,
    }
}

/// Why the display could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Window(#[from] WindowError),
}

/// What the display counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DisplayStats {
    /// Pictures presented with a new frame.
    pub frames_shown: u64,
    /// Frames replaced by a newer one before they were painted.
    pub frames_superseded: u64,
    /// Frames the channel's queue replaced before the display read them.
    pub frames_unseen: u64,
    /// Layouts published.
    pub layouts: u64,
    pub snapshots: u64,
    /// Requests not carried out (an unknown kind, a bad path, a write error).
    pub requests_failed: u64,
    pub scan_requests: u64,
    /// Samples that could not be received or sent.
    pub channel_errors: u64,
}

impl DisplayStats {
    pub fn dropped(&self) -> u64 {
        self.frames_superseded + self.frames_unseen
    }
}

impl fmt::Display for DisplayStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "display counters: frames_shown={} frames_superseded={} frames_unseen={} \
             layouts={} snapshots={} requests_failed={} scan_requests={} channel_errors={}",
            self.frames_shown,
            self.frames_superseded,
            self.frames_unseen,
            self.layouts,
            self.snapshots,
            self.requests_failed,
            self.scan_requests,
            self.channel_errors
        )
    }
}

/// The frame numbers of what the last picture shows (for a snapshot's texts).
#[derive(Debug, Clone, Copy, Default)]
struct Shown {
    frame: Option<u64>,
    heatmap: Option<u64>,
    attention: Option<u64>,
    mask: Option<u64>,
}

/// The newest sample of a slice channel, copied out of shared memory.
struct Newest<H, E> {
    header: Option<H>,
    payload: Vec<E>,
}

impl<H: Copy, E: Copy> Newest<H, E> {
    fn new() -> Self {
        Newest {
            header: None,
            payload: Vec::new(),
        }
    }

    /// Takes the newest queued sample, if any; returns whether one came.
    fn take<C: SliceChannel<Header = H, Elem = E>>(
        &mut self,
        subscriber: &SliceSubscriber<C>,
        stats: &mut DisplayStats,
        reporter: &mut Reporter,
    ) -> bool {
        match subscriber.receive_latest() {
            Ok(Some(sample)) => {
                self.header = Some(*sample.header());
                self.payload.clear();
                self.payload.extend_from_slice(sample.payload());
                true
            }
            Ok(None) => false,
            Err(e) => {
                stats.channel_errors += 1;
                reporter.warn(C::NAME, e);
                false
            }
        }
    }
}

pub struct DisplayService {
    window: DisplayWindow,
    painter: Painter,
    frames: SliceSubscriber<channels::Frames>,
    heatmaps: SliceSubscriber<channels::GazeHeatmaps>,
    attention: SliceSubscriber<channels::Attention>,
    masks: SliceSubscriber<channels::Masks>,
    gaze: ValueSubscriber<channels::GazeSamples>,
    robot: ValueSubscriber<channels::RobotStates>,
    latency_tables: ValueSubscriber<channels::Latency>,
    requests: ValueSubscriber<channels::DisplayRequests>,
    replies: ValuePublisher<channels::DisplayReplies>,
    geometries: ValuePublisher<channels::DisplayGeometries>,
    scan: ValuePublisher<channels::ScanRequests>,
    frame: Newest<UsFrameHeader, u8>,
    heatmap: Newest<russ_core::messages::GazeHeatmapHeader, f32>,
    attention_map: Newest<russ_core::messages::AttentionHeader, f32>,
    mask: Newest<VesselMaskHeader, u8>,
    gaze_point: Option<GazeSample>,
    robot_state: Option<RobotState>,
    e2e: Option<LatencyRow>,
    show_heatmap: bool,
    show_attention: bool,
    opacity: f32,
    gaze_max_age_ns: u64,
    vision_max_age_ns: u64,
    frame_px: [u32; 2],
    geometry: Option<DisplayGeometry>,
    shown: Shown,
    last_present_ns: u64,
    /// Presents of the last second, for the frame rate in the strip.
    presents: std::collections::VecDeque<u64>,
    gaps: SequenceGaps,
    stats: DisplayStats,
    latency: LatencyRecorder,
    reporter: Reporter,
}

impl Service for DisplayService {
    const NAME: &'static str = "display";
    type Config = DisplayConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: DisplayConfig) -> Result<Self, ServiceError> {
        let sizes = ctx.common.sizes.clone();
        let frame_shape = Shape::image(sizes.frame_width, sizes.frame_height);
        let side = sizes.history_size;
        let seg = sizes.segmenter_size;
        let section = config.display;
        let title = format!("gaze-russ display ({})", ctx.domain.name());
        let window = DisplayWindow::open(&section, &title)?;
        let (monitor_px, monitor_mm) = window.monitor();
        tracing::info!(
            "window {title:?}: {}x{} px on a {}x{} px ({:.0}x{:.0} mm) monitor",
            window.size()[0],
            window.size()[1],
            monitor_px[0],
            monitor_px[1],
            monitor_mm[0],
            monitor_mm[1]
        );
        Ok(DisplayService {
            window,
            painter: Painter::new(),
            frames: ctx.ipc.subscriber::<channels::Frames>(frame_shape)?,
            heatmaps: ctx
                .ipc
                .subscriber::<channels::GazeHeatmaps>(Shape::image(side, side))?,
            attention: ctx
                .ipc
                .subscriber::<channels::Attention>(Shape::image(seg, seg))?,
            masks: ctx
                .ipc
                .subscriber::<channels::Masks>(Shape::image(seg, seg))?,
            gaze: ctx.ipc.value_subscriber::<channels::GazeSamples>()?,
            robot: ctx.ipc.value_subscriber::<channels::RobotStates>()?,
            latency_tables: ctx.ipc.value_subscriber::<channels::Latency>()?,
            requests: ctx.ipc.value_subscriber::<channels::DisplayRequests>()?,
            replies: ctx.ipc.value_publisher::<channels::DisplayReplies>()?,
            geometries: ctx.ipc.value_publisher::<channels::DisplayGeometries>()?,
            scan: ctx.ipc.value_publisher::<channels::ScanRequests>()?,
            frame: Newest::new(),
            heatmap: Newest::new(),
            attention_map: Newest::new(),
            mask: Newest::new(),
            gaze_point: None,
            robot_state: None,
            e2e: None,
            show_heatmap: section.show_heatmap,
            show_attention: section.show_attention,
            opacity: section.overlay_opacity as f32,
            gaze_max_age_ns: (section.gaze_point_max_age_ms * 1e6) as u64,
            vision_max_age_ns: (config.robot.control.vision_max_age_ms * 1e6) as u64,
            frame_px: [sizes.frame_width, sizes.frame_height],
            geometry: None,
            shown: Shown::default(),
            last_present_ns: 0,
            presents: std::collections::VecDeque::with_capacity(256),
            gaps: SequenceGaps::default(),
            stats: DisplayStats::default(),
            latency: LatencyRecorder::new(ctx.budget_ns()),
            reporter: Reporter::default(),
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        let received_ns = monotonic_ns();
        let new_frame = self.take_frames();
        self.take_overlays();
        let toggled = self.handle_keys();
        self.handle_requests();
        let layout = self.layout();
        let now = monotonic_ns();
        let repaint = new_frame
            || toggled
            || self.painter.layout() != Some(layout)
            || now.saturating_sub(self.last_present_ns) >= STRIP_REFRESH_NS;
        if repaint {
            self.present(layout, new_frame.then_some(received_ns))?;
        } else {
            self.window.pump();
        }
        if !self.window.is_open() {
            tracing::info!("the window was closed");
            return Ok(Step::Done);
        }
        self.publish_geometry(layout);
        self.frames.wait(EVENT_WAIT);
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(&self.latency)
    }

    fn counters(&self) -> Option<String> {
        Some(self.stats.to_string())
    }
}

impl DisplayService {
    /// Takes the newest frame (copied once); counts the ones it replaces and the ones never
    /// seen.
    fn take_frames(&mut self) -> bool {
        let mut newest = None;
        let mut taken = 0u64;
        loop {
            match self.frames.receive() {
                Ok(Some(sample)) => {
                    let seq = sample.header().trace.seq;
                    self.stats.frames_unseen += self.gaps.missing_before(seq);
                    // The one before goes back to shared memory uncopied.
                    newest = Some(sample);
                    taken += 1;
                }
                Ok(None) => break,
                Err(e) => {
                    self.stats.channel_errors += 1;
                    self.reporter.warn("frame receive", e);
                    break;
                }
            }
        }
        self.stats.frames_superseded += taken.saturating_sub(1);
        let Some(sample) = newest else {
            return false;
        };
        self.frame.header = Some(*sample.header());
        self.frame.payload.clear();
        self.frame.payload.extend_from_slice(sample.payload());
        true
    }

    fn take_overlays(&mut self) {
        let (stats, reporter) = (&mut self.stats, &mut self.reporter);
        self.heatmap.take(&self.heatmaps, stats, reporter);
        self.attention_map.take(&self.attention, stats, reporter);
        self.mask.take(&self.masks, stats, reporter);
        match self.gaze.receive_latest() {
            Ok(Some(sample)) => self.gaze_point = Some(sample),
            Ok(None) => {}
            Err(e) => {
                stats.channel_errors += 1;
                reporter.warn("gaze sample receive", e);
            }
        }
        match self.robot.receive_latest() {
            Ok(Some(state)) => self.robot_state = Some(state),
            Ok(None) => {}
            Err(e) => {
                stats.channel_errors += 1;
                reporter.warn("robot state receive", e);
            }
        }
        loop {
            match self.latency_tables.receive() {
                Ok(Some(table)) if name_str(&table.process) == "controller" => {
                    self.e2e = table.row("end-to-end").copied().or(self.e2e);
                }
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(e) => {
                    stats.channel_errors += 1;
                    reporter.warn("latency table receive", e);
                    break;
                }
            }
        }
    }

    /// Scan keys go to the controller as requests; overlay keys toggle. Returns whether an
    /// overlay was toggled.
    fn handle_keys(&mut self) -> bool {
        let mut toggled = false;
        for key in self.window.keys_pressed() {
            let kind = match key {
                minifb::Key::S => ScanRequest::START,
                minifb::Key::X => ScanRequest::STOP,
                minifb::Key::R => ScanRequest::RESUME,
                minifb::Key::H => {
                    self.show_heatmap = !self.show_heatmap;
                    toggled = true;
                    continue;
                }
                minifb::Key::A => {
                    self.show_attention = !self.show_attention;
                    toggled = true;
                    continue;
                }
                _ => continue,
            };
            let request = ScanRequest {
                t_ns: monotonic_ns(),
                kind,
            };
            match self.scan.send(request) {
                Ok(_) => {
                    self.stats.scan_requests += 1;
                    tracing::info!("key {key:?}: scan request {kind} sent");
                }
                Err(e) => {
                    self.stats.channel_errors += 1;
                    self.reporter.warn("scan request send", e);
                }
            }
        }
        toggled
    }

    fn handle_requests(&mut self) {
        loop {
            let request = match self.requests.receive() {
                Ok(Some(request)) => request,
                Ok(None) => return,
                Err(e) => {
                    self.stats.channel_errors += 1;
                    self.reporter.warn("display request receive", e);
                    return;
                }
            };
            let outcome = match request.kind {
                DisplayRequest::SNAPSHOT => self.snapshot(&request),
                other => Err(format!("unknown request kind {other}")),
            };
            let (ok, text) = match outcome {
                Ok(text) => {
                    self.stats.snapshots += 1;
                    (1, text)
                }
                Err(text) => {
                    self.stats.requests_failed += 1;
                    tracing::warn!("request {}: {text}", request.id);
                    (0, text)
                }
            };
            let reply = DisplayReply {
                t_ns: monotonic_ns(),
                id: request.id,
                ok,
                message: fixed_text(&text).0,
            };
            if let Err(e) = self.replies.send(reply) {
                self.stats.channel_errors += 1;
                self.reporter.warn("display reply send", e);
            }
        }
    }

    /// Writes what the window shows now.
    fn snapshot(&self, request: &DisplayRequest) -> Result<String, String> {
        let path = text_of(&request.path)
            .filter(|p| !p.is_empty())
            .ok_or("the request's path is empty or not UTF-8")?;
        let layout = self.painter.layout().ok_or("no picture shown yet")?;
        let [l, t, w, h] = layout.image;
        let seq = |s: Option<u64>| s.map_or("none".to_string(), |s| s.to_string());
        let shown = self.shown;
        let texts = [
            ("russ.frame_seq", seq(shown.frame)),
            ("russ.heatmap_seq", seq(shown.heatmap)),
            ("russ.attention_seq", seq(shown.attention)),
            ("russ.mask_seq", seq(shown.mask)),
            ("russ.image_in_window", format!("{l},{t},{w},{h}")),
            (
                "russ.layout_revision",
                seq(self.geometry.map(|g| g.revision)),
            ),
        ];
        let [ww, wh] = layout.window_px;
        snapshot::write(Path::new(path), self.painter.buffer(), [ww, wh], &texts)
            .map_err(|e| e.to_string())?;
        Ok(format!("wrote {path} ({ww}x{wh})"))
    }

    /// The layout of the window as it is now, for the newest frame's pixel spacing.
    fn layout(&self) -> Layout {
        let spacing = self.frame.header.map_or([1.0, 1.0], |h| h.pixel_spacing_mm);
        Layout::new(self.window.size(), self.frame_px, spacing)
    }

    /// Paints and presents; a picture with a new frame (received at `frame_received_ns`) is
    /// stamped as the frame's display stage.
    fn present(
        &mut self,
        layout: Layout,
        frame_received_ns: Option<u64>,
    ) -> Result<(), ServiceError> {
        let now = monotonic_ns();
        let frame = self
            .frame
            .header
            .map(|h| FrameView {
                pixels: &self.frame.payload,
                size: [h.width, h.height],
            })
            .filter(|f| f.size == self.frame_px);
        let heatmap = self
            .heatmap
            .header
            .filter(|_| self.show_heatmap)
            .map(|h| MapView {
                values: &self.heatmap.payload,
                side: h.width,
            });
        let attention = self
            .attention_map
            .header
            .filter(|_| self.show_attention)
            .map(|h| MapView {
                values: &self.attention_map.payload,
                side: h.width,
            });
        let mask = self.mask.header.map(|h| MaskView {
            pixels: &self.mask.payload,
            size: [h.width, h.height],
            target_px: (h.target.found != 0).then_some(h.target.centroid_px),
        });
        let gaze_px = self
            .gaze_point
            .filter(|g| g.valid != 0 && now.saturating_sub(g.t_ns) <= self.gaze_max_age_ns)
            .map(|g| [g.x_px, g.y_px]);
        while self
            .presents
            .front()
            .is_some_and(|&t| now.saturating_sub(t) > 1_000_000_000)
        {
            self.presents.pop_front();
        }
        let inputs = StatusInputs {
            now_ns: now,
            robot: self.robot_state,
            e2e: self.e2e,
            target: self.mask.header.map(|h| h.target),
            shown_per_s: self.presents.len() as f64,
            dropped: self.stats.dropped(),
            vision_max_age_ns: self.vision_max_age_ns,
        };
        let lines = status::lines(&inputs);
        let scene = Scene {
            frame,
            heatmap,
            attention,
            mask,
            gaze_px,
            opacity: self.opacity,
            status: &lines,
        };
        self.painter.paint(layout, &scene);
        let seq = |trace: Option<russ_core::Trace>| trace.map(|t| t.seq);
        self.shown = Shown {
            frame: seq(frame.and(self.frame.header.map(|h| h.trace))),
            heatmap: seq(heatmap.and(self.heatmap.header.map(|h| h.trace))),
            attention: seq(attention.and(self.attention_map.header.map(|h| h.trace))),
            mask: seq(mask.and(self.mask.header.map(|h| h.trace))),
        };
        self.window
            .present(self.painter.buffer(), layout.window_px)?;
        let shown_ns = monotonic_ns();
        self.last_present_ns = shown_ns;
        if let (Some(received_ns), Some(header)) = (frame_received_ns, self.frame.header) {
            let mut trace = header.trace;
            trace.set_received(Stage::Display, received_ns);
            trace.set_done(Stage::Display, shown_ns);
            self.latency.record_stage(Stage::Display, &trace);
            self.stats.frames_shown += 1;
            self.presents.push_back(shown_ns);
        }
        Ok(())
    }

    /// Publishes where the image is on the monitor when that changed.
    fn publish_geometry(&mut self, layout: Layout) {
        let Some([x, y]) = self.window.position() else {
            return;
        };
        let (monitor_px, monitor_mm) = self.window.monitor();
        let [l, t, w, h] = layout.image;
        let candidate = DisplayGeometry {
            t_ns: monotonic_ns(),
            revision: self.geometry.map_or(1, |g| g.revision + 1),
            pid: std::process::id(),
            monitor_px,
            monitor_mm,
            window_px: [x, y, layout.window_px[0] as i32, layout.window_px[1] as i32],
            image_px: [x as f32 + l as f32, y as f32 + t as f32, w as f32, h as f32],
            frame_px: self.frame_px,
        };
        if self.geometry.is_some_and(|g| g.same_layout(&candidate)) || w == 0 || h == 0 {
            return;
        }
        match self.geometries.send(candidate) {
            Ok(_) => {
                self.stats.layouts += 1;
                tracing::info!(
                    "layout {}: window at {x},{y} {}x{} px, image at {:.0},{:.0} {w}x{h} px",
                    candidate.revision,
                    layout.window_px[0],
                    layout.window_px[1],
                    candidate.image_px[0],
                    candidate.image_px[1]
                );
                self.geometry = Some(candidate);
            }
            Err(e) => {
                self.stats.channel_errors += 1;
                self.reporter.warn("layout publish", e);
            }
        }
    }
}
