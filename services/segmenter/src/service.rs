//! The segmenter as a [`Service`].
//!
//! Each mask is made with one defined attention map: that of the frame `attention_lag_frames`
//! before its own (0: the same frame's, the estimator in series as in the paper; 1: the previous
//! frame's, the estimator beside the critical path). The frame waits at most
//! `models.attention_wait_ms` for that map; past that the newest older map there is is used and
//! the mask is marked `stale_attention`, and with none at all an all-zero map (every vessel). A
//! defined map per mask is what makes a replay give the same masks (`docs/ARCHITECTURE.md`,
//! determinism). Only the same frame's map has its stage stamps merged into the mask's trace:
//! another frame's stamps belong to that frame.
//!
//! The map's gaze presence goes into the mask. While the gaze is silent the target is held on
//! the vessel nearest the last target found, instead of the one the (uninformed) attention
//! favours, so that a scan that goes on in silence stays on the followed vessel.

use russ_core::latency::{DropReason, LatencyRecorder, SequenceGaps};
use russ_core::messages::GazePresence;
use russ_core::{Stage, monotonic_ns};
use russ_ipc::{
    ChannelOpenError, ReceiveError, Received, Shape, SlicePublisher, SliceSubscriber, channels,
};
use russ_perception::ModelsConfig;
use russ_perception::segmenter::{Segmenter, SegmenterError};
use russ_service::{Context, Reporter, STEP_WAIT, Service, Step};
use std::time::Duration;

/// Why the segmenter could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Segmenter(#[from] SegmenterError),
}

/// What the loop counts, for the rate-limited report.
#[derive(Debug, Default)]
struct Counters {
    masks: u64,
    stale_attention: u64,
    skipped_frames: u64,
    /// Masks whose target was held on the followed vessel because the gaze was silent.
    held_in_silence: u64,
}

pub struct SegmenterService {
    frame_size: (u32, u32),
    seg: u32,
    attention_lag_frames: u64,
    attention_wait_ns: u64,
    frames: SliceSubscriber<channels::Frames>,
    attention: SliceSubscriber<channels::Attention>,
    masks: SlicePublisher<channels::Masks>,
    segmenter: Segmenter,
    /// The two newest attention maps received, newest last: the wanted one may be followed by
    /// a newer one before its frame is taken.
    attention_maps: [Option<Received<channels::Attention>>; 2],
    latency: LatencyRecorder,
    frame_gaps: SequenceGaps,
    counters: Counters,
    reporter: Reporter,
    /// The last found target's centroid in the mask, px.
    last_target_px: Option<[f32; 2]>,
}

impl Service for SegmenterService {
    const NAME: &'static str = "segmenter";
    type Config = ModelsConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: ModelsConfig) -> Result<Self, ServiceError> {
        let sizes = &ctx.common.sizes;
        let (frame_w, frame_h, seg) = (sizes.frame_width, sizes.frame_height, sizes.segmenter_size);
        let frames = ctx
            .ipc
            .subscriber::<channels::Frames>(Shape::image(frame_w, frame_h))?;
        let attention = ctx
            .ipc
            .subscriber::<channels::Attention>(Shape::image(seg, seg))?;
        let masks = ctx
            .ipc
            .publisher::<channels::Masks>(Shape::image(seg, seg))?;
        let segmenter =
            Segmenter::from_config(&config.models, &config.models.segmenter_runtime(), sizes)?;
        let (lag, wait_ms) = (
            config.models.attention_lag_frames,
            config.models.attention_wait_ms,
        );
        let whose = if lag == 0 {
            "the frame's own"
        } else {
            "the previous frame's"
        };
        let waiting = format!("with {whose} attention map, waited for up to {wait_ms} ms");
        tracing::info!(
            "running {} on {frame_w}x{frame_h} frames at {seg}x{seg}, {waiting}",
            segmenter.describe(),
        );
        Ok(SegmenterService {
            frame_size: (frame_w, frame_h),
            seg,
            attention_lag_frames: lag,
            attention_wait_ns: wait_ms * 1_000_000,
            frames,
            attention,
            masks,
            segmenter,
            attention_maps: [None, None],
            latency: LatencyRecorder::new(ctx.budget_ns()),
            frame_gaps: SequenceGaps::default(),
            counters: Counters::default(),
            reporter: Reporter::default(),
            last_target_px: None,
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        let frame = match self.newest_frame() {
            Ok(Some(frame)) => frame,
            Ok(None) => {
                self.frames.wait(STEP_WAIT);
                return Ok(Step::Continue);
            }
            Err(e) => {
                self.latency.count_dropped(DropReason::Invalid, 1);
                self.reporter.warn("bad frame", e);
                return Ok(Step::Continue);
            }
        };
        let received_ns = monotonic_ns();
        let header = *frame.header();
        let seq = header.trace.seq;
        if let Err(problem) = header.check_size(self.frame_size) {
            self.latency.count_dropped(DropReason::Invalid, 1);
            self.reporter.warn("bad frame", problem);
            return Ok(Step::Continue);
        }
        let wanted = seq.checked_sub(self.attention_lag_frames);
        if let Some(wanted) = wanted
            && let Err(e) = self.await_attention(wanted, received_ns + self.attention_wait_ns)
        {
            self.reporter.warn("attention receive", e);
        }
        let attention = attention_for(&self.attention_maps, wanted);
        let fresh = attention.is_some_and(|a| Some(a.header().trace.seq) == wanted);
        let mut trace = header.trace;
        if fresh && let Some(a) = attention.filter(|a| a.header().trace.seq == seq) {
            trace.merge(&a.header().trace);
        }
        trace.set_received(Stage::Segmenter, received_ns);
        let map = attention.map(|a| a.payload());
        let gaze = attention.map_or_else(GazePresence::default, |a| a.header().gaze);
        let hold = (gaze.silent != 0).then_some(self.last_target_px).flatten();
        self.segmenter.hold_target_near(hold);
        let (segmenter, seg) = (&mut self.segmenter, self.seg);
        let mut outcome = Ok(());
        let mut found = None;
        let sent = self.masks.publish(|h, mask| {
            match segmenter.segment(frame.payload(), header.pixel_spacing_mm, map, mask) {
                Ok(result) => {
                    trace.set_done(Stage::Segmenter, monotonic_ns());
                    h.target = result.target;
                    found = (result.target.found != 0).then_some(result.target.centroid_px);
                    h.confidence = result.confidence;
                    h.pixel_spacing_mm = result.mask_spacing_mm;
                }
                // The sample still goes out, marked by an empty target and zero confidence,
                // so consumers see a frame without a usable result.
                Err(e) => {
                    mask.fill(0);
                    outcome = Err(e);
                }
            }
            h.trace = trace;
            h.width = seg;
            h.height = seg;
            h.stale_attention = u8::from(!fresh);
            h.gaze = gaze;
        });
        if found.is_some() {
            self.last_target_px = found;
        }
        match (sent, outcome) {
            (Ok(_), Ok(())) => {
                self.counters.masks += 1;
                self.counters.held_in_silence += u64::from(hold.is_some());
                self.latency.record_stage(Stage::Segmenter, &trace);
                if !fresh {
                    self.counters.stale_attention += 1;
                    let c = &self.counters;
                    self.reporter.warn(
                        "stale attention",
                        format_args!(
                            "{} masks, {} with stale attention, {} frames skipped (behind)",
                            c.masks, c.stale_attention, c.skipped_frames
                        ),
                    );
                }
            }
            (Err(e), _) => {
                self.latency.count_dropped(DropReason::Failed, 1);
                self.reporter.warn("mask not published", e);
            }
            // The mask went out without a target: the controller counts the frame.
            (_, Err(e)) => self.reporter.warn("bad frame", e),
        }
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(&self.latency)
    }

    fn counters(&self) -> Option<String> {
        let c = &self.counters;
        Some(format!(
            "segmenter counters: masks={} stale_attention={} frames_skipped={} \
             held_in_silence={}",
            c.masks, c.stale_attention, c.skipped_frames, c.held_in_silence
        ))
    }
}

impl SegmenterService {
    /// The newest queued frame; older queued ones are counted as superseded (the segmenter
    /// is behind and latency matters more than completeness: the history fills a missing
    /// mask with zeros), and sequence numbers never received as unseen.
    fn newest_frame(&mut self) -> Result<Option<Received<channels::Frames>>, ReceiveError> {
        let mut newest = None;
        while let Some(frame) = self.frames.receive()? {
            let unseen = self.frame_gaps.missing_before(frame.header().trace.seq);
            self.latency.count_dropped(DropReason::Unseen, unseen);
            if newest.replace(frame).is_some() {
                self.counters.skipped_frames += 1;
                self.latency.count_dropped(DropReason::Superseded, 1);
            }
        }
        Ok(newest)
    }

    /// Receives attention maps until one for frame `wanted` (or later) is there or
    /// `deadline_ns` passes. Maps with the wrong size in their header are dropped and counted.
    fn await_attention(&mut self, wanted: u64, deadline_ns: u64) -> Result<(), ReceiveError> {
        let newest_seq = |maps: &[Option<Received<channels::Attention>>; 2]| {
            maps[1].as_ref().map(|m| m.header().trace.seq)
        };
        if newest_seq(&self.attention_maps).is_some_and(|s| s >= wanted) {
            return Ok(());
        }
        loop {
            while let Some(map) = self.attention.receive()? {
                let h = map.header();
                if h.width != self.seg || h.height != self.seg {
                    self.reporter.warn(
                        "bad attention map",
                        format_args!("{}x{} px, not {}x{}", h.width, h.height, self.seg, self.seg),
                    );
                    continue;
                }
                let [older, newest] = &mut self.attention_maps;
                *older = newest.replace(map);
                if newest_seq(&self.attention_maps).is_some_and(|s| s >= wanted) {
                    return Ok(());
                }
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(());
            }
            self.attention.wait(Duration::from_nanos(deadline_ns - now));
        }
    }
}

/// The newest of the two kept maps that is not newer than frame `wanted`: its map, or else the
/// latest before it. A newer one is never taken, even when it is there: whether it has come yet
/// is a matter of timing, and a mask must not depend on timing (a replay's first frame, whose
/// predecessor has no map, would otherwise get its own frame's map or none by chance).
fn attention_for(
    maps: &[Option<Received<channels::Attention>>; 2],
    wanted: Option<u64>,
) -> Option<&Received<channels::Attention>> {
    let wanted = wanted?;
    let [older, newest] = maps;
    [newest, older]
        .into_iter()
        .flatten()
        .filter(|m| m.header().trace.seq <= wanted)
        .max_by_key(|m| m.header().trace.seq)
}
