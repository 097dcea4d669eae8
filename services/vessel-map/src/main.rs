//! `russ-vessel-map`: frames in, maps of every vessel out, for the history's gaze drift
//! correction (`docs/ARCHITECTURE.md`, Gaze drift correction; the logic is
//! `russ_perception::segmenter` with no attention).

mod service;

fn main() -> std::process::ExitCode {
    russ_service::run::<service::VesselMapService>()
}
