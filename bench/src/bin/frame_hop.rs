//! Cost of one frame hop between two processes over the typed channels.
//!
//! `cargo run --release -p russ-bench --bin frame_hop [-- --frames N --size S]` spawns itself
//! as a publisher process that sends S x S u8 frames (default 256) at 30 Hz, stamping the send
//! time into the header just before `send`, and measures in this process how long after that
//! stamp the frame is in hand, two ways:
//! - `poll`: the subscriber spins on `receive` (pure shared-memory transfer cost);
//! - `wake`: the subscriber sleeps on the channel's event and wakes per frame (what the
//!   services do between frames).

use russ_bench::{Summary, histogram_ns};
use russ_core::monotonic_ns;
use russ_ipc::{Domain, Ipc, Shape, channels};
use std::process::Command;
use std::time::Duration;

fn arg(args: &[String], name: &str, default: u64) -> u64 {
    args.windows(2)
        .find(|w| w[0] == name)
        .and_then(|w| w[1].parse().ok())
        .unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let size = arg(&args, "--size", 256) as u32;
    let frames = arg(&args, "--frames", 300);
    let shape = Shape::image(size, size);
    if args.get(1).map(String::as_str) == Some("publisher") {
        let domain = Domain::new(&args[2]).unwrap();
        let ipc = Ipc::open("frame-hop-pub", &domain).unwrap();
        let publisher = ipc.publisher::<channels::Frames>(shape).unwrap();
        for seq in 0..u64::MAX {
            publisher
                .publish(|h, px| {
                    px[0] = seq as u8;
                    h.trace.seq = seq;
                    h.width = size;
                    h.height = size;
                    h.trace.capture_ns = monotonic_ns();
                })
                .unwrap();
            std::thread::sleep(Duration::from_micros(33_333));
        }
        return;
    }
    let domain_name = format!("bench{}", std::process::id());
    let domain = Domain::new(&domain_name).unwrap();
    let ipc = Ipc::open("frame-hop-sub", &domain).unwrap();
    let subscriber = ipc.subscriber::<channels::Frames>(shape).unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["publisher", &domain_name, "--size", &size.to_string()])
        .spawn()
        .unwrap();
    // Drop the history sample and anything sent before measuring.
    std::thread::sleep(Duration::from_millis(300));
    while subscriber.receive().unwrap().is_some() {}
    for mode in ["poll", "wake"] {
        let mut h = histogram_ns();
        while h.len() < frames {
            if mode == "wake" {
                subscriber.wait(Duration::from_millis(100));
            }
            if let Some(frame) = subscriber.receive().unwrap() {
                let now = monotonic_ns();
                h.saturating_record(now.saturating_sub(frame.header().trace.capture_ns));
            }
        }
        Summary::from_histogram_ns(&h).print(&format!("frame hop {size}x{size} u8 ({mode})"));
    }
    let _ = child.kill();
    let _ = child.wait();
    drop(subscriber);
    drop(ipc);
    domain.remove_leftover_files();
}
