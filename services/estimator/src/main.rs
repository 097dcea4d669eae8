//! `russ-estimator`: history windows in, attention heatmaps out (DESIGN.md section 2).

use russ_core::latency::LatencyRecorder;
use russ_core::messages::HistoryWindowHeader;
use russ_core::{Stage, monotonic_ns};
use russ_estimator::{AttentionEstimator, EstimatorSizes};
use russ_ipc::{Shape, channels};
use russ_service::Runtime;
use std::process::ExitCode;
use std::time::Duration;

/// Longest sleep between two checks of the shutdown flag and heartbeats.
const WAIT: Duration = Duration::from_millis(50);
/// Bad windows are reported at most this often (with the count since the last report).
const REPORT_PERIOD_NS: u64 = 1_000_000_000;

fn main() -> ExitCode {
    let mut rt = match Runtime::start("estimator") {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("estimator: {e}");
            return ExitCode::FAILURE;
        }
    };
    match run(&mut rt) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("estimator: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(rt: &mut Runtime) -> Result<(), Box<dyn std::error::Error>> {
    let sizes = EstimatorSizes::from_config(&rt.config);
    let window_shape = Shape::new(&[2, sizes.frames as u32, sizes.side as u32, sizes.side as u32]);
    let out_side = sizes.out_side as u32;
    let windows = rt
        .ipc
        .subscriber::<channels::HistoryWindows>(window_shape)?;
    let attention = rt
        .ipc
        .publisher::<channels::Attention>(Shape::image(out_side, out_side))?;
    let mut estimator = AttentionEstimator::from_config(&rt.config)?;
    eprintln!(
        "estimator: running {} on [2, {}, {}, {}] windows -> {out_side}x{out_side} attention",
        estimator.describe(),
        sizes.frames,
        sizes.side,
        sizes.side
    );

    let mut latency = LatencyRecorder::new(rt.budget_ns());
    let mut map = vec![0.0f32; sizes.out_side * sizes.out_side];
    let mut bad_windows = 0u64;
    let mut next_report_ns = 0u64;
    while rt.running() {
        let problem = match windows.receive_latest() {
            Ok(Some(window)) => {
                let received_ns = monotonic_ns();
                let header = *window.header();
                match check_header(&header, sizes) {
                    Err(problem) => Some(problem),
                    Ok(()) => match estimator.estimate(window.payload(), &mut map) {
                        Err(e) => Some(e.to_string()),
                        Ok(estimate) => {
                            let mut trace = header.trace;
                            trace.set_received(Stage::Estimator, received_ns);
                            trace.set_done(Stage::Estimator, monotonic_ns());
                            latency.record_stage(Stage::Estimator, &trace);
                            attention
                                .publish(|h, out| {
                                    h.trace = trace;
                                    h.width = out_side;
                                    h.height = out_side;
                                    h.source = estimate.source as u8;
                                    out.copy_from_slice(&map);
                                })
                                .err()
                                .map(|e| e.to_string())
                        }
                    },
                }
            }
            Ok(None) => {
                windows.wait(WAIT);
                None
            }
            Err(e) => Some(e.to_string()),
        };
        if let Some(problem) = problem {
            bad_windows += 1;
            let now = monotonic_ns();
            if now >= next_report_ns {
                eprintln!("estimator: window dropped ({bad_windows} so far): {problem}");
                next_report_ns = now + REPORT_PERIOD_NS;
            }
        }
        rt.tick(Some(&latency));
    }
    Ok(())
}

/// Checks that a window's header describes the configured shape.
fn check_header(header: &HistoryWindowHeader, sizes: EstimatorSizes) -> Result<(), String> {
    let expected = (sizes.frames, sizes.side, sizes.side);
    let got = (
        header.frames as usize,
        header.height as usize,
        header.width as usize,
    );
    if got == expected {
        Ok(())
    } else {
        Err(format!(
            "header says {} frames of {}x{} px, the config {} frames of {}x{} px",
            got.0, got.2, got.1, expected.0, expected.2, expected.1
        ))
    }
}
