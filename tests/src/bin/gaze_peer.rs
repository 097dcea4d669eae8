//! Test helper for the gaze and history services: publishes inputs with known content and
//! checks outputs, printing one line per event for the test to read.
//!
//! - `gaze_peer frames DOMAIN SIZE PERIOD_MS`: publishes `SIZE x SIZE` frames, seq 0, 1, ...,
//!   captured now, every `PERIOD_MS`; prints `sent SEQ` every 10 frames.
//! - `gaze_peer heatmaps DOMAIN SIDE`: prints `heatmap seq=S n_samples=N n_valid=V silent=B
//!   peak=I max=M` for each gaze heatmap (`I` the index of the largest value, `B` its gaze
//!   silence).
//! - `gaze_peer feed DOMAIN SIDE FRAMES`: acts as gaze service and segmenter: for seq 1, 2, ...
//!   publishes the mask of `seq - 1` (its bits encode `seq - 1`), then the heatmap of `seq`
//!   (value 0 holds `seq`), and waits (up to 200 ms) for the history's window of `seq` before
//!   the next, so no heatmap is lost to a full buffer; prints `fed SEQ` every 10.
//! - `gaze_peer windows DOMAIN SIDE FRAMES`: checks every history window and prints
//!   `window seq=S filled=F gaze_ok=B masks_ok=B mask_zero=K silent=B`: `gaze_ok` when each filled frame
//!   holds its own seq and the unfilled ones are zero, `masks_ok` when each filled mask frame
//!   encodes seq - 1 or is all zero (counted in `mask_zero`) and the unfilled ones are zero.
//! - `gaze_peer drift DOMAIN SIDE FRAMES DX DY [MAPS_UNTIL]`: acts as gaze service and vessel-map service for an
//!   operator who fixates one slowly moving vessel through a tracker that is off by `[DX, DY]`
//!   px: for seq 1, 2, ... publishes the heatmap of `seq` (a Gaussian at the vessel's centre
//!   plus the offset, as far past that gaze as the gaze service's renderer puts its heatmaps),
//!   then the vessel map of `seq` (a disc at the centre; one every frame, up to seq
//!   `MAPS_UNTIL` when given), waits for the window of `seq` and prints `drift seq=S gaze=X,Y
//!   vessel=X,Y`: the centroid of the window's newest gaze frame and where a calibrated
//!   tracker's heatmap of the vessel's centre lies, px.

use russ_core::{Trace, monotonic_ns};
use russ_ipc::{Domain, Ipc, Shape, SlicePublisher, channels};
use russ_vision::heatmap::{GazeHeatmapper, HeatmapParams, PAPER_KERNEL_PX};
use std::time::{Duration, Instant};

/// Mask pixels that carry the bits of a sequence number.
const SEQ_BITS: usize = 64;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let domain = Domain::new(&args[2]).expect("domain");
    let ipc = Ipc::open(&format!("gaze-peer-{}", std::process::id()), &domain).expect("node");
    let number = |i: usize| -> u32 { args[i].parse().expect("numeric argument") };
    match args[1].as_str() {
        "frames" => publish_frames(&ipc, number(3), number(4)),
        "heatmaps" => print_heatmaps(&ipc, number(3)),
        "feed" => feed(&ipc, number(3), number(4)),
        "windows" => check_windows(&ipc, number(3), number(4)),
        "drift" => {
            let offset: Vec<f32> = args[5..7]
                .iter()
                .map(|a| a.parse().expect("offset"))
                .collect();
            let maps_until = args.get(7).map_or(u64::MAX, |a| a.parse().expect("seq"));
            feed_offset_gaze(
                &ipc,
                number(3),
                number(4),
                [offset[0], offset[1]],
                maps_until,
            );
        }
        other => panic!("unknown mode {other}"),
    }
}

fn publish_frames(ipc: &Ipc, size: u32, period_ms: u32) {
    let frames = ipc
        .publisher::<channels::Frames>(Shape::image(size, size))
        .expect("frames");
    for seq in 0u64.. {
        frames
            .publish(|h, _| {
                h.trace = Trace::new(seq, monotonic_ns());
                h.width = size;
                h.height = size;
                h.pixel_spacing_mm = [0.1, 0.1];
            })
            .expect("publish frame");
        if seq % 10 == 0 {
            println!("sent {seq}");
        }
        std::thread::sleep(Duration::from_millis(u64::from(period_ms)));
    }
}

fn print_heatmaps(ipc: &Ipc, side: u32) {
    let heatmaps = ipc
        .subscriber::<channels::GazeHeatmaps>(Shape::image(side, side))
        .expect("heatmaps");
    println!("ready");
    loop {
        while let Some(hm) = heatmaps.receive().expect("receive heatmap") {
            let h = hm.header();
            let (peak, max) = hm
                .payload()
                .iter()
                .enumerate()
                .fold(
                    (0, 0.0f32),
                    |best, (i, &v)| if v > best.1 { (i, v) } else { best },
                );
            println!(
                "heatmap seq={} n_samples={} n_valid={} silent={} peak={peak} max={max}",
                h.trace.seq, h.n_samples, h.n_valid, h.gaze.silent
            );
        }
        heatmaps.wait(Duration::from_millis(50));
    }
}

fn window_shape(side: u32, frames: u32) -> Shape {
    Shape::new(&[2, frames, side, side])
}

fn feed(ipc: &Ipc, side: u32, frames: u32) {
    let heatmaps = ipc
        .publisher::<channels::GazeHeatmaps>(Shape::image(side, side))
        .expect("heatmaps");
    let masks = ipc
        .publisher::<channels::Masks>(Shape::image(side, side))
        .expect("masks");
    let windows = ipc
        .subscriber::<channels::HistoryWindows>(window_shape(side, frames))
        .expect("windows");
    for seq in 1u64.. {
        masks
            .publish(|h, mask| {
                h.trace = Trace::new(seq - 1, monotonic_ns());
                for (bit, px) in mask.iter_mut().take(SEQ_BITS).enumerate() {
                    *px = ((seq - 1) >> bit & 1) as u8;
                }
            })
            .expect("publish mask");
        heatmaps
            .publish(|h, heatmap| {
                h.trace = Trace::new(seq, monotonic_ns());
                h.width = side;
                h.height = side;
                heatmap[0] = seq as f32;
                heatmap[1] = 0.25;
            })
            .expect("publish heatmap");
        let deadline = Instant::now() + Duration::from_millis(200);
        'wait: while Instant::now() < deadline {
            while let Some(w) = windows.receive().expect("receive window") {
                if w.header().trace.seq >= seq {
                    break 'wait;
                }
            }
            windows.wait(Duration::from_millis(20));
        }
        if seq % 10 == 0 {
            println!("fed {seq}");
        }
        std::thread::sleep(Duration::from_millis(3));
    }
}

fn check_windows(ipc: &Ipc, side: u32, frames: u32) {
    let windows = ipc
        .subscriber::<channels::HistoryWindows>(window_shape(side, frames))
        .expect("windows");
    let frame_len = (side * side) as usize;
    let t = frames as usize;
    println!("ready");
    loop {
        while let Some(w) = windows.receive().expect("receive window") {
            let h = *w.header();
            let (gaze, masks) = w.payload().split_at(t * frame_len);
            let filled = h.filled as usize;
            let (mut gaze_ok, mut masks_ok, mut mask_zero) = (true, true, 0);
            for k in 0..t {
                let g = &gaze[k * frame_len..][..frame_len];
                let m = &masks[k * frame_len..][..frame_len];
                let zero = |f: &[f32]| f.iter().all(|&v| v == 0.0);
                if k < t - filled {
                    gaze_ok &= zero(g);
                    masks_ok &= zero(m);
                    continue;
                }
                let Some(seq) = h.trace.seq.checked_sub((t - 1 - k) as u64) else {
                    gaze_ok = false;
                    continue;
                };
                gaze_ok &= g[0] == seq as f32 && g[1] == 0.25;
                if zero(m) {
                    mask_zero += 1;
                } else {
                    let decoded = m[..SEQ_BITS]
                        .iter()
                        .enumerate()
                        .fold(0u64, |acc, (bit, &v)| acc | (u64::from(v > 0.5) << bit));
                    masks_ok &= decoded == seq.wrapping_sub(1);
                }
            }
            println!(
                "window seq={} filled={filled} gaze_ok={} masks_ok={} mask_zero={mask_zero} \
                 silent={}",
                h.trace.seq,
                u8::from(gaze_ok),
                u8::from(masks_ok),
                h.gaze.silent
            );
        }
        windows.wait(Duration::from_millis(50));
    }
}

fn feed_offset_gaze(ipc: &Ipc, side: u32, frames: u32, offset: [f32; 2], maps_until: u64) {
    let heatmaps = ipc
        .publisher::<channels::GazeHeatmaps>(Shape::image(side, side))
        .expect("heatmaps");
    let maps = ipc
        .publisher::<channels::VesselMaps>(Shape::image(side, side))
        .expect("vessel maps");
    let windows = ipc
        .subscriber::<channels::HistoryWindows>(window_shape(side, frames))
        .expect("windows");
    let s = side as usize;
    let frame_len = s * s;
    let shift = renderer_shift_px(side);
    let centre = |seq: u64| [s as f32 * 0.4 + (seq % 200) as f32 * 0.005, s as f32 * 0.5];
    for seq in 1u64.. {
        let c = centre(seq);
        // Where the gaze service's heatmap of a gaze on the vessel's centre lies.
        let seen = [c[0] + shift[0], c[1] + shift[1]];
        heatmaps
            .publish(|h, heatmap| {
                h.trace = Trace::new(seq, monotonic_ns());
                h.width = side;
                h.height = side;
                for (i, v) in heatmap.iter_mut().enumerate() {
                    let dx = (i % s) as f32 + 0.5 - seen[0] - offset[0];
                    let dy = (i / s) as f32 + 0.5 - seen[1] - offset[1];
                    *v = (-(dx * dx + dy * dy) / 2.0).exp();
                }
            })
            .expect("publish heatmap");
        if seq <= maps_until {
            publish_vessel_map(&maps, seq, side, c);
        }
        let deadline = Instant::now() + Duration::from_millis(200);
        'wait: while Instant::now() < deadline {
            while let Some(w) = windows.receive().expect("receive window") {
                if w.header().trace.seq < seq {
                    continue;
                }
                let newest = &w.payload()[(frames as usize - 1) * frame_len..][..frame_len];
                let gaze = centroid(newest, s);
                println!(
                    "drift seq={seq} gaze={:.2},{:.2} vessel={:.2},{:.2}",
                    gaze[0], gaze[1], seen[0], seen[1]
                );
                break 'wait;
            }
            windows.wait(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(3));
    }
}

/// How far past a gaze point the gaze service's heatmap of it lies, px: the centroid of the
/// heatmap of a point at a pixel's centre, rendered as the gaze service renders (the paper's
/// kernel at `side`), less that point.
fn renderer_shift_px(side: u32) -> [f32; 2] {
    let s = side as usize;
    let mut renderer = GazeHeatmapper::new(&HeatmapParams {
        height_px: s,
        width_px: s,
        reference_kernel_px: PAPER_KERNEL_PX,
    })
    .expect("renderer");
    let mut heatmap = vec![0.0; s * s];
    let at = [s as f32 / 2.0 + 0.5; 2];
    renderer.render(&[at], &mut heatmap).expect("render");
    let c = centroid(&heatmap, s);
    [c[0] - at[0], c[1] - at[1]]
}

/// The mass-weighted centroid of a `side x side` heatmap, px (pixel centres at +0.5).
fn centroid(heatmap: &[f32], side: usize) -> [f32; 2] {
    let (mut m, mut x, mut y) = (0.0f32, 0.0f32, 0.0f32);
    for (i, &v) in heatmap.iter().enumerate() {
        m += v;
        x += v * ((i % side) as f32 + 0.5);
        y += v * ((i / side) as f32 + 0.5);
    }
    [x / m, y / m]
}

/// Publishes the vessel map of frame `seq` (one every frame): a disc of radius 1.5 px at `c`.
fn publish_vessel_map(
    maps: &SlicePublisher<channels::VesselMaps>,
    seq: u64,
    side: u32,
    c: [f32; 2],
) {
    let s = side as usize;
    maps.publish(|h, map| {
        h.trace = Trace::new(seq, monotonic_ns());
        h.width = side;
        h.height = side;
        h.every_frames = 1;
        for (i, v) in map.iter_mut().enumerate() {
            let dx = (i % s) as f32 + 0.5 - c[0];
            let dy = (i / s) as f32 + 0.5 - c[1];
            *v = u8::from(dx * dx + dy * dy <= 2.25);
        }
    })
    .expect("publish vessel map");
}
