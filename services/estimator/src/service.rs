//! The estimator as a [`Service`]: each newest history window becomes one attention map; a
//! window that does not fit the config, or that the estimator refuses, is dropped and counted.

use russ_core::latency::LatencyRecorder;
use russ_core::messages::HistoryWindowHeader;
use russ_core::{Stage, monotonic_ns};
use russ_ipc::{ChannelOpenError, Shape, SlicePublisher, SliceSubscriber, channels};
use russ_perception::ModelsConfig;
use russ_perception::estimator::{AttentionEstimator, EstimatorError, EstimatorSizes};
use russ_service::{Context, Reporter, STEP_WAIT, Service, Step};

/// Why the estimator could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
}

pub struct EstimatorService {
    sizes: EstimatorSizes,
    windows: SliceSubscriber<channels::HistoryWindows>,
    attention: SlicePublisher<channels::Attention>,
    estimator: AttentionEstimator,
    latency: LatencyRecorder,
    map: Vec<f32>,
    reporter: Reporter,
}

impl Service for EstimatorService {
    const NAME: &'static str = "estimator";
    type Config = ModelsConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: ModelsConfig) -> Result<Self, ServiceError> {
        let sizes = EstimatorSizes::from_config(&ctx.common.sizes);
        let (frames, side, out_side) = (sizes.frames as u32, sizes.side as u32, sizes.out_side);
        let windows = ctx
            .ipc
            .subscriber::<channels::HistoryWindows>(Shape::new(&[2, frames, side, side]))?;
        let out = out_side as u32;
        let attention = ctx
            .ipc
            .publisher::<channels::Attention>(Shape::image(out, out))?;
        let estimator = AttentionEstimator::from_config(&config.models, &ctx.common.sizes)?;
        tracing::info!(
            "running {} on [2, {frames}, {side}, {side}] windows -> {out}x{out} attention",
            estimator.describe()
        );
        Ok(EstimatorService {
            sizes,
            windows,
            attention,
            estimator,
            latency: LatencyRecorder::new(ctx.budget_ns()),
            map: vec![0.0; out_side * out_side],
            reporter: Reporter::default(),
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        let window = match self.windows.receive_latest() {
            Ok(Some(window)) => window,
            Ok(None) => {
                self.windows.wait(STEP_WAIT);
                return Ok(Step::Continue);
            }
            Err(e) => {
                self.reporter.warn("window dropped", e);
                return Ok(Step::Continue);
            }
        };
        let received_ns = monotonic_ns();
        let header = *window.header();
        if let Err(problem) = check_header(&header, self.sizes) {
            self.reporter.warn("window dropped", problem);
            return Ok(Step::Continue);
        }
        let estimate = match self.estimator.estimate(window.payload(), &mut self.map) {
            Ok(estimate) => estimate,
            Err(e) => {
                self.reporter.warn("window dropped", e);
                return Ok(Step::Continue);
            }
        };
        let mut trace = header.trace;
        trace.set_received(Stage::Estimator, received_ns);
        trace.set_done(Stage::Estimator, monotonic_ns());
        self.latency.record_stage(Stage::Estimator, &trace);
        let out = self.sizes.out_side as u32;
        let map = &self.map;
        let sent = self.attention.publish(|h, payload| {
            h.trace = trace;
            h.width = out;
            h.height = out;
            h.source = estimate.source as u8;
            h.gaze = header.gaze;
            payload.copy_from_slice(map);
        });
        if let Err(e) = sent {
            self.reporter.warn("attention not published", e);
        }
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(&self.latency)
    }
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
