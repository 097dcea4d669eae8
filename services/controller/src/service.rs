//! The controller as a [`Service`]: the 1 kHz thread ([`RtLoop`]) owns the socket and the
//! control cycle; the stepping thread is the telemetry thread ([`TelemetryThread`]), which never
//! shares the real-time core. Heartbeats carry the 1 kHz loop's cycle count.

use crate::Telemetry;
use crate::rt_loop::{LoopShared, RtLoop, RtLoopOpenError};
use crate::scan_record::ScanRecorder;
use crate::telemetry::TelemetryThread;
use crossbeam_channel::Receiver;
use russ_core::latency::LatencyRecorder;
use russ_core::messages::ScanRequest;
use russ_core::monotonic_ns;
use russ_ipc::ChannelOpenError;
use russ_robot::config::RobotSection;
use russ_service::realtime::RealtimeRefused;
use russ_service::{Context, Service, Step, keep_off_cpu, pin_current_thread};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

russ_service::sections! {
    /// The sections the controller reads.
    pub struct ControllerConfig {
        robot: RobotSection,
    }
}

/// Why the controller could not start.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error(transparent)]
    Open(#[from] RtLoopOpenError),
    #[error(transparent)]
    Realtime(#[from] RealtimeRefused),
    #[error("cannot start the 1 kHz thread: {0}")]
    Spawn(std::io::Error),
    #[error("the 1 kHz thread ended during start-up")]
    LoopDied,
}

pub struct ControllerService {
    shared: Arc<LoopShared>,
    telemetry: TelemetryThread,
    rx: Receiver<Telemetry>,
    rt_thread: Option<JoinHandle<()>>,
}

impl Service for ControllerService {
    const NAME: &'static str = "controller";
    type Config = ControllerConfig;
    type Error = ControllerError;

    fn open(ctx: &mut Context, config: ControllerConfig) -> Result<Self, ControllerError> {
        let robot = config.robot;
        let request = if robot.controller.autostart_scan {
            ScanRequest::START
        } else {
            ScanRequest::NONE
        };
        let shared = Arc::new(LoopShared::new(ctx.shutdown_flag(), request));
        let recorder = ScanRecorder::new(
            std::path::Path::new(&ctx.common.system.run_dir),
            ctx.domain.name(),
        );
        let resumable = match recorder.read() {
            Ok(Some(record)) if record.interrupted() => {
                tracing::info!(
                    "found a scan interrupted in phase {} at {:.1} mm ({}): `russ scan resume` \
                     goes on from there, from the probe's measured pose",
                    record.phase,
                    record.scanned_m * 1e3,
                    recorder.path().display()
                );
                Some(record.scanned_m)
            }
            Ok(_) => None,
            Err(e) => {
                tracing::warn!("no scan to resume: {e}");
                None
            }
        };
        let telemetry = TelemetryThread::open(
            &ctx.ipc,
            &ctx.common,
            &robot,
            recorder,
            resumable.is_some(),
            monotonic_ns(),
        )?;
        let (tx, rx) = crossbeam_channel::bounded(robot.controller.telemetry_queue_len);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let cpu = ctx.cpu();
        let loop_shared = Arc::clone(&shared);
        let rt_thread = std::thread::Builder::new()
            .name("fri-1khz".into())
            .spawn(move || {
                let opened = RtLoop::open(&robot)
                    .map_err(ControllerError::from)
                    .and_then(|mut rt_loop| {
                        rt_loop.set_resumable(resumable);
                        if let Some(cpu) = cpu {
                            pin_current_thread("1 kHz thread", cpu);
                        }
                        let mode = rt_loop.enter_realtime()?;
                        Ok((format!("{}; {mode}", rt_loop.describe()), rt_loop))
                    });
                match opened {
                    Ok((line, mut rt_loop)) => {
                        let _ = ready_tx.send(Ok(line));
                        let end = rt_loop.run(&loop_shared, &tx);
                        tracing::info!("{end}");
                    }
                    Err(e) => drop(ready_tx.send(Err(e))),
                }
            })
            .map_err(ControllerError::Spawn)?;
        match ready_rx.recv() {
            Ok(Ok(line)) => tracing::info!("{line}"),
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(ControllerError::LoopDied),
        }
        if let Some(cpu) = cpu {
            keep_off_cpu("telemetry thread", cpu);
        }
        Ok(ControllerService {
            shared,
            telemetry,
            rx,
            rt_thread: Some(rt_thread),
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ControllerError> {
        self.telemetry.step(&self.shared, &self.rx, monotonic_ns());
        self.telemetry.wait(Duration::from_millis(1));
        Ok(Step::Continue)
    }

    fn latency(&self) -> Option<&LatencyRecorder> {
        Some(self.telemetry.latency())
    }

    fn progress(&self) -> Option<u64> {
        Some(self.shared.cycles.load(Ordering::Relaxed))
    }

    fn stop(mut self, _ctx: &mut Context) -> Result<(), ControllerError> {
        self.shared.shutdown.store(true, Ordering::Relaxed);
        if let Some(thread) = self.rt_thread.take() {
            let _ = thread.join();
        }
        self.telemetry.drain(&self.rx);
        println!("{}", self.telemetry.summary(&self.shared, monotonic_ns()));
        Ok(())
    }
}
