//! The history as a [`Service`]: every gaze heatmap enters the window with the previous frame's
//! mask, waited for up to `history.mask_wait_ms` (past that, the newest older mask there is,
//! counted as late); each step publishes the window of the newest heatmap (the ones it
//! supersedes are counted), its gaze frames moved by the drift correction's offset
//! (`russ_perception::drift`, voting with the vessel-map service's maps). Before a window the
//! history waits up to `history.drift_correction.map_wait_ms` for the map that
//! `map_lag_frames` puts into that window's offset (late ones are counted, and while maps stay
//! late no window waits: a stopped vessel-map service must not slow every window). Bad input is
//! counted in the assembler and reported rate-limited.

use russ_core::latency::LatencyRecorder;
use russ_core::messages::GazePresence;
use russ_core::{Stage, Trace, monotonic_ns};
use russ_gaze::GazeSection;
use russ_ipc::{ChannelOpenError, Shape, SlicePublisher, SliceSubscriber, channels};
use russ_perception::HistorySection;
use russ_perception::drift::{DriftError, GazeDriftCorrector};
use russ_perception::history::{AssembleError, Stats, WindowAssembler, WindowInfo, WindowSizes};
use russ_service::{Context, Reporter, STEP_WAIT, Service, Step};
use russ_vision::heatmap::scaled_kernel_px;

russ_service::sections! {
    /// The sections the history reads.
    pub struct HistoryConfig {
        history: HistorySection,
        /// For the kernel the gaze service renders the heatmaps with.
        gaze: GazeSection,
    }
}

/// Why the history could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Assemble(#[from] AssembleError),
    #[error(transparent)]
    Drift(#[from] DriftError),
}

pub struct HistoryService {
    frames: u32,
    side: u32,
    assembler: WindowAssembler,
    heatmaps: SliceSubscriber<channels::GazeHeatmaps>,
    masks: SliceSubscriber<channels::Masks>,
    vessel_maps: SliceSubscriber<channels::VesselMaps>,
    drift: GazeDriftCorrector,
    windows: SlicePublisher<channels::HistoryWindows>,
    latency: LatencyRecorder,
    reporter: Reporter,
    /// Heatmaps whose window was not published because a newer one was queued behind them.
    windows_superseded: u64,
    mask_wait_ns: u64,
    /// Heatmaps whose previous frame's mask did not come in time.
    late_masks: u64,
    map_wait_ns: u64,
    /// The maps' schedule, from the newest map's header (0 until a map came).
    map_every_frames: u64,
    /// The last awaited map did not come in time: no window waits until a map comes.
    maps_late: bool,
    /// Windows whose awaited vessel map did not come in time.
    late_vessel_maps: u64,
}

impl Service for HistoryService {
    const NAME: &'static str = "history";
    type Config = HistoryConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: HistoryConfig) -> Result<Self, ServiceError> {
        let sizes = &ctx.common.sizes;
        let (frames, side, mask_side) = (
            sizes.history_frames,
            sizes.history_size,
            sizes.segmenter_size,
        );
        let assembler = WindowAssembler::new(WindowSizes {
            frames: frames as usize,
            side_px: side as usize,
            mask_side_px: mask_side as usize,
            max_mask_lag_frames: config.history.max_mask_lag_frames,
        })?;
        let heatmaps = ctx
            .ipc
            .subscriber::<channels::GazeHeatmaps>(Shape::image(side, side))?;
        let masks = ctx
            .ipc
            .subscriber::<channels::Masks>(Shape::image(mask_side, mask_side))?;
        let vessel_maps = ctx
            .ipc
            .subscriber::<channels::VesselMaps>(Shape::image(mask_side, mask_side))?;
        let drift = GazeDriftCorrector::new(
            &config.history.drift_correction,
            side as usize,
            scaled_kernel_px(config.gaze.reference_kernel_px, side as usize),
            mask_side as usize,
        )?;
        let windows = ctx
            .ipc
            .publisher::<channels::HistoryWindows>(Shape::new(&[2, frames, side, side]))?;
        tracing::info!(
            "windows of 2 x {frames} x {side} x {side}, masks {mask_side} x {mask_side}"
        );
        Ok(HistoryService {
            frames,
            side,
            assembler,
            heatmaps,
            masks,
            vessel_maps,
            drift,
            windows,
            latency: LatencyRecorder::new(ctx.budget_ns()),
            reporter: Reporter::default(),
            windows_superseded: 0,
            mask_wait_ns: config.history.mask_wait_ms * 1_000_000,
            late_masks: 0,
            map_wait_ns: config.history.drift_correction.map_wait_ms * 1_000_000,
            map_every_frames: 0,
            maps_late: false,
            late_vessel_maps: 0,
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        // Every queued heatmap goes into the rings, but only the newest one's window is
        // published: the estimator takes the newest window anyway, and publishing one window
        // per heatmap would let a backlog keep this loop from returning (and from beating).
        let mut newest = None;
        loop {
            let heatmap = match self.heatmaps.receive() {
                Ok(Some(heatmap)) => heatmap,
                Ok(None) => break,
                Err(e) => {
                    self.reporter.warn("heatmap receive", e);
                    break;
                }
            };
            let received_ns = monotonic_ns();
            let mut trace = heatmap.header().trace;
            self.await_previous_mask(trace.seq, received_ns + self.mask_wait_ns);
            let gaze = heatmap.header().gaze;
            trace.set_received(Stage::History, received_ns);
            if let Err(e) = self.drift.observe_gaze(trace.seq, heatmap.payload()) {
                self.reporter.warn("heatmap", e);
            }
            match self.assembler.add_heatmap(trace.seq, heatmap.payload()) {
                Ok(info) => {
                    if newest.replace((trace, info, gaze)).is_some() {
                        self.windows_superseded += 1;
                    }
                }
                Err(e) => self.reporter.warn("heatmap", e),
            }
        }
        if let Some((trace, info, gaze)) = newest {
            self.await_vessel_map(trace.seq, monotonic_ns() + self.map_wait_ns);
            self.publish(trace, info, gaze);
        }
        self.take_masks();
        self.take_vessel_maps();
        self.heatmaps.wait(STEP_WAIT);
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(&self.latency)
    }

    fn counters(&self) -> Option<String> {
        Some(self.stats().to_string())
    }
}

impl HistoryService {
    /// Publishes the window that ends with the heatmap of `trace`, with that heatmap's gaze
    /// presence.
    fn publish(&mut self, mut trace: Trace, info: WindowInfo, gaze: GazePresence) {
        let missing = self.assembler.counters().missing_masks;
        let (frames, side) = (self.frames, self.side);
        let (assembler, drift) = (&self.assembler, &mut self.drift);
        let mut written = Ok(());
        let sent = self.windows.publish(|header, payload| {
            // The sizes were checked when the assembler and the channel were made.
            written = assembler.write_window(payload).map_err(ServiceError::from);
            if written.is_ok() {
                let gaze_frames = payload.len() / 2;
                written = drift
                    .correct_frames(trace.seq, &mut payload[..gaze_frames])
                    .map_err(ServiceError::from);
            }
            trace.set_done(Stage::History, monotonic_ns());
            header.trace = trace;
            header.frames = frames;
            header.width = side;
            header.height = side;
            header.filled = info.filled as u32;
            header.missing_masks = missing;
            header.gaze = gaze;
        });
        if let Err(e) = written {
            self.reporter.warn("window", e);
        }
        match sent {
            Ok(_) => self.latency.record_stage(Stage::History, &trace),
            Err(e) => self.reporter.warn("window publish", e),
        }
    }

    /// Stores queued masks until the one of the frame before `seq` (or a later one) is there or
    /// `deadline_ns` passes.
    fn await_previous_mask(&mut self, seq: u64, deadline_ns: u64) {
        let Some(previous) = seq.checked_sub(1) else {
            return;
        };
        loop {
            self.take_masks();
            if self.assembler.has_mask_since(previous) {
                return;
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                self.late_masks += 1;
                return;
            }
            self.masks
                .wait(std::time::Duration::from_nanos(deadline_ns - now));
        }
    }

    /// Takes queued vessel maps until the window of frame `seq` lacks none its offset must
    /// include, or `deadline_ns` passes.
    fn await_vessel_map(&mut self, seq: u64, deadline_ns: u64) {
        self.take_vessel_maps();
        if self.maps_late {
            return;
        }
        while self.drift.lacks_map_for(seq, self.map_every_frames) {
            let now = monotonic_ns();
            if now >= deadline_ns {
                self.late_vessel_maps += 1;
                self.maps_late = true;
                return;
            }
            self.vessel_maps
                .wait(std::time::Duration::from_nanos(deadline_ns - now));
            self.take_vessel_maps();
        }
    }

    /// Stores every queued mask in the assembler.
    fn take_masks(&mut self) {
        loop {
            match self.masks.receive() {
                Ok(Some(mask)) => {
                    let seq = mask.header().trace.seq;
                    if let Err(e) = self.assembler.add_mask(seq, mask.payload()) {
                        self.reporter.warn("mask", e);
                    }
                }
                Ok(None) => return,
                Err(e) => {
                    self.reporter.warn("mask receive", e);
                    return;
                }
            }
        }
    }

    /// Lets the drift correction vote with every queued vessel map.
    fn take_vessel_maps(&mut self) {
        loop {
            match self.vessel_maps.receive() {
                Ok(Some(map)) => {
                    let seq = map.header().trace.seq;
                    self.map_every_frames = u64::from(map.header().every_frames);
                    self.maps_late = false;
                    if let Err(e) = self.drift.observe_vessels(seq, map.payload()) {
                        self.reporter.warn("vessel map", e);
                    }
                }
                Ok(None) => return,
                Err(e) => {
                    self.reporter.warn("vessel map receive", e);
                    return;
                }
            }
        }
    }

    fn stats(&self) -> Stats<'_> {
        let receive_errors = self.reporter.count("heatmap receive")
            + self.reporter.count("mask receive")
            + self.reporter.count("vessel map receive");
        Stats {
            assembler: &self.assembler,
            receive_errors,
            windows_superseded: self.windows_superseded,
            late_masks: self.late_masks,
            late_vessel_maps: self.late_vessel_maps,
            drift: &self.drift,
        }
    }
}
