//! Test helper: pipeline stages that stamp known, injected delays into each trace.
//!
//! `stage_peer grab DOMAIN`: publishes 64x64 frames whose trace says the grabber received the
//! frame at capture and finished 2 ms later.
//! `stage_peer seg DOMAIN`: for each frame, stamps the segmenter as receiving 3 ms after the
//! grabber finished and finishing 10 ms after that, and publishes a mask with the trace.
//! The stamps are synthetic (capture time plus fixed offsets) so the test can check the
//! combined figures exactly instead of against a noisy clock.

use russ_core::{Stage, monotonic_ns};
use russ_ipc::{Domain, Ipc, Shape, channels};
use std::time::Duration;

const MS: u64 = 1_000_000;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let domain = Domain::new(&args[2]).expect("domain");
    let ipc = Ipc::open(&format!("stage-peer-{}", std::process::id()), &domain).expect("node");
    let shape = Shape::image(64, 64);
    match args[1].as_str() {
        "grab" => {
            let frames = ipc.publisher::<channels::Frames>(shape).expect("frames");
            for seq in 0.. {
                frames
                    .publish(|h, _| {
                        let capture = monotonic_ns();
                        h.trace = russ_core::Trace::new(seq, capture);
                        h.trace.set_received(Stage::Grabber, capture);
                        h.trace.set_done(Stage::Grabber, capture + 2 * MS);
                        h.width = 64;
                        h.height = 64;
                    })
                    .expect("publish");
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        "seg" => {
            let frames = ipc.subscriber::<channels::Frames>(shape).expect("frames");
            let masks = ipc.publisher::<channels::Masks>(shape).expect("masks");
            loop {
                while let Some(frame) = frames.receive().expect("receive") {
                    let mut trace = frame.header().trace;
                    let received = trace.stamp(Stage::Grabber).done_ns + 3 * MS;
                    trace.set_received(Stage::Segmenter, received);
                    trace.set_done(Stage::Segmenter, received + 10 * MS);
                    masks
                        .publish(|h, _| {
                            h.trace = trace;
                            h.width = 64;
                            h.height = 64;
                        })
                        .expect("publish");
                }
                frames.wait(Duration::from_millis(50));
            }
        }
        other => panic!("unknown mode {other}"),
    }
}
