//! The vessel-map service as a [`Service`]: every frame whose sequence number is a multiple of
//! `models.vessel_map_every_frames`, segmented with an all-zero attention (which segments every
//! vessel) and published on `VesselMaps` for the history's drift correction.
//!
//! It is a process of its own so that this extra segmenter run takes only what the
//! frame-to-command path leaves: the config runs it at a low priority (nice 19 in
//! `config/sim.toml`), so on a busy machine its maps come later, not the masks. The schedule is
//! fixed by the frames' numbers and every due frame queued is segmented, in order, so that the
//! maps (and the history's correction, which waits for them) are the same however fast this
//! process ran (`docs/ARCHITECTURE.md`, Determinism); a due frame it never received (the queue
//! overflowed, or the frame was lost before) is counted as missed.

use russ_ipc::{ChannelOpenError, Shape, SlicePublisher, SliceSubscriber, channels};
use russ_perception::ModelsConfig;
use russ_perception::drift::vessel_map_due;
use russ_perception::segmenter::{Segmenter, SegmenterError};
use russ_service::{Context, Reporter, STEP_WAIT, Service, Step};

/// Why the vessel-map service could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Segmenter(#[from] SegmenterError),
    #[error(
        "models.vessel_map_every_frames is 0 (no vessel maps): set it to the frames between \
         maps, or disable [services.vessel-map]"
    )]
    NoMaps,
}

/// What the loop counts, for the rate-limited report.
#[derive(Debug, Default)]
struct Counters {
    maps: u64,
    /// Due frames never received.
    missed: u64,
    failed: u64,
}

pub struct VesselMapService {
    frame_size: (u32, u32),
    seg: u32,
    every_frames: u64,
    /// The last frame's sequence number, for counting the due frames never received.
    last_seq: Option<u64>,
    frames: SliceSubscriber<channels::Frames>,
    maps: SlicePublisher<channels::VesselMaps>,
    segmenter: Segmenter,
    counters: Counters,
    reporter: Reporter,
}

impl Service for VesselMapService {
    const NAME: &'static str = "vessel-map";
    type Config = ModelsConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: ModelsConfig) -> Result<Self, ServiceError> {
        let every_frames = config.models.vessel_map_every_frames;
        if every_frames == 0 {
            return Err(ServiceError::NoMaps);
        }
        let sizes = &ctx.common.sizes;
        let (frame_w, frame_h, seg) = (sizes.frame_width, sizes.frame_height, sizes.segmenter_size);
        let frames = ctx
            .ipc
            .subscriber::<channels::Frames>(Shape::image(frame_w, frame_h))?;
        let maps = ctx
            .ipc
            .publisher::<channels::VesselMaps>(Shape::image(seg, seg))?;
        let params = config.models.vessel_map_runtime();
        let segmenter = Segmenter::from_config(&config.models, &params, sizes)?;
        tracing::info!(
            "running {} without attention on {frame_w}x{frame_h} frames at {seg}x{seg}, \
             at most every {every_frames} frames",
            segmenter.describe(),
        );
        Ok(VesselMapService {
            frame_size: (frame_w, frame_h),
            seg,
            every_frames,
            last_seq: None,
            frames,
            maps,
            segmenter,
            counters: Counters::default(),
            reporter: Reporter::default(),
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        let frame = match self.frames.receive() {
            Ok(Some(frame)) => frame,
            Ok(None) => {
                self.frames.wait(STEP_WAIT);
                return Ok(Step::Continue);
            }
            Err(e) => {
                self.reporter.warn("bad frame", e);
                return Ok(Step::Continue);
            }
        };
        let header = *frame.header();
        let seq = header.trace.seq;
        self.count_missed_before(seq);
        if !vessel_map_due(seq, self.every_frames) {
            return Ok(Step::Continue);
        }
        if let Err(problem) = header.check_size(self.frame_size) {
            self.reporter.warn("bad frame", problem);
            return Ok(Step::Continue);
        }
        let (segmenter, seg) = (&mut self.segmenter, self.seg);
        // Validated at start to fit (`models.vessel_map_every_frames` is at most 300).
        let every_frames = self.every_frames as u32;
        let mut outcome = Ok(());
        let sent = self.maps.publish(|h, map| {
            // On a failure the map goes out empty: an empty map casts no vote.
            if let Err(e) = segmenter.segment(frame.payload(), header.pixel_spacing_mm, None, map) {
                map.fill(0);
                outcome = Err(e);
            }
            h.trace = header.trace;
            h.width = seg;
            h.height = seg;
            h.every_frames = every_frames;
        });
        match (sent, outcome) {
            (Ok(_), Ok(())) => self.counters.maps += 1,
            (Err(e), _) => self.reporter.warn("vessel map not published", e),
            (_, Err(e)) => {
                self.counters.failed += 1;
                self.reporter.warn("vessel map", e);
            }
        }
        Ok(Step::Continue)
    }

    fn counters(&self) -> Option<String> {
        let c = &self.counters;
        Some(format!(
            "vessel-map counters: maps={} missed={} failed={}",
            c.maps, c.missed, c.failed
        ))
    }
}

impl VesselMapService {
    /// Counts the due frames between the last frame received and frame `seq` (a restarted
    /// grabber, whose numbers start again, misses nothing).
    fn count_missed_before(&mut self, seq: u64) {
        if let Some(last) = self.last_seq
            && seq > last + 1
        {
            let due_up_to = |s: u64| s / self.every_frames;
            self.counters.missed += due_up_to(seq - 1) - due_up_to(last);
        }
        self.last_seq = Some(seq);
    }
}
