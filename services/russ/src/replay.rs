//! `russ replay FILE`: a recording's frames and gaze samples fed back through the grabber and
//! the gaze service (their `recording` sources), the perception chain run on them with the
//! recorded config, and the new outputs recorded beside the old (`docs/ARCHITECTURE.md`, replay).
//!
//! The replay runs in lockstep (a frame goes out once the one before it has its mask and its
//! map), and every mask has one defined attention map and every window one defined mask, so
//! two replays of one recording make the same masks bit for bit. The recording's own masks are
//! the same wherever its live run was not behind: a frame the live segmenter skipped, or a map
//! or mask that came after its wait, made that run's masks differ from there on.

use crate::experiment::{System, set_toml_key, toml_string};
use russ_config::PlaybackSpeed;
use russ_ipc::{Domain, Ipc, Shape, channels};
use russ_recorder::playback::{Playback, RecordedMask};
use russ_system::SystemConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A recording of russ-recorder (`russ demo`, `russ up`, `russ record`).
    pub recording: PathBuf,
    /// `1`: frames at their recorded pace; `max`: each as soon as the one before is done.
    #[arg(long, default_value = "1", value_parser = parse_speed)]
    pub speed: PlaybackSpeed,
    /// Where the replay's config, log and recording go (default: beside the recording,
    /// `<name>-replay/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Give up when a frame's mask has not come for this long, s.
    #[arg(long, default_value_t = 30.0)]
    pub stall_seconds: f64,
}

fn parse_speed(s: &str) -> Result<PlaybackSpeed, String> {
    match s {
        "1" => Ok(PlaybackSpeed::Realtime),
        "max" => Ok(PlaybackSpeed::Max),
        _ => Err(format!("{s:?}: the speed is 1 or max")),
    }
}

/// The services a replay runs: the perception chain and the recorder (no robot).
const REPLAY_SERVICES: [&str; 7] = [
    "grabber",
    "gaze",
    "history",
    "estimator",
    "segmenter",
    "vessel-map",
    "recorder",
];

/// How a replay's masks compare with the recording's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MaskComparison {
    /// Frames with a mask in both.
    pub compared: usize,
    pub identical: usize,
    /// The first frame whose masks differ.
    pub first_difference: Option<u64>,
}

impl std::fmt::Display for MaskComparison {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} masks identical to the recording's",
            self.identical, self.compared
        )?;
        if let Some(seq) = self.first_difference {
            write!(f, " (the first that differs: frame {seq})")?;
        }
        Ok(())
    }
}

/// Compares masks frame by frame (the last mask of a frame number wins in each).
pub fn compare_masks(recorded: &[RecordedMask], replayed: &[RecordedMask]) -> MaskComparison {
    let by_seq = |masks: &[RecordedMask]| -> BTreeMap<u64, Vec<u8>> {
        masks
            .iter()
            .map(|m| (m.result.seq, m.pixels.clone()))
            .collect()
    };
    let (a, b) = (by_seq(recorded), by_seq(replayed));
    let mut comparison = MaskComparison {
        compared: 0,
        identical: 0,
        first_difference: None,
    };
    for (seq, mask) in &a {
        let Some(other) = b.get(seq) else { continue };
        comparison.compared += 1;
        if mask == other {
            comparison.identical += 1;
        } else if comparison.first_difference.is_none() {
            comparison.first_difference = Some(*seq);
        }
    }
    comparison
}

/// What a replay made.
#[derive(Debug)]
pub struct Replayed {
    pub recording: PathBuf,
    pub frames: usize,
    pub masks: MaskComparison,
}

/// The replay's config: the recorded one, its frame and gaze sources switched to the
/// recording, the robot left out, the recording going to `out`. The waits for a frame's map
/// and mask are raised to their limits: in lockstep they end when the map or mask is there, and
/// only a host stalled for longer would otherwise change a mask.
fn replay_config(
    recorded: &str,
    recording: &Path,
    speed: PlaybackSpeed,
    out: &Path,
) -> Result<PathBuf, crate::CliError> {
    let file = toml_string(&recording.display().to_string());
    let speed = match speed {
        PlaybackSpeed::Realtime => "\"realtime\"",
        PlaybackSpeed::Max => "\"max\"",
    };
    let mut text = recorded.to_string();
    for (table, key, value) in [
        ("grabber", "source", "\"recording\""),
        ("grabber.recording", "file", file.as_str()),
        ("grabber.recording", "speed", speed),
        ("gaze", "source", "\"recording\""),
        ("gaze", "recording_file", file.as_str()),
        ("models", "attention_wait_ms", "100"),
        ("history", "mask_wait_ms", "100"),
        ("history.drift_correction", "map_wait_ms", "100"),
        ("services.robot-sim", "enabled", "false"),
        ("services.controller", "enabled", "false"),
        ("recorder", "dir", &toml_string(&out.display().to_string())),
    ] {
        text = set_toml_key(&text, table, key, value);
    }
    let path = out.join("config.toml");
    let config = SystemConfig::parse(&text, &path)?;
    if let Some(extra) = config
        .services
        .iter()
        .find(|(name, spec)| spec.enabled && !REPLAY_SERVICES.contains(&name.as_str()))
    {
        return Err(format!(
            "the recorded config runs service {:?}, which a replay cannot run beside the \
             recording's sources",
            extra.0
        )
        .into());
    }
    std::fs::write(&path, &text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

pub fn run(args: &ReplayArgs) -> Result<Replayed, crate::CliError> {
    let recording = std::fs::canonicalize(&args.recording)
        .map_err(|e| format!("{}: {e}", args.recording.display()))?;
    let (original, recorded_config) = Playback::read(&recording)?;
    let out = args.out.clone().unwrap_or_else(|| {
        let stem = recording.file_stem().unwrap_or_default().to_string_lossy();
        recording.with_file_name(format!("{stem}-replay"))
    });
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let out = std::fs::canonicalize(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let config_path = replay_config(&recorded_config, &recording, args.speed, &out)?;
    let config = SystemConfig::load(&config_path)?;
    let domain = Domain::new(&format!("{}-replay", config.system.domain))?;
    let last_seq = original.frames.last().map_or(0, |f| f.info.seq);
    let frames = original.frames.len();
    println!(
        "russ replay: {frames} frames of {} (log: {})",
        recording.display(),
        out.join("system.log").display()
    );
    let russ = std::env::current_exe().map_err(|e| format!("the russ binary: {e}"))?;
    let mut system = System::start(
        &russ,
        &config_path,
        domain.name(),
        &out.join("system.log"),
        true,
    )?;
    let ipc = Ipc::open(&format!("russ-replay-{}", std::process::id()), &domain)?;
    let seg = config.sizes.segmenter_size;
    let masks = ipc.subscriber::<channels::Masks>(Shape::image(seg, seg))?;
    let stall = Duration::from_secs_f64(args.stall_seconds);
    let mut newest_mask = Instant::now();
    let outcome = loop {
        if let Some(status) = system.exited() {
            break Err(format!("the system stopped by itself ({status})"));
        }
        let mut done = false;
        while let Some(mask) = masks.receive()? {
            newest_mask = Instant::now();
            done |= mask.header().trace.seq == last_seq;
        }
        if done {
            break Ok(());
        }
        if newest_mask.elapsed() > stall {
            break Err(format!(
                "no mask for {} s before the recording's last frame ({last_seq})",
                args.stall_seconds
            ));
        }
        masks.wait(Duration::from_millis(50));
    };
    drop((masks, ipc));
    system.stop();
    outcome.map_err(|e| format!("{e}; see {}", out.join("system.log").display()))?;
    let new_recording = crate::demo::newest_recording(&out)
        .ok_or_else(|| format!("the replay left no recording in {}", out.display()))?;
    let (replayed, _) = Playback::read(&new_recording)?;
    Ok(Replayed {
        recording: new_recording,
        frames,
        masks: compare_masks(&original.masks, &replayed.masks),
    })
}
