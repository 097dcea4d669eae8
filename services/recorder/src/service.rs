//! The recorder as a [`Service`]: a new recording per start, in `[recorder] dir`.

use russ_config::RecorderSection;
use russ_ipc::Shape;
use russ_recorder::{RecordedSizes, Recorder, RecorderError, recording_file_name};
use russ_service::{Context, Service, Step};
use std::path::PathBuf;
use std::time::Duration;

russ_service::sections! {
    /// The sections the recorder reads.
    pub struct RecorderConfig {
        recorder: RecorderSection,
    }
}

/// Why the recorder could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Recorder(#[from] RecorderError),
    #[error("cannot read the config {path} to keep it in the recording: {source}")]
    Config {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot create the recording folder {path}: {source}")]
    Folder {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// How long a step sleeps when nothing was queued: far shorter than the time the shortest
/// buffer takes to fill (4 frames at 30 Hz, 128 robot states at 1 kHz).
const IDLE_SLEEP: Duration = Duration::from_millis(2);

pub struct RecorderService {
    recorder: Option<Recorder>,
}

impl Service for RecorderService {
    const NAME: &'static str = "recorder";
    type Config = RecorderConfig;
    type Error = ServiceError;

    fn open(ctx: &mut Context, config: RecorderConfig) -> Result<Self, ServiceError> {
        let dir = if config.recorder.dir.is_empty() {
            PathBuf::from(&ctx.common.system.run_dir).join(ctx.domain.name())
        } else {
            PathBuf::from(&config.recorder.dir)
        };
        std::fs::create_dir_all(&dir).map_err(|source| ServiceError::Folder {
            path: dir.clone(),
            source,
        })?;
        let path = dir.join(recording_file_name());
        let s = &ctx.common.sizes;
        let sizes = RecordedSizes {
            frame: Shape::image(s.frame_width, s.frame_height),
            heatmap: Shape::image(s.history_size, s.history_size),
            mask: Shape::image(s.segmenter_size, s.segmenter_size),
        };
        let config_toml =
            std::fs::read_to_string(&ctx.config_path).map_err(|source| ServiceError::Config {
                path: ctx.config_path.clone(),
                source,
            })?;
        let live = config.recorder.live_address();
        let recorder = Recorder::open(&ctx.ipc, sizes, &config_toml, &path, live)?;
        tracing::info!("recording to {}", path.display());
        Ok(RecorderService {
            recorder: Some(recorder),
        })
    }

    fn step(&mut self, _ctx: &mut Context) -> Result<Step, ServiceError> {
        if let Some(recorder) = &mut self.recorder
            && recorder.step() == 0
        {
            std::thread::sleep(IDLE_SLEEP);
        }
        Ok(Step::Continue)
    }

    fn counters(&self) -> Option<String> {
        self.recorder.as_ref().map(|r| r.counts().to_string())
    }

    fn stop(mut self, _ctx: &mut Context) -> Result<(), ServiceError> {
        if let Some(recorder) = self.recorder.take() {
            let path = recorder.path().to_path_buf();
            let counts = recorder.close()?;
            println!("{counts}");
            tracing::info!("recording finished: {}", path.display());
        }
        Ok(())
    }
}
