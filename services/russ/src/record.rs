//! `russ record --out FILE`: records a running system on its own, with the recorder service's
//! code, until SIGINT/SIGTERM or `--seconds`; `--live ADDR` also serves it over the Foxglove
//! WebSocket protocol.

use russ_ipc::{Domain, Ipc, Shape};
use russ_recorder::{RecordedSizes, Recorder};
use russ_system::SystemConfig;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Records `domain`'s channels to `out`, with the config at `config_path` (which `cfg` was
/// loaded from) as the recording's metadata; returns the closing counters line.
pub fn run(
    cfg: &SystemConfig,
    config_path: &Path,
    domain: &Domain,
    out: &Path,
    seconds: Option<f64>,
    live: Option<std::net::SocketAddr>,
) -> Result<String, crate::CliError> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| format!("cannot install signal handlers: {e}"))?;
    }
    let ipc = Ipc::open(&format!("russ-record-{}", std::process::id()), domain)?;
    let s = &cfg.sizes;
    let sizes = RecordedSizes {
        frame: Shape::image(s.frame_width, s.frame_height),
        heatmap: Shape::image(s.history_size, s.history_size),
        mask: Shape::image(s.segmenter_size, s.segmenter_size),
    };
    let config_toml = std::fs::read_to_string(config_path)
        .map_err(|e| format!("cannot read {}: {e}", config_path.display()))?;
    let mut recorder = Recorder::open(&ipc, sizes, &config_toml, out, live)?;
    eprintln!(
        "russ record: recording domain {} to {} until {}",
        domain.name(),
        out.display(),
        seconds.map_or("SIGINT".to_string(), |s| format!("{s} s or SIGINT"))
    );
    let end = seconds.map(|s| Instant::now() + Duration::from_secs_f64(s));
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
        if recorder.step() == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    Ok(recorder.close()?.to_string())
}
