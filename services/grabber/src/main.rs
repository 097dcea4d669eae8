//! `russ-grabber`: publishes B-mode frames from the configured source (see the library docs).

use russ_service::Runtime;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut rt = match Runtime::start("grabber") {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("russ-grabber: {e}");
            return ExitCode::from(2);
        }
    };
    match russ_grabber::run(&mut rt) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("russ-grabber: {e}");
            ExitCode::FAILURE
        }
    }
}
