//! `russ-display`: the operator's screen (see `services/display/README.md`).

fn main() -> std::process::ExitCode {
    russ_service::run::<russ_display::service::DisplayService>()
}
