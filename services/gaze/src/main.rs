//! `russ-gaze`: tracker samples -> `channels::GazeSamples`, and one raw gaze heatmap per frame
//! on `channels::GazeHeatmaps` (see `services/gaze/README.md`).
//!
//! Prints a `gaze counters: ...` line every few seconds and when it stops.

use russ_config::GazeSource;
use russ_core::latency::LatencyRecorder;
use russ_core::messages::GazeSample;
use russ_core::{Stage, monotonic_ns};
use russ_gaze::{FrameGeometry, GazeIngest, GazePoint};
use russ_gaze_service::{
    GazeStats, HeatmapBuilder, RateLimitedWarning, ReplayInput, SimInput, UdpInput,
};
use russ_ipc::{Shape, SliceSubscriber, ValuePublisher, channels};
use russ_service::Runtime;
use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

/// How often the counters line is printed, ns.
const STATS_PERIOD_NS: u64 = 10_000_000_000;
/// Shortest time between two warnings about bad input, ns.
const WARNING_PERIOD_NS: u64 = 1_000_000_000;
/// How long a simulated frame waits for its truth, which the grabber sends right after it.
const TRUTH_WAIT: Duration = Duration::from_millis(10);

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("russ-gaze: {message}");
            ExitCode::from(2)
        }
    }
}

/// The configured source with what it needs.
enum Input {
    Sim {
        sim: Box<SimInput>,
        truths: Box<SliceSubscriber<channels::SimTruth>>,
    },
    Udp(Box<UdpInput>),
    Replay(Box<ReplayInput>),
}

fn now_i64() -> i64 {
    i64::try_from(monotonic_ns()).unwrap_or(i64::MAX)
}

fn run() -> Result<(), String> {
    let mut rt = Runtime::start("gaze").map_err(|e| e.to_string())?;
    let sizes = rt.config.sizes.clone();
    let gaze = rt.config.gaze.clone();
    let frame_shape = Shape::image(sizes.frame_width, sizes.frame_height);
    let side = sizes.history_size;
    let max_interval_ns = (gaze.max_interval_ms * 1e6) as i64;
    // Gaze is mapped onto the frame's pixel grid (what `GazeSample` carries) and scaled to the
    // heatmap's when a frame's heatmap is rendered.
    let mut ingest = GazeIngest::new(
        &gaze.ingest,
        sizes.frame_width as usize,
        sizes.frame_height as usize,
    )
    .map_err(|e| e.to_string())?;
    let mut builder = HeatmapBuilder::new(
        [sizes.frame_width, sizes.frame_height],
        side as usize,
        gaze.reference_kernel_px,
        max_interval_ns,
    )
    .map_err(|e| e.to_string())?;
    let frames = rt
        .ipc
        .subscriber::<channels::Frames>(frame_shape)
        .map_err(|e| e.to_string())?;
    let heatmaps = rt
        .ipc
        .publisher::<channels::GazeHeatmaps>(Shape::image(side, side))
        .map_err(|e| e.to_string())?;
    let samples = rt
        .ipc
        .value_publisher::<channels::GazeSamples>()
        .map_err(|e| e.to_string())?;
    let mut input = match gaze.source {
        GazeSource::Sim => Input::Sim {
            sim: Box::new(SimInput::new(&gaze.operator).map_err(|e| e.to_string())?),
            truths: Box::new(
                rt.ipc
                    .subscriber::<channels::SimTruth>(frame_shape)
                    .map_err(|e| e.to_string())?,
            ),
        },
        GazeSource::Udp => {
            // Validated by the config.
            let addr: SocketAddr = gaze.udp_bind.parse().map_err(|e| format!("{e}"))?;
            let udp = UdpInput::bind(addr).map_err(|e| e.to_string())?;
            let bound = udp.local_addr().map_err(|e| e.to_string())?;
            println!("gaze: listening for gaze datagrams v1 on udp {bound}");
            Input::Udp(Box::new(udp))
        }
        GazeSource::Replay => {
            let replay = ReplayInput::open(&gaze.replay_file).map_err(|e| e.to_string())?;
            println!("gaze: replaying {}", gaze.replay_file);
            Input::Replay(Box::new(replay))
        }
    };
    println!(
        "gaze: source {:?}, frames {}x{}, heatmaps {side}x{side}",
        gaze.source, sizes.frame_width, sizes.frame_height
    );

    let mut latency = LatencyRecorder::new(rt.budget_ns());
    let mut stats = GazeStats::default();
    let mut warning = RateLimitedWarning::new(WARNING_PERIOD_NS);
    let mut warn = |message: &dyn std::fmt::Display| {
        if let Some(line) = warning.admit(monotonic_ns(), message) {
            eprintln!("russ-gaze: warning: {line}");
        }
    };
    let mut points: Vec<GazePoint> = Vec::with_capacity(russ_gaze_service::heatmap::PENDING_POINTS);
    let mut intended: Option<u8> = None;
    let mut replay_done_reported = false;
    let mut next_stats_ns = monotonic_ns() + STATS_PERIOD_NS;
    let mut seen_at_last_frame = 0;

    while rt.running() {
        if let Input::Udp(udp) = &mut input {
            udp.poll(&mut ingest, now_i64, &mut points, |p| warn(&p));
            stats.socket_errors = udp.socket_errors;
        }
        forward(&mut points, &mut builder, &samples, &mut stats, &mut warn);
        loop {
            let frame = match frames.receive() {
                Ok(Some(frame)) => frame,
                Ok(None) => break,
                Err(e) => {
                    stats.channel_errors += 1;
                    warn(&e);
                    break;
                }
            };
            let received_ns = monotonic_ns();
            let header = *frame.header();
            drop(frame);
            let capture_ns = i64::try_from(header.trace.capture_ns).unwrap_or(i64::MAX);
            match &mut input {
                Input::Udp(udp) => {
                    udp.poll(&mut ingest, now_i64, &mut points, |p| warn(&p));
                    stats.socket_errors = udp.socket_errors;
                }
                Input::Replay(replay) => {
                    replay.play_until(capture_ns, &mut ingest, &mut points, |path, e| {
                        warn(&format_args!("{path}: {e}"))
                    });
                    stats.replay_bad_lines = replay.bad_lines;
                    if replay.finished() && !replay_done_reported {
                        println!("gaze: replay finished; heatmaps are empty from now on");
                        replay_done_reported = true;
                    }
                }
                Input::Sim { sim, truths } => {
                    if !take_truth(sim, truths, header.trace.seq, &mut stats, &mut warn) {
                        stats.truth_late += 1;
                    }
                    let geometry = FrameGeometry {
                        size_px: [header.width as f32, header.height as f32],
                        spacing_mm: header.pixel_spacing_mm,
                    };
                    let truth = sim.step(
                        capture_ns,
                        geometry,
                        max_interval_ns,
                        &mut ingest,
                        &mut points,
                    );
                    if let Some(truth) = truth
                        && intended != Some(truth.intended_vessel)
                    {
                        intended = Some(truth.intended_vessel);
                        println!(
                            "gaze: operator intends vessel {} from frame {} (visible: {})",
                            truth.intended_vessel, header.trace.seq, truth.intended_visible
                        );
                    }
                }
            }
            forward(&mut points, &mut builder, &samples, &mut stats, &mut warn);
            let seen = ingest.counters().samples_seen();
            let samples_in_frame = seen - seen_at_last_frame;
            seen_at_last_frame = seen;
            let mut trace = header.trace;
            trace.set_received(Stage::Gaze, received_ns);
            let mut rendered = None;
            let sent = heatmaps.publish(|h, payload| {
                let made = builder.render_frame(capture_ns, payload);
                trace.set_done(Stage::Gaze, monotonic_ns());
                h.trace = trace;
                h.width = side;
                h.height = side;
                h.n_samples = u32::try_from(samples_in_frame).unwrap_or(u32::MAX);
                if let Ok(made) = &made {
                    h.n_valid = made.on_map as u32;
                }
                rendered = Some(made);
            });
            match rendered {
                Some(Ok(made)) if made.on_map > 0 => stats.heatmaps_with_gaze += 1,
                // The payload length is the channel's shape, which the builder was made for.
                Some(Err(e)) => warn(&e),
                _ => {}
            }
            match sent {
                Ok(_) => {
                    stats.heatmaps += 1;
                    latency.record_stage(Stage::Gaze, &trace);
                }
                Err(e) => {
                    stats.channel_errors += 1;
                    warn(&e);
                }
            }
        }
        stats.ingest = ingest.counters();
        stats.binning = builder.binning_counters();
        if monotonic_ns() >= next_stats_ns {
            println!("{stats}");
            next_stats_ns = monotonic_ns() + STATS_PERIOD_NS;
        }
        rt.tick(Some(&latency));
        frames.wait(Duration::from_millis(50));
    }
    println!("{stats}");
    Ok(())
}

/// Hands the new gaze points to the heatmap builder and publishes each as a `GazeSample`.
fn forward(
    points: &mut Vec<GazePoint>,
    builder: &mut HeatmapBuilder,
    samples: &ValuePublisher<channels::GazeSamples>,
    stats: &mut GazeStats,
    warn: &mut impl FnMut(&dyn std::fmt::Display),
) {
    for point in points.drain(..) {
        builder.add_point(point);
        let sample = GazeSample {
            t_ns: u64::try_from(point.host_ns).unwrap_or(0),
            x_px: point.pixel_xy[0],
            y_px: point.pixel_xy[1],
            valid: 1,
        };
        if let Err(e) = samples.send(sample) {
            stats.channel_errors += 1;
            warn(&e);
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
    warn: &mut impl FnMut(&dyn std::fmt::Display),
) -> bool {
    for attempt in 0..2 {
        match truths.receive_latest() {
            Ok(Some(truth)) => sim.set_truth(truth.header()),
            Ok(None) => {}
            Err(e) => {
                stats.channel_errors += 1;
                warn(&e);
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
