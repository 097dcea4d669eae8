//! Test helper: the neighbours of the estimator and the segmenter.
//!
//! `model_peer frames DOMAIN [attention|bad-size]`: every 100 ms renders the next frame of the
//! default simulated sweep (256x256), publishes it and, with `attention`, a 128x128 attention
//! map of the same seq: a 16x16 box of ones on the first visible vessel (the truth); with
//! `bad-size`, every third frame's header (seq divisible by 3) says it is 128 px wide.
//! Prints one line per received mask:
//! `mask seq=S found=F cx=X cy=Y area=A stale=T conf=C truth_cx=X truth_cy=Y`
//! (centroids in 128x128 mask pixels; the truth is the boxed vessel's), and one per received
//! vessel map: `vessel-map seq=S set=N vessels=V covered=K`, where K of the frame's V visible
//! vessels have their centroid on a set pixel of the map.
//!
//! `model_peer windows DOMAIN`: every 100 ms publishes a [2, 64, 64, 64] history window whose
//! masks hold two vessels (discs at x = 20 and x = 44 px, y = 32 px) and whose gaze rests on
//! the right one. Prints one line per received attention map:
//! `attention seq=S source=N w=W h=H peak_x=X peak_y=Y min=A max=B`.

use russ_core::{Stage, Trace, monotonic_ns};
use russ_ipc::{Domain, Ipc, Shape, channels};
use russ_sim::{FrameTruth, Phantom, PhantomParams, ProbeParams, RenderParams, RenderScratch};
use russ_sim::{Sweep, SweepParams, render};
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_millis(100);
const SEG: usize = 128;
const HIST: usize = 64;
const FRAMES: usize = 64;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let domain = Domain::new(&args[2]).expect("domain");
    let ipc = Ipc::open(&format!("model-peer-{}", std::process::id()), &domain).expect("node");
    match args[1].as_str() {
        "frames" => frames(
            &ipc,
            args.get(3).is_some_and(|a| a == "attention"),
            args.get(3).is_some_and(|a| a == "bad-size"),
        ),
        "windows" => windows(&ipc),
        other => panic!("unknown mode {other}"),
    }
}

fn frames(ipc: &Ipc, with_attention: bool, bad_sizes: bool) {
    let probe = ProbeParams::default();
    let (w, h) = (probe.width_px, probe.height_px);
    let frames = ipc
        .publisher::<channels::Frames>(Shape::image(w as u32, h as u32))
        .expect("frames");
    let attention = ipc
        .publisher::<channels::Attention>(Shape::image(SEG as u32, SEG as u32))
        .expect("attention");
    let masks = ipc
        .subscriber::<channels::Masks>(Shape::image(SEG as u32, SEG as u32))
        .expect("masks");
    let vessel_maps = ipc
        .subscriber::<channels::VesselMaps>(Shape::image(SEG as u32, SEG as u32))
        .expect("vessel maps");
    let phantom = Phantom::new(&PhantomParams::default()).expect("phantom");
    let sweep = Sweep::new(&SweepParams::default(), &phantom).expect("sweep");
    let mut scratch = RenderScratch::new(&probe, &RenderParams::default()).expect("scratch");
    let mut truth = FrameTruth::new(&probe);
    let mut image = vec![0u8; w * h];
    let spacing = [
        (probe.aperture_mm / w as f64) as f32,
        (probe.depth_mm / h as f64) as f32,
    ];
    // Truth centroid per seq, in mask pixels, for the printed lines.
    const TRUTHS: usize = 1024;
    let mut truths = vec![[f32::NAN; 2]; TRUTHS];
    // Every visible vessel's centroid per seq, mask pixels.
    let mut all_truths: Vec<Vec<[f32; 2]>> = vec![Vec::new(); TRUTHS];
    for seq in 0u64.. {
        let t_s = (seq as f64 * 0.1) % sweep.duration_s();
        let pose = sweep.pose_at(&phantom, t_s);
        render(&phantom, &pose, &mut image, &mut truth, &mut scratch).expect("render");
        let scale = SEG as f64 / w as f64;
        let target = truth.vessels().first().map(|v| {
            [
                (v.centroid_px[0] * scale) as f32,
                (v.centroid_px[1] * scale) as f32,
            ]
        });
        truths[seq as usize % TRUTHS] = target.unwrap_or([f32::NAN; 2]);
        all_truths[seq as usize % TRUTHS] = truth
            .vessels()
            .iter()
            .map(|v| {
                [
                    (v.centroid_px[0] * scale) as f32,
                    (v.centroid_px[1] * scale) as f32,
                ]
            })
            .collect();
        let capture = monotonic_ns();
        frames
            .publish(|header, pixels| {
                header.trace = Trace::new(seq, capture);
                header.trace.set_received(Stage::Grabber, capture);
                header.trace.set_done(Stage::Grabber, monotonic_ns());
                header.width = if bad_sizes && seq % 3 == 0 {
                    w as u32 / 2
                } else {
                    w as u32
                };
                header.height = h as u32;
                header.pixel_spacing_mm = spacing;
                pixels.copy_from_slice(&image);
            })
            .expect("publish frame");
        if with_attention {
            attention
                .publish(|header, map| {
                    header.trace = Trace::new(seq, capture);
                    header.trace.set_received(Stage::Estimator, capture);
                    header.trace.set_done(Stage::Estimator, monotonic_ns());
                    header.width = SEG as u32;
                    header.height = SEG as u32;
                    header.source = 1;
                    if let Some([cx, cy]) = target {
                        fill_box(map, SEG, cx, cy, 8.0);
                    }
                })
                .expect("publish attention");
        }
        let until = Instant::now() + PERIOD;
        while Instant::now() < until {
            while let Some(mask) = masks.receive().expect("receive mask") {
                let m = mask.header();
                let [tx, ty] = truths[m.trace.seq as usize % TRUTHS];
                println!(
                    "mask seq={} found={} cx={:.2} cy={:.2} area={} stale={} conf={:.4} truth_cx={tx:.2} truth_cy={ty:.2} set={}",
                    m.trace.seq,
                    m.target.found,
                    m.target.centroid_px[0],
                    m.target.centroid_px[1],
                    m.target.area_px,
                    m.stale_attention,
                    m.confidence.mean_confidence,
                    mask.payload().iter().filter(|&&v| v != 0).count(),
                );
            }
            while let Some(map) = vessel_maps.receive().expect("receive vessel map") {
                let seq = map.header().trace.seq;
                let vessels = &all_truths[seq as usize % TRUTHS];
                let on_map = |[x, y]: [f32; 2]| map.payload()[y as usize * SEG + x as usize] != 0;
                println!(
                    "vessel-map seq={seq} set={} vessels={} covered={}",
                    map.payload().iter().filter(|&&v| v != 0).count(),
                    vessels.len(),
                    vessels.iter().filter(|&&c| on_map(c)).count(),
                );
            }
            masks.wait(Duration::from_millis(10));
        }
    }
}

/// Sets a `2 half x 2 half` box centred at `(cx, cy)` to one.
fn fill_box(map: &mut [f32], side: usize, cx: f32, cy: f32, half: f32) {
    for (i, v) in map.iter_mut().enumerate() {
        let (x, y) = ((i % side) as f32 + 0.5, (i / side) as f32 + 0.5);
        if (x - cx).abs() <= half && (y - cy).abs() <= half {
            *v = 1.0;
        }
    }
}

fn windows(ipc: &Ipc) {
    let windows = ipc
        .publisher::<channels::HistoryWindows>(Shape::new(&[
            2,
            FRAMES as u32,
            HIST as u32,
            HIST as u32,
        ]))
        .expect("windows");
    let attention = ipc
        .subscriber::<channels::Attention>(Shape::image(SEG as u32, SEG as u32))
        .expect("attention");
    let n = HIST * HIST;
    for seq in 0u64.. {
        let capture = monotonic_ns();
        windows
            .publish(|header, payload| {
                header.trace = Trace::new(seq, capture);
                header.trace.set_done(Stage::History, monotonic_ns());
                header.frames = FRAMES as u32;
                header.width = HIST as u32;
                header.height = HIST as u32;
                header.filled = FRAMES as u32;
                let (gaze, mask) = payload.split_at_mut(FRAMES * n);
                for t in 0..FRAMES {
                    disc(&mut mask[t * n..][..n], 20.0, 32.0, 5.0);
                    disc(&mut mask[t * n..][..n], 44.0, 32.0, 5.0);
                    disc(&mut gaze[t * n..][..n], 45.0, 31.0, 6.0);
                }
            })
            .expect("publish window");
        let until = Instant::now() + PERIOD;
        while Instant::now() < until {
            while let Some(map) = attention.receive().expect("receive attention") {
                let h = map.header();
                let values = map.payload();
                let (peak, _) = values
                    .iter()
                    .enumerate()
                    .fold((0, f32::MIN), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
                let (lo, hi) = values
                    .iter()
                    .fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
                println!(
                    "attention seq={} source={} w={} h={} peak_x={} peak_y={} min={lo} max={hi}",
                    h.trace.seq,
                    h.source,
                    h.width,
                    h.height,
                    peak % h.width as usize,
                    peak / h.width as usize,
                );
            }
            attention.wait(Duration::from_millis(10));
        }
    }
}

/// Sets a disc of radius `r` at `(cx, cy)` of one `HIST x HIST` frame to one.
fn disc(frame: &mut [f32], cx: f32, cy: f32, r: f32) {
    for (i, v) in frame.iter_mut().enumerate() {
        let (x, y) = ((i % HIST) as f32 + 0.5, (i / HIST) as f32 + 0.5);
        if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
            *v = 1.0;
        }
    }
}
