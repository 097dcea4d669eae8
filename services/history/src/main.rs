//! `russ-history`: gaze heatmaps + fed-back masks -> the estimator's `[2, T, h, w]` windows.
//!
//! Prints a `history counters: ...` line every few seconds and when it stops.

use russ_core::latency::LatencyRecorder;
use russ_core::{Stage, monotonic_ns};
use russ_history::{Stats, WindowAssembler, WindowSizes};
use russ_ipc::{Shape, channels};
use russ_service::Runtime;
use std::process::ExitCode;
use std::time::Duration;

/// How often the counters line is printed, ns.
const STATS_PERIOD_NS: u64 = 10_000_000_000;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("russ-history: {message}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<(), String> {
    let mut rt = Runtime::start("history").map_err(|e| e.to_string())?;
    let sizes = &rt.config.sizes;
    let (frames, side, mask_side) = (
        sizes.history_frames,
        sizes.history_size,
        sizes.segmenter_size,
    );
    let mut assembler = WindowAssembler::new(WindowSizes {
        frames: frames as usize,
        side_px: side as usize,
        mask_side_px: mask_side as usize,
        max_mask_lag_frames: rt.config.history.max_mask_lag_frames,
    })
    .map_err(|e| e.to_string())?;
    let heatmaps = rt
        .ipc
        .subscriber::<channels::GazeHeatmaps>(Shape::image(side, side))
        .map_err(|e| e.to_string())?;
    let masks = rt
        .ipc
        .subscriber::<channels::Masks>(Shape::image(mask_side, mask_side))
        .map_err(|e| e.to_string())?;
    let windows = rt
        .ipc
        .publisher::<channels::HistoryWindows>(Shape::new(&[2, frames, side, side]))
        .map_err(|e| e.to_string())?;
    let mut latency = LatencyRecorder::new(rt.budget_ns());
    let mut warnings = Warnings::default();
    let mut receive_errors = 0u64;
    let mut next_stats_ns = monotonic_ns() + STATS_PERIOD_NS;
    println!("history: windows of 2 x {frames} x {side} x {side}, masks {mask_side} x {mask_side}");
    while rt.running() {
        loop {
            let heatmap = match heatmaps.receive() {
                Ok(Some(heatmap)) => heatmap,
                Ok(None) => break,
                Err(e) => {
                    receive_errors += 1;
                    warnings.warn("heatmap receive", &e);
                    break;
                }
            };
            let received_ns = monotonic_ns();
            // Every mask published before this heatmap arrived counts as available for it.
            take_masks(&masks, &mut assembler, &mut warnings, &mut receive_errors);
            let mut trace = heatmap.header().trace;
            trace.set_received(Stage::History, received_ns);
            let info = match assembler.add_heatmap(trace.seq, heatmap.payload()) {
                Ok(info) => info,
                Err(e) => {
                    warnings.warn("heatmap", &e);
                    continue;
                }
            };
            drop(heatmap);
            let missing = assembler.counters().missing_masks;
            let sent = windows.publish(|header, payload| {
                // The sizes were checked when the assembler and the channel were made.
                if let Err(e) = assembler.write_window(payload) {
                    warnings.warn("window", &e);
                }
                trace.set_done(Stage::History, monotonic_ns());
                header.trace = trace;
                header.frames = frames;
                header.width = side;
                header.height = side;
                header.filled = info.filled as u32;
                header.missing_masks = missing;
            });
            match sent {
                Ok(_) => latency.record_stage(Stage::History, &trace),
                Err(e) => warnings.warn("window publish", &e),
            }
        }
        take_masks(&masks, &mut assembler, &mut warnings, &mut receive_errors);
        if monotonic_ns() >= next_stats_ns {
            println!("{}", Stats(&assembler, receive_errors));
            next_stats_ns = monotonic_ns() + STATS_PERIOD_NS;
        }
        rt.tick(Some(&latency));
        heatmaps.wait(Duration::from_millis(50));
    }
    println!("{}", Stats(&assembler, receive_errors));
    Ok(())
}

/// Stores every queued mask in the assembler.
fn take_masks(
    masks: &russ_ipc::SliceSubscriber<channels::Masks>,
    assembler: &mut WindowAssembler,
    warnings: &mut Warnings,
    receive_errors: &mut u64,
) {
    loop {
        match masks.receive() {
            Ok(Some(mask)) => {
                let seq = mask.header().trace.seq;
                if let Err(e) = assembler.add_mask(seq, mask.payload()) {
                    warnings.warn("mask", &e);
                }
            }
            Ok(None) => return,
            Err(e) => {
                *receive_errors += 1;
                warnings.warn("mask receive", &e);
                return;
            }
        }
    }
}

/// Prints the first problem of each kind at once; the rest only show in the counters line, so a
/// flood of bad input cannot flood the log.
#[derive(Default)]
struct Warnings {
    seen: Vec<&'static str>,
}

impl Warnings {
    fn warn(&mut self, what: &'static str, error: &dyn std::fmt::Display) {
        if !self.seen.contains(&what) {
            self.seen.push(what);
            eprintln!(
                "russ-history: warning: {what}: {error} (further {what} problems are only counted)"
            );
        }
    }
}
