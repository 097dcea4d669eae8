//! `russ-segmenter`: frames and attention maps in, vessel masks with the target and the
//! confidence-map result out (DESIGN.md section 2).
//!
//! Each frame waits at most `models.attention_wait_ms` for the attention map of the same frame
//! (the estimator works on the gaze of that frame, so its map usually arrives a few ms after
//! the frame); past that the newest map it has is used and the mask is marked
//! `stale_attention`, and with none at all an all-zero map (every vessel). The wait never
//! stalls the loop longer than that. Only a matching map's stage stamps are merged into the
//! mask's trace: a stale map's stamps belong to another frame.

use russ_core::latency::LatencyRecorder;
use russ_core::messages::UsFrameHeader;
use russ_core::{Stage, monotonic_ns};
use russ_ipc::{Received, Shape, SliceSubscriber, channels};
use russ_segmenter::Segmenter;
use russ_service::Runtime;
use std::process::ExitCode;
use std::time::Duration;

/// Longest sleep between two checks of the shutdown flag and heartbeats.
const WAIT: Duration = Duration::from_millis(50);
/// Problems (bad frames, stale attention) are reported at most this often, with counts.
const REPORT_PERIOD_NS: u64 = 1_000_000_000;

fn main() -> ExitCode {
    let mut rt = match Runtime::start("segmenter") {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("segmenter: {e}");
            return ExitCode::FAILURE;
        }
    };
    match run(&mut rt) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("segmenter: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What the loop counts, for the rate-limited report.
#[derive(Debug, Default)]
struct Counters {
    masks: u64,
    stale_attention: u64,
    skipped_frames: u64,
    bad_frames: u64,
    bad_attention: u64,
}

fn run(rt: &mut Runtime) -> Result<(), Box<dyn std::error::Error>> {
    let sizes = &rt.config.sizes;
    let (frame_w, frame_h, seg) = (sizes.frame_width, sizes.frame_height, sizes.segmenter_size);
    let frames = rt
        .ipc
        .subscriber::<channels::Frames>(Shape::image(frame_w, frame_h))?;
    let attention = rt
        .ipc
        .subscriber::<channels::Attention>(Shape::image(seg, seg))?;
    let masks = rt
        .ipc
        .publisher::<channels::Masks>(Shape::image(seg, seg))?;
    let mut segmenter = Segmenter::from_config(&rt.config)?;
    let attention_wait_ns = rt.config.models.attention_wait_ms * 1_000_000;
    eprintln!(
        "segmenter: running {} on {frame_w}x{frame_h} frames at {seg}x{seg}, waiting up to {} ms for attention",
        segmenter.describe(),
        rt.config.models.attention_wait_ms
    );

    let mut latency = LatencyRecorder::new(rt.budget_ns());
    let mut newest_attention: Option<Received<channels::Attention>> = None;
    let mut counters = Counters::default();
    let mut last_problem: Option<String> = None;
    let mut next_report_ns = 0u64;
    while rt.running() {
        match newest_frame(&frames, &mut counters) {
            Ok(Some(frame)) => {
                let received_ns = monotonic_ns();
                let header = *frame.header();
                let seq = header.trace.seq;
                if let Err(problem) = check_frame(&header, frame_w, frame_h) {
                    counters.bad_frames += 1;
                    last_problem = Some(problem);
                } else {
                    let deadline_ns = received_ns + attention_wait_ns;
                    if let Err(e) = await_attention(
                        &attention,
                        &mut newest_attention,
                        seq,
                        deadline_ns,
                        seg,
                        &mut counters,
                    ) {
                        last_problem = Some(e);
                    }
                    let fresh = newest_attention
                        .as_ref()
                        .is_some_and(|a| a.header().trace.seq == seq);
                    let mut trace = header.trace;
                    if fresh && let Some(a) = &newest_attention {
                        trace.merge(&a.header().trace);
                    }
                    trace.set_received(Stage::Segmenter, received_ns);
                    let map = newest_attention.as_ref().map(|a| a.payload());
                    let mut outcome = Ok(());
                    let sent = masks.publish(|h, mask| {
                        match segmenter.segment(frame.payload(), header.pixel_spacing_mm, map, mask)
                        {
                            Ok(result) => {
                                trace.set_done(Stage::Segmenter, monotonic_ns());
                                h.target = result.target;
                                h.confidence = result.confidence;
                                h.pixel_spacing_mm = result.mask_spacing_mm;
                            }
                            // The sample still goes out, marked by an empty target and zero
                            // confidence, so consumers see a frame without a usable result.
                            Err(e) => {
                                mask.fill(0);
                                outcome = Err(e.to_string());
                            }
                        }
                        h.trace = trace;
                        h.width = seg;
                        h.height = seg;
                        h.stale_attention = u8::from(!fresh);
                    });
                    match (sent, outcome) {
                        (Ok(_), Ok(())) => {
                            counters.masks += 1;
                            counters.stale_attention += u64::from(!fresh);
                            latency.record_stage(Stage::Segmenter, &trace);
                        }
                        (Err(e), _) => last_problem = Some(e.to_string()),
                        (_, Err(e)) => {
                            counters.bad_frames += 1;
                            last_problem = Some(e);
                        }
                    }
                }
            }
            Ok(None) => {
                frames.wait(WAIT);
            }
            Err(e) => {
                counters.bad_frames += 1;
                last_problem = Some(e.to_string());
            }
        }
        let now = monotonic_ns();
        if now >= next_report_ns && (last_problem.is_some() || counters.stale_attention > 0) {
            eprintln!(
                "segmenter: {} masks, {} with stale attention, {} frames skipped (behind), {} bad frames, {} bad attention maps{}",
                counters.masks,
                counters.stale_attention,
                counters.skipped_frames,
                counters.bad_frames,
                counters.bad_attention,
                last_problem
                    .take()
                    .map_or_else(String::new, |p| format!("; last problem: {p}"))
            );
            next_report_ns = now + REPORT_PERIOD_NS;
        }
        rt.tick(Some(&latency));
    }
    Ok(())
}

/// The newest queued frame; older queued ones are counted as skipped (the segmenter is behind
/// and latency matters more than completeness: the history fills a missing mask with zeros).
fn newest_frame(
    frames: &SliceSubscriber<channels::Frames>,
    counters: &mut Counters,
) -> Result<Option<Received<channels::Frames>>, russ_ipc::ReceiveError> {
    let mut newest = None;
    while let Some(frame) = frames.receive()? {
        if newest.replace(frame).is_some() {
            counters.skipped_frames += 1;
        }
    }
    Ok(newest)
}

/// Receives attention maps into `newest` until one for frame `seq` (or later) is there or
/// `deadline_ns` passes. Maps with the wrong size in their header are dropped and counted.
fn await_attention(
    attention: &SliceSubscriber<channels::Attention>,
    newest: &mut Option<Received<channels::Attention>>,
    seq: u64,
    deadline_ns: u64,
    seg: u32,
    counters: &mut Counters,
) -> Result<(), String> {
    loop {
        while let Some(map) = attention.receive().map_err(|e| e.to_string())? {
            let h = map.header();
            if h.width != seg || h.height != seg {
                counters.bad_attention += 1;
                continue;
            }
            let map_seq = h.trace.seq;
            *newest = Some(map);
            if map_seq >= seq {
                return Ok(());
            }
        }
        let now = monotonic_ns();
        if now >= deadline_ns {
            return Ok(());
        }
        attention.wait(Duration::from_nanos(deadline_ns - now));
    }
}

/// Checks that a frame's header matches the configured frame size.
fn check_frame(header: &UsFrameHeader, width: u32, height: u32) -> Result<(), String> {
    if header.width == width && header.height == height {
        Ok(())
    } else {
        Err(format!(
            "frame {} says {}x{} px, the config {width}x{height} px",
            header.trace.seq, header.width, header.height
        ))
    }
}
