//! The operator display as a real process on a real X server (Xvfb): what its window shows
//! against the channels it shows, the layout it publishes against where the window really is,
//! the gaze mapping through that layout, and the pipeline without it.
//!
//! The checks are the test's own reading of the picture: the heatmap overlay blends grey
//! towards pure red, so `r - g` of a pixel is 255 times the overlay's weight there; the
//! followed vessel's contour is pure green. Both are compared with the heatmap and mask of the
//! frame numbers the snapshot names, placed by the published layout.

use russ_core::messages::{
    DisplayGeometry, GazeHeatmapHeader, RobotState, ScanRequest, VesselMaskHeader,
};
use russ_core::monotonic_ns;
use russ_gaze::{TrackerSample, datagram};
use russ_ipc::{Domain, Ipc, Shape, ValueSubscriber, channels};
use russ_tests::{
    Peer, XServer, bin, display_on, free_udp_port, sim_config, supervisor_status as status,
    unique_domain,
};
use std::collections::{BTreeMap, VecDeque};
use std::net::UdpSocket;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const FRAME: u32 = 256;
const SEG: u32 = 128;
const SIDE: u32 = 64;

/// The newest layout, waiting up to `timeout` for one that `pred` accepts.
fn layout_where(
    layouts: &ValueSubscriber<channels::DisplayGeometries>,
    newest: &mut Option<DisplayGeometry>,
    timeout: Duration,
    what: &str,
    pred: impl Fn(&DisplayGeometry) -> bool,
) -> DisplayGeometry {
    let deadline = Instant::now() + timeout;
    loop {
        while let Some(g) = layouts.receive().unwrap() {
            *newest = Some(g);
        }
        if let Some(g) = newest.filter(|g| pred(g)) {
            return g;
        }
        assert!(
            Instant::now() < deadline,
            "no display layout {what} within {timeout:?} (newest: {newest:?})"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A decoded snapshot.
struct Snapshot {
    width: u32,
    rgb: Vec<u8>,
    texts: BTreeMap<String, String>,
}

impl Snapshot {
    fn read(path: &Path) -> Snapshot {
        let file = std::fs::File::open(path).unwrap();
        let mut reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .unwrap();
        let texts = reader
            .info()
            .uncompressed_latin1_text
            .iter()
            .map(|t| (t.keyword.clone(), t.text.clone()))
            .collect();
        let width = reader.info().width;
        let mut rgb = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut rgb).unwrap();
        Snapshot { width, rgb, texts }
    }

    fn px(&self, x: u32, y: u32) -> [i32; 3] {
        let i = ((y * self.width + x) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]].map(i32::from)
    }

    fn seq(&self, key: &str) -> Option<u64> {
        self.texts.get(key)?.parse().ok()
    }
}

/// The image's rectangle in the window, `[left, top, width, height]`, by the layout.
fn image_in_window(g: &DisplayGeometry) -> [f64; 4] {
    [
        f64::from(g.image_px[0]) - f64::from(g.window_px[0]),
        f64::from(g.image_px[1]) - f64::from(g.window_px[1]),
        f64::from(g.image_px[2]),
        f64::from(g.image_px[3]),
    ]
}

/// The 8-connected component of `mask` (`SEG x SEG`) whose centroid is nearest `target`.
fn target_component(mask: &[u8], target: [f32; 2]) -> Vec<bool> {
    let n = SEG as usize;
    let mut label = vec![0usize; n * n];
    let mut best: Option<(f32, usize)> = None;
    let mut next = 0;
    for start in 0..n * n {
        if mask[start] == 0 || label[start] != 0 {
            continue;
        }
        next += 1;
        let (mut sum, mut count) = ([0f32; 2], 0f32);
        let mut queue = VecDeque::from([start]);
        label[start] = next;
        while let Some(i) = queue.pop_front() {
            let (x, y) = ((i % n) as i64, (i / n) as i64);
            sum[0] += x as f32 + 0.5;
            sum[1] += y as f32 + 0.5;
            count += 1.0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx < 0 || yy < 0 || xx >= n as i64 || yy >= n as i64 {
                        continue;
                    }
                    let j = yy as usize * n + xx as usize;
                    if mask[j] != 0 && label[j] == 0 {
                        label[j] = next;
                        queue.push_back(j);
                    }
                }
            }
        }
        let d = (sum[0] / count - target[0]).powi(2) + (sum[1] / count - target[1]).powi(2);
        if best.is_none_or(|(b, _)| d < b) {
            best = Some((d, next));
        }
    }
    let chosen = best.expect("the mask has a component").1;
    label.iter().map(|&l| l == chosen).collect()
}

#[test]
fn the_display_shows_the_pipeline_with_the_mask_contour_and_the_heatmap_where_its_layout_says() {
    let x = XServer::start();
    let domain = unique_domain("display");
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path(), &domain, &[]);
    display_on(&config);
    let mut cmd = Command::new(bin("russ"));
    cmd.args(["up", "--config"])
        .arg(&config)
        .args(["--only", "grabber,gaze,history,estimator,segmenter,display"])
        .env("DISPLAY", &x.display)
        .env_remove("RUSS_DOMAIN");
    let _up = Peer::spawn(cmd);
    let ipc = Ipc::open("display-test", &Domain::new(&domain).unwrap()).unwrap();
    let layouts = ipc
        .value_subscriber::<channels::DisplayGeometries>()
        .unwrap();
    let heatmaps = ipc
        .subscriber::<channels::GazeHeatmaps>(Shape::image(SIDE, SIDE))
        .unwrap();
    let masks = ipc
        .subscriber::<channels::Masks>(Shape::image(SEG, SEG))
        .unwrap();
    let mut heat_by_seq: BTreeMap<u64, (GazeHeatmapHeader, Vec<f32>)> = BTreeMap::new();
    let mut mask_by_seq: BTreeMap<u64, (VesselMaskHeader, Vec<u8>)> = BTreeMap::new();
    let drain = |heat: &mut BTreeMap<u64, (GazeHeatmapHeader, Vec<f32>)>,
                 mask: &mut BTreeMap<u64, (VesselMaskHeader, Vec<u8>)>| {
        while let Some(h) = heatmaps.receive().unwrap() {
            heat.insert(h.header().trace.seq, (*h.header(), h.payload().to_vec()));
        }
        while let Some(m) = masks.receive().unwrap() {
            mask.insert(m.header().trace.seq, (*m.header(), m.payload().to_vec()));
        }
        while heat.len() > 300 {
            heat.pop_first();
        }
        while mask.len() > 300 {
            mask.pop_first();
        }
    };
    let mut newest = None;
    let layout = layout_where(
        &layouts,
        &mut newest,
        Duration::from_secs(90),
        "with an image",
        |g| g.image_px[2] > 0.0,
    );

    let shot = dir.path().join("shot.png");
    let deadline = Instant::now() + Duration::from_secs(120);
    let (snapshot, heat, mask) = loop {
        assert!(
            Instant::now() < deadline,
            "no snapshot with gaze and a target"
        );
        for _ in 0..20 {
            drain(&mut heat_by_seq, &mut mask_by_seq);
            std::thread::sleep(Duration::from_millis(10));
        }
        let out = Command::new(bin("russ"))
            .args(["display", "--config"])
            .arg(&config)
            .arg("--snapshot")
            .arg(&shot)
            .env_remove("RUSS_DOMAIN")
            .output()
            .unwrap();
        if !out.status.success() {
            continue;
        }
        drain(&mut heat_by_seq, &mut mask_by_seq);
        let snapshot = Snapshot::read(&shot);
        let heat = snapshot
            .seq("russ.heatmap_seq")
            .and_then(|s| heat_by_seq.get(&s))
            .filter(|(h, _)| h.n_valid > 0)
            .cloned();
        let mask = snapshot
            .seq("russ.mask_seq")
            .and_then(|s| mask_by_seq.get(&s))
            .filter(|(m, _)| m.target.found != 0)
            .cloned();
        if let (Some(heat), Some(mask)) = (heat, mask) {
            break (snapshot, heat, mask);
        }
    };
    // The layout may have changed since (the first frame's pixel spacing): the newest one.
    let layout = layout_where(&layouts, &mut newest, Duration::from_secs(1), "", |_| true)
        .max_by_revision(layout);
    let [left, top, iw, ih] = image_in_window(&layout);
    let to_window = |fx: f64, fy: f64| {
        [
            left + fx * iw / f64::from(FRAME),
            top + fy * ih / f64::from(FRAME),
        ]
    };

    // The heatmap: the centroid of r - g over the image against the centroid of the heatmap
    // placed by the layout, both over the pixels the overlay may colour (g == b: neither a
    // contour nor the gaze cross).
    let (heat_header, values) = &heat;
    assert_eq!(heat_header.width, SIDE);
    let (mut seen, mut expected) = ([0f64; 3], [0f64; 3]);
    for y in top.ceil() as u32..(top + ih) as u32 {
        for x in left.ceil() as u32..(left + iw) as u32 {
            let [r, g, b] = snapshot.px(x, y);
            if g != b {
                continue;
            }
            let (cx, cy) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            let w = f64::from(r - g).max(0.0);
            seen = [seen[0] + w * cx, seen[1] + w * cy, seen[2] + w];
            let hx = ((cx - left) / iw * f64::from(SIDE)) as usize;
            let hy = ((cy - top) / ih * f64::from(SIDE)) as usize;
            let v = f64::from(values[hy.min(63) * SIDE as usize + hx.min(63)]);
            expected = [expected[0] + v * cx, expected[1] + v * cy, expected[2] + v];
        }
    }
    assert!(seen[2] > 0.0 && expected[2] > 0.0, "no heatmap drawn");
    let seen_c = [seen[0] / seen[2], seen[1] / seen[2]];
    let expected_c = [expected[0] / expected[2], expected[1] / expected[2]];
    let heat_error = (seen_c[0] - expected_c[0]).hypot(seen_c[1] - expected_c[1]);
    println!("heatmap centroid: drawn {seen_c:?}, by the layout {expected_c:?}");
    assert!(
        heat_error <= 2.0,
        "heatmap {heat_error:.2} px off its layout place"
    );

    // The followed vessel's contour: every green pixel within 2 px of the component's edges
    // placed by the layout, and the edges covered.
    let (mask_header, pixels) = &mask;
    let component = target_component(pixels, mask_header.target.centroid_px);
    let n = SEG as i64;
    let inside =
        |x: i64, y: i64| x >= 0 && y >= 0 && x < n && y < n && component[(y * n + x) as usize];
    let mut edges: Vec<([f64; 2], [f64; 2])> = Vec::new();
    let scale = f64::from(FRAME) / f64::from(SEG);
    for y in 0..n {
        for x in 0..n {
            if !inside(x, y) {
                continue;
            }
            let (x0, y0, x1, y1) = (x as f64, y as f64, x as f64 + 1.0, y as f64 + 1.0);
            for (dx, dy, a, b) in [
                (-1, 0, [x0, y0], [x0, y1]),
                (1, 0, [x1, y0], [x1, y1]),
                (0, -1, [x0, y0], [x1, y0]),
                (0, 1, [x0, y1], [x1, y1]),
            ] {
                if !inside(x + dx, y + dy) {
                    edges.push((
                        to_window(a[0] * scale, a[1] * scale),
                        to_window(b[0] * scale, b[1] * scale),
                    ));
                }
            }
        }
    }
    let distance = |p: [f64; 2]| {
        edges
            .iter()
            .map(|(a, b)| {
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy))
                    .clamp(0.0, 1.0);
                (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
            })
            .fold(f64::INFINITY, f64::min)
    };
    let green = |p: [i32; 3]| p == [0, 255, 0];
    let mut worst: f64 = 0.0;
    let mut greens = 0;
    for y in top.ceil() as u32..(top + ih) as u32 {
        for x in left.ceil() as u32..(left + iw) as u32 {
            if green(snapshot.px(x, y)) {
                greens += 1;
                worst = worst.max(distance([f64::from(x) + 0.5, f64::from(y) + 0.5]));
            }
        }
    }
    assert!(greens > 0, "no followed contour drawn");
    assert!(
        worst <= 2.0 + 1e-6,
        "a contour pixel {worst:.2} px off the mask's edge"
    );
    let covered = edges
        .iter()
        .filter(|(a, b)| {
            let m = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            (-2..=2).any(|dy: i64| {
                (-2..=2).any(|dx: i64| {
                    let (x, y) = (m[0] as i64 + dx, m[1] as i64 + dy);
                    x >= 0 && y >= 0 && green(snapshot.px(x as u32, y as u32))
                })
            })
        })
        .count();
    println!(
        "contour: {greens} px, worst {worst:.2} px off; {covered} of {} edges covered",
        edges.len()
    );
    assert!(
        covered * 10 >= edges.len() * 9,
        "only {covered} of {} mask edges have the contour within 2 px",
        edges.len()
    );
    Domain::new(&domain).unwrap().remove_leftover_files();
}

trait Newer {
    fn max_by_revision(self, other: Self) -> Self;
}

impl Newer for DisplayGeometry {
    fn max_by_revision(self, other: Self) -> Self {
        if self.revision >= other.revision {
            self
        } else {
            other
        }
    }
}

/// A tracker on loopback: every sample gets the host clock as its own.
struct Tracker {
    socket: UdpSocket,
    target: String,
    sequence: u32,
}

impl Tracker {
    fn send(&mut self, xy: [f32; 2]) {
        let mut bytes = Vec::new();
        let sample = TrackerSample::gaze(monotonic_ns() as i64, xy);
        datagram::encode(self.sequence, &[sample], &mut bytes).unwrap();
        self.sequence += 1;
        self.socket.send_to(&bytes, &self.target).unwrap();
    }
}

#[test]
fn moving_or_resizing_the_window_republishes_its_layout_gaze_on_a_pixel_maps_back_to_it_and_keys_request_scans()
 {
    let x = XServer::start();
    let domain = unique_domain("displaymap");
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let config = dir.path().join("system.toml");
    std::fs::write(
        &config,
        format!("[gaze]\nsource = \"udp\"\nudp_bind = \"127.0.0.1:{port}\"\n"),
    )
    .unwrap();
    let service = |name: &str| {
        let mut cmd = Command::new(bin(name));
        cmd.env("RUSS_CONFIG", &config)
            .env("RUSS_DOMAIN", &domain)
            .env("DISPLAY", &x.display);
        Peer::spawn(cmd)
    };
    let _display = service("russ-display");
    let gaze = service("russ-gaze");
    let ipc = Ipc::open("display-map-test", &Domain::new(&domain).unwrap()).unwrap();
    let layouts = ipc
        .value_subscriber::<channels::DisplayGeometries>()
        .unwrap();
    let samples = ipc.value_subscriber::<channels::GazeSamples>().unwrap();
    let mut tracker = Tracker {
        socket: UdpSocket::bind("127.0.0.1:0").unwrap(),
        target: format!("127.0.0.1:{port}"),
        sequence: 0,
    };
    let wait = Duration::from_secs(30);
    let mut newest = None;
    let mut worst: f64 = 0.0;
    // Looks at frame pixel `pixel` through the layout `g` (the tracker calibrated on the whole
    // monitor) and returns where the gaze service put the sample.
    let mut round_trip = |g: &DisplayGeometry, pixel: [f64; 2]| {
        gaze.expect_line(wait, "the layout taken", |l| {
            l.contains(&format!("display's layout {} ", g.revision))
        });
        let screen = [
            f64::from(g.image_px[0]) + pixel[0] * f64::from(g.image_px[2]) / f64::from(FRAME),
            f64::from(g.image_px[1]) + pixel[1] * f64::from(g.image_px[3]) / f64::from(FRAME),
        ];
        let tracker_xy = [
            (screen[0] / f64::from(g.monitor_px[0])) as f32,
            (screen[1] / f64::from(g.monitor_px[1])) as f32,
        ];
        while samples.receive().unwrap().is_some() {}
        let deadline = Instant::now() + wait;
        loop {
            tracker.send(tracker_xy);
            std::thread::sleep(Duration::from_millis(20));
            if let Some(s) = samples.receive().unwrap() {
                let error = (f64::from(s.x_px) - pixel[0]).hypot(f64::from(s.y_px) - pixel[1]);
                println!(
                    "layout {}: pixel {pixel:?} -> screen {screen:?} -> pixel [{}, {}], {error:.4} px",
                    g.revision, s.x_px, s.y_px
                );
                worst = worst.max(error);
                assert!(error <= 1.0, "round trip {error} px off");
                return;
            }
            assert!(Instant::now() < deadline, "no gaze sample came back");
        }
    };

    let first = layout_where(&layouts, &mut newest, wait, "at all", |g| g.revision >= 1);
    assert_eq!(first.frame_px, [FRAME, FRAME]);
    assert_eq!(&first.window_px[..2], &[40, 40], "the configured position");
    round_trip(&first, [100.5, 60.25]);

    let id = x.xdotool(&["search", "--name", &domain]);
    let id = id.lines().next().expect("the display's window").to_string();
    x.xdotool(&["windowmove", &id, "700", "150"]);
    let moved = layout_where(&layouts, &mut newest, wait, "at 700,150", |g| {
        g.window_px[..2] == [700, 150]
    });
    assert!(moved.revision > first.revision);
    assert_eq!(
        moved.image_px[2], first.image_px[2],
        "a move keeps the size"
    );
    assert_eq!(moved.image_px[0] - first.image_px[0], 660.0);
    round_trip(&moved, [200.0, 30.75]);

    x.xdotool(&["windowsize", &id, "600", "900"]);
    let resized = layout_where(&layouts, &mut newest, wait, "600 x 900", |g| {
        g.window_px[2..] == [600, 900]
    });
    assert!(resized.image_px[2] < first.image_px[2], "{resized:?}");
    round_trip(&resized, [12.5, 240.5]);
    println!("gaze mapping round trip: worst {worst:.6} px");

    // The operator's keys: S asks the controller to start the scan, X to stop it.
    let requests = ipc.value_subscriber::<channels::ScanRequests>().unwrap();
    x.xdotool(&["windowfocus", "--sync", &id]);
    for (key, kind) in [("s", ScanRequest::START), ("x", ScanRequest::STOP)] {
        let deadline = Instant::now() + wait;
        let sent = loop {
            // Held for a while, as a finger does: the window reads the keys' state each time it
            // handles its events, so a press and release in between would go unseen.
            x.xdotool(&["keydown", key]);
            std::thread::sleep(Duration::from_millis(100));
            x.xdotool(&["keyup", key]);
            if let Some(request) = requests.receive_latest().unwrap() {
                break request;
            }
            assert!(Instant::now() < deadline, "no scan request for key {key}");
        };
        assert_eq!(sent.kind, kind, "key {key}");
    }
    Domain::new(&domain).unwrap().remove_leftover_files();
}

fn running_pids(path: &Path) -> BTreeMap<String, u32> {
    status(path)
        .into_iter()
        .filter(|(_, s)| s["state"] == "running")
        .filter_map(|(name, s)| Some((name, s["pid"].as_u64()? as u32)))
        .collect()
}

#[test]
fn killing_the_display_leaves_every_other_service_and_the_scan_running() {
    let x = XServer::start();
    let domain = unique_domain("displaykill");
    let dir = tempfile::tempdir().unwrap();
    let config = russ_tests::short_scan_config(dir.path(), &domain, 0.3);
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("autostart_scan = false", "autostart_scan = true");
    std::fs::write(&config, text).unwrap();
    display_on(&config);
    let status_path = dir.path().join(&domain).join("status.json");
    let mut cmd = Command::new(bin("russ"));
    cmd.args(["up", "--config"])
        .arg(&config)
        .env("DISPLAY", &x.display)
        .env_remove("RUSS_DOMAIN");
    let _up = Peer::spawn(cmd);
    let ipc = Ipc::open("display-kill-test", &Domain::new(&domain).unwrap()).unwrap();
    let states = ipc.value_subscriber::<channels::RobotStates>().unwrap();
    let layouts = ipc
        .value_subscriber::<channels::DisplayGeometries>()
        .unwrap();
    let newest_state = || -> Option<RobotState> { states.receive_latest().unwrap() };
    let scanning = |s: &RobotState| {
        russ_robot::control::ScanPhase::from_code(s.scan_state)
            == Some(russ_robot::control::ScanPhase::Scan)
    };
    let deadline = Instant::now() + Duration::from_secs(120);
    let (before, state) = loop {
        let pids = running_pids(&status_path);
        if let Some(s) = newest_state().filter(scanning)
            && pids.len() == russ_ipc::graph::SERVICES.len()
        {
            break (pids, s);
        }
        assert!(
            Instant::now() < deadline,
            "not scanning with every service up: {:?}",
            status(&status_path)
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut newest = None;
    let first = layout_where(&layouts, &mut newest, Duration::from_secs(5), "", |_| true);
    // SAFETY: signalling a child of the supervisor by pid.
    unsafe { libc::kill(before["display"] as i32, libc::SIGKILL) };
    let killed = Instant::now();
    let mut last = state;
    // At least 5 s, and until the scan advanced: on a loaded machine the scan may hold a
    // while on stale vision (as it must), which is not what this test is about.
    while killed.elapsed() < Duration::from_secs(5)
        || (last.scanned_m <= state.scanned_m && killed.elapsed() < Duration::from_secs(30))
    {
        if let Some(s) = newest_state() {
            last = s;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        last.t_ns > state.t_ns + 4_000_000_000,
        "the controller stopped publishing"
    );
    assert!(
        last.scanned_m > state.scanned_m,
        "the scan did not advance without the display: {} -> {} m",
        state.scanned_m,
        last.scanned_m
    );
    let after = running_pids(&status_path);
    for (name, pid) in &before {
        if name != "display" {
            assert_eq!(after.get(name), Some(pid), "{name} changed: {after:?}");
        }
    }
    // The supervisor restarts the display, which publishes its layout afresh.
    let again = layout_where(
        &layouts,
        &mut newest,
        Duration::from_secs(30),
        "of a new display",
        |g| g.pid != first.pid,
    );
    assert_eq!(again.revision, 1);
    Domain::new(&domain).unwrap().remove_leftover_files();
}

#[test]
fn a_snapshot_with_no_display_running_fails_saying_so() {
    let domain = unique_domain("nodisplay");
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path(), &domain, &[]);
    let out = Command::new(bin("russ"))
        .args(["display", "--config"])
        .arg(&config)
        .arg("--snapshot")
        .arg(dir.path().join("shot.png"))
        .args(["--timeout-ms", "300"])
        .env_remove("RUSS_DOMAIN")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("no operator display is running"),
        "{stderr}"
    );
    assert!(!dir.path().join("shot.png").exists());
    Domain::new(&domain).unwrap().remove_leftover_files();
}
