//! Test helper: publishes or subscribes full-size frames over the real typed channels.
//!
//! `ipc_peer pub DOMAIN WIDTH HEIGHT FIRST_SEQ` publishes frames every 5 ms, pixel `i` of frame
//! `seq` being `(seq + i) % 251`, and prints `sent SEQ` every 20 frames.
//! `ipc_peer sub DOMAIN WIDTH HEIGHT` prints `got SEQ` for every frame whose pixels are right
//! and `bad SEQ` otherwise.
//! `ipc_peer wrong-type DOMAIN` opens the frame channel with another header type.
//! Exits with status 2 and the error on stderr when a channel cannot be opened.

use russ_core::messages::{GazeHeatmapHeader, UsFrameHeader};
use russ_ipc::{Capacity, Domain, Ipc, Shape, SliceChannel, channels};
use std::time::Duration;

fn pattern(seq: u64, i: usize) -> u8 {
    ((seq as usize + i) % 251) as u8
}

/// The frame channel's name with the wrong header type: what a stale binary would open.
struct FramesWithWrongHeader;
impl SliceChannel for FramesWithWrongHeader {
    const NAME: &'static str = channels::Frames::NAME;
    type Header = GazeHeatmapHeader;
    type Elem = u8;
    const CAPACITY: Capacity = channels::Frames::CAPACITY;
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let domain = Domain::new(&args[2]).expect("domain");
    let ipc = Ipc::open(&format!("ipc-peer-{}", std::process::id()), &domain).expect("node");
    let dims = |i: usize| args[i].parse::<u32>().expect("number");
    let fail = |e: &dyn std::fmt::Display| -> ! {
        eprintln!("{e}");
        std::process::exit(2)
    };
    match args[1].as_str() {
        "pub" => {
            let (w, h, mut seq) = (dims(3), dims(4), args[5].parse::<u64>().unwrap());
            let publisher = ipc
                .publisher::<channels::Frames>(Shape::image(w, h))
                .unwrap_or_else(|e| fail(&e));
            loop {
                publisher
                    .publish(|header: &mut UsFrameHeader, pixels| {
                        header.trace.seq = seq;
                        header.width = w;
                        header.height = h;
                        for (i, p) in pixels.iter_mut().enumerate() {
                            *p = pattern(seq, i);
                        }
                    })
                    .unwrap_or_else(|e| fail(&e));
                if seq % 20 == 0 {
                    println!("sent {seq}");
                }
                seq += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        "sub" => {
            let (w, h) = (dims(3), dims(4));
            let subscriber = ipc
                .subscriber::<channels::Frames>(Shape::image(w, h))
                .unwrap_or_else(|e| fail(&e));
            println!("ready");
            loop {
                while let Some(frame) = subscriber.receive().unwrap_or_else(|e| fail(&e)) {
                    let seq = frame.header().trace.seq;
                    let ok = frame
                        .payload()
                        .iter()
                        .enumerate()
                        .all(|(i, &p)| p == pattern(seq, i));
                    println!("{} {seq}", if ok { "got" } else { "bad" });
                }
                subscriber.wait(Duration::from_millis(50));
            }
        }
        "wrong-type" => {
            ipc.subscriber::<FramesWithWrongHeader>(Shape::image(256, 256))
                .unwrap_or_else(|e| fail(&e));
            println!("opened");
        }
        other => fail(&format!("unknown mode {other}")),
    }
}
