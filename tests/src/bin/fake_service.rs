//! Test helper: a service that behaves well or badly on request, for supervisor tests.
//!
//! `fake_service MODE AFTER_MS` runs as the service named by `$RUSS_SERVICE` with the config
//! in `$RUSS_CONFIG`, sending heartbeats, and after `AFTER_MS`:
//! - `healthy`: keeps going until SIGTERM, then exits 0;
//! - `crash`: exits with status 3;
//! - `hang`: stops sending heartbeats and sleeps (still answering SIGTERM);
//! - `starve`: sends no heartbeat from `AFTER_MS` to twice `AFTER_MS`, then beats again, as a
//!   process at a high nice value does while the others take every core;
//! - `slow-start`: sends its first heartbeat only after `AFTER_MS` (a long model load), then
//!   keeps going as `healthy`;
//! - `stall`: keeps sending heartbeats, but its work-loop count stops growing (a dead worker
//!   thread behind a live main thread);
//! - `ignore-term`: keeps beating but never stops on SIGTERM (only SIGKILL ends it).

use russ_config::Common;
use russ_service::{Context, default_config_path};
use std::time::{Duration, Instant};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args[1].clone();
    let after = Duration::from_millis(args[2].parse().expect("AFTER_MS"));
    let name: &'static str = std::env::var("RUSS_SERVICE").expect("RUSS_SERVICE").leak();
    let (mut rt, _) = Context::open::<Common>(name, default_config_path()).unwrap_or_else(|e| {
        eprintln!("{name}: {e}");
        std::process::exit(2)
    });
    if mode == "slow-start" {
        std::thread::sleep(after);
    }
    let t0 = Instant::now();
    let mut work = 0u64;
    loop {
        let late = t0.elapsed() >= after;
        let silent = match mode.as_str() {
            "hang" => late,
            "starve" => late && t0.elapsed() < 2 * after,
            _ => false,
        };
        if !(mode == "stall" && late) {
            work += 1;
        }
        match mode.as_str() {
            "crash" if late => std::process::exit(3),
            _ if silent => {
                if !rt.running() {
                    return;
                }
            }
            "ignore-term" => rt.tick(None, Some(work)),
            _ => {
                if !rt.running() {
                    return;
                }
                rt.tick(None, Some(work));
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
