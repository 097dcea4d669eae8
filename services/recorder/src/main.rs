//! `russ-recorder`: records every channel of the running system to one MCAP file (the logic is
//! the library's [`russ_recorder::Recorder`]). Prints a `recorder counters: ...` line every few
//! seconds and when it stops.

mod service;

fn main() -> std::process::ExitCode {
    russ_service::run::<service::RecorderService>()
}
