//! `russ demo`: the main job in one command. Starts every service of the config under the
//! supervisor (`russ up`, its log in `OUT/system.log`), starts the scan once the robot is
//! commandable, shows its progress on the terminal (phase, distance, force, session, the
//! end-to-end latency), stops everything when the scan is done, writes the scan report of the
//! recording (`OUT/report.html`, `OUT/summary.json`, [`crate::report`]) and prints its summary.
//! The progress line names the vessel the newest mask follows (in simulation, by the truth of
//! its frame, as the report judges it).
//!
//! `--compare-no-correction` makes the paper's Table II: each of `--sweeps` scans (operator
//! seeds `seed`, `seed + 1`, ...) runs once with the orientation correction and once without,
//! each in its own folder with its own report, and the report in `OUT` (of the first scan with
//! the correction) gets the table of `|d_c|` of every scan.

use crate::experiment::{System, set_toml_key};
use crate::report::analysis::followed_vessel;
use crate::report::{DisplaySnapshot, Extras, TableII, TableIIRow};
use crate::status::{read_status, status_path};
use indicatif::{ProgressBar, ProgressStyle};
use russ_core::latency::name_str;
use russ_core::messages::{RobotState, ScanRequest, SimTruthHeader, VesselMaskHeader};
use russ_ipc::{Domain, Ipc, Shape, channels};
use russ_robot::control::ScanPhase;
use russ_robot::fri::SessionState;
use russ_system::SystemConfig;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// The system config (default `config/sim.toml`).
    #[arg(long, default_value = "config/sim.toml")]
    pub config: PathBuf,
    /// Seed of the simulated operator's gaze.
    #[arg(long)]
    pub seed: Option<u64>,
    /// `heuristic` or `model`: the attention estimator (default: the config's).
    #[arg(long)]
    pub estimator: Option<String>,
    /// Where the demo's config, system log and summary go (default
    /// `<run_dir>/<domain>/demo-<unix s>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Scan without the orientation correction (`robot.control.k_theta_per_s = 0`): the
    /// baseline of the paper's Table II.
    #[arg(long, conflicts_with = "compare_no_correction")]
    pub no_correction: bool,
    /// Scan with and without the orientation correction and add the paper's Table II (`|d_c|`
    /// of each scan) to the report.
    #[arg(long)]
    pub compare_no_correction: bool,
    /// Scans of each kind with `--compare-no-correction` (the paper made 3).
    #[arg(long, default_value_t = 1, requires = "compare_no_correction")]
    pub sweeps: u64,
    /// Serve every recorded channel live over the Foxglove WebSocket protocol (default address
    /// 127.0.0.1:8765; Foxglove: open connection).
    #[arg(long, num_args = 0..=1, default_missing_value = LIVE_ADDRESS)]
    pub live: Option<std::net::SocketAddr>,
    /// Leave the operator display out (it is also left out without a graphical session).
    #[arg(long)]
    pub headless: bool,
    /// Give up on a scan that has not finished after this long, s.
    #[arg(long, default_value_t = 240.0)]
    pub max_seconds: f64,
}

/// Where `--live` serves without an address: Foxglove's default WebSocket port, on loopback.
pub const LIVE_ADDRESS: &str = "127.0.0.1:8765";

/// What the demo saw, for the summary.
#[derive(Debug, Default)]
struct Seen {
    newest: Option<RobotState>,
    scan_started: Option<Instant>,
    scan_ended: Option<Instant>,
    /// The controller's end-to-end row: p50, p99, max (ns), count, budget misses.
    end_to_end: Option<(u64, u64, u64, u64, u64)>,
    /// The newest frames' simulator truth.
    truths: VecDeque<FrameTruth>,
    followed: Followed,
}

/// What the newest mask's target is, for the progress line.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
enum Followed {
    /// No mask yet.
    #[default]
    Unknown,
    /// The mask found no target.
    NoTarget,
    /// A target, but no simulator truth to name it (a lab).
    Target,
    /// A target that is this vessel of the phantom (0: none of them).
    Vessel(u8),
}

/// A frame's number and each of its vessels' id and true centroid (`[lateral, depth]` mm).
type FrameTruth = (u64, Vec<(u8, [f32; 2])>);

/// Frames of simulator truth kept for the masks that come after them.
const TRUTHS_KEPT: usize = 8;

impl Seen {
    fn take_truth(&mut self, header: &SimTruthHeader) {
        let vessels = header
            .vessels
            .iter()
            .take(header.n_vessels as usize)
            .map(|v| (v.id, v.centroid_mm))
            .collect();
        if self.truths.len() == TRUTHS_KEPT {
            self.truths.pop_front();
        }
        self.truths.push_back((header.trace.seq, vessels));
    }

    fn take_mask(&mut self, header: &VesselMaskHeader) {
        let target = header.target;
        self.followed = if target.found == 0 {
            Followed::NoTarget
        } else if let Some((_, vessels)) =
            self.truths.iter().find(|(seq, _)| *seq == header.trace.seq)
        {
            Followed::Vessel(
                followed_vessel(target.centroid_mm, vessels.iter().copied()).unwrap_or(0),
            )
        } else {
            Followed::Target
        };
    }
}

fn toml_string(s: &str) -> String {
    format!("{s:?}")
}

/// The demo's config: the base one with the seed, the estimator and an absolute model
/// manifest (the config is written elsewhere than the working directory).
fn demo_config(
    args: &DemoArgs,
    base: &SystemConfig,
    scan: &ScanKind,
    out: &Path,
) -> Result<PathBuf, crate::CliError> {
    let mut text = std::fs::read_to_string(&args.config)
        .map_err(|e| format!("{}: {e}", args.config.display()))?;
    text = set_toml_key(&text, "gaze.operator", "seed", &scan.seed.to_string());
    if !scan.correction {
        text = set_toml_key(&text, "robot.control", "k_theta_per_s", "0.0");
    }
    if let Some(estimator) = &args.estimator {
        text = set_toml_key(&text, "models", "estimator", &toml_string(estimator));
    }
    // The recording goes with the demo's other files, and with no other recording.
    let out_dir = std::fs::canonicalize(out).map_err(|e| format!("{}: {e}", out.display()))?;
    text = set_toml_key(
        &text,
        "recorder",
        "dir",
        &toml_string(&out_dir.display().to_string()),
    );
    if let Some(live) = args.live {
        text = set_toml_key(&text, "recorder", "live", &toml_string(&live.to_string()));
    }
    if let Ok(manifest) = std::fs::canonicalize(&base.models.runtime.manifest) {
        let manifest = toml_string(&manifest.display().to_string());
        text = set_toml_key(&text, "models.runtime", "manifest", &manifest);
    }
    let path = out.join("config.toml");
    // The generated file must still be a valid config (a key the base writes in another form
    // would not have been replaced).
    SystemConfig::parse(&text, &path)?;
    std::fs::write(&path, &text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// One scan of the demo: the operator's seed and whether the orientation law runs.
#[derive(Debug, Clone, Copy)]
struct ScanKind {
    seed: u64,
    correction: bool,
}

pub fn run(args: &DemoArgs) -> Result<(), crate::CliError> {
    let base = SystemConfig::load(&args.config)?;
    let domain_name = std::env::var("RUSS_DOMAIN").unwrap_or_else(|_| base.system.domain.clone());
    let domain = Domain::new(&domain_name)?;
    let run_dir = PathBuf::from(&base.system.run_dir).join(domain.name());
    let unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| run_dir.join(format!("demo-{unix_s}")));
    let seed = args.seed.unwrap_or(base.gaze.operator.seed);
    if !args.compare_no_correction {
        let kind = ScanKind {
            seed,
            correction: !args.no_correction,
        };
        let scanned = scan(args, &base, &domain, kind, &out)?;
        let extras = Extras {
            display: &scanned.display,
            ..Extras::default()
        };
        let report = crate::report::make(&scanned.recording, &out, extras)?;
        print_report(&scanned.recording, &report);
        return scanned.outcome;
    }
    let mut table = TableII::default();
    let mut first_corrected = None;
    let mut failed = None;
    for sweep in 0..args.sweeps {
        let mut row = TableIIRow {
            seed: seed + sweep,
            ..TableIIRow::default()
        };
        for correction in [false, true] {
            let kind = ScanKind {
                seed: seed + sweep,
                correction,
            };
            let dir = out.join(format!(
                "sweep-{}-{}",
                sweep + 1,
                if correction { "with" } else { "without" }
            ));
            let scanned = scan(args, &base, &domain, kind, &dir)?;
            let extras = Extras {
                display: &scanned.display,
                ..Extras::default()
            };
            let report = crate::report::make(&scanned.recording, &dir, extras)?;
            print_report(&scanned.recording, &report);
            let dc = report.summary.confidence.dc_mm;
            if correction {
                row.with_correction_mm = dc;
                first_corrected.get_or_insert((scanned.recording, scanned.display));
            } else {
                row.without_correction_mm = dc;
            }
            if let Err(e) = scanned.outcome {
                failed.get_or_insert(e);
            }
        }
        table.sweeps.push(row);
    }
    let (recording, display) = first_corrected.expect("at least one sweep ran");
    let extras = Extras {
        table_ii: Some(&table),
        display: &display,
    };
    let report = crate::report::make(&recording, &out, extras)?;
    println!("{}", table.text());
    println!("  report with the table: {}", report.html.display());
    failed.map_or(Ok(()), Err)
}

fn print_report(recording: &Path, report: &crate::report::Report) {
    println!("{}", crate::report::summary_lines(&report.summary));
    println!("  recording: {}", recording.display());
    println!("  report:    {}", report.html.display());
    println!("  summary:   {}", report.summary_json.display());
}

/// What one scan left in its folder.
struct Scanned {
    recording: PathBuf,
    /// The operator display's snapshot of each phase (none when the display was left out).
    display: Vec<DisplaySnapshot>,
    /// Whether the scan finished (a scan that did not finish still leaves its recording).
    outcome: Result<(), crate::CliError>,
}

/// How long into each scan phase the display's snapshot of it is taken: in the sweep, once
/// the vessel is followed; in the short phases, soon after they begin.
fn snapshot_delay(phase: ScanPhase) -> Option<Duration> {
    match phase {
        ScanPhase::Approach | ScanPhase::Contact => Some(Duration::from_millis(300)),
        ScanPhase::Scan => Some(Duration::from_secs(6)),
        ScanPhase::Retract => Some(Duration::from_millis(100)),
        ScanPhase::Idle | ScanPhase::Done => None,
    }
}

/// Runs one scan with its report's recording in `out`.
fn scan(
    args: &DemoArgs,
    base: &SystemConfig,
    domain: &Domain,
    kind: ScanKind,
    out: &Path,
) -> Result<Scanned, crate::CliError> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let config = demo_config(args, base, &kind, out)?;
    let russ = std::env::current_exe().map_err(|e| format!("the russ binary: {e}"))?;
    let log = out.join("system.log");
    let left_out = crate::supervisor::display_left_out(base, args.headless);
    let display_on = crate::supervisor::display_enabled(base) && left_out.is_none();
    if let Some(why) = &left_out {
        println!("russ demo: {why}: the operator display is left out");
    }
    println!(
        "russ demo: starting the system on {} (operator seed {}, orientation correction {}; \
         log: {})",
        args.config.display(),
        kind.seed,
        if kind.correction { "on" } else { "off" },
        log.display()
    );
    let started = Instant::now();
    let mut system = System::start(&russ, &config, domain.name(), &log, left_out.is_some())?;
    let ipc = Ipc::open(&format!("russ-demo-{}", std::process::id()), domain)?;
    let states = ipc.value_subscriber::<channels::RobotStates>()?;
    let latency = ipc.value_subscriber::<channels::Latency>()?;
    let sizes = &base.sizes;
    let masks = ipc
        .subscriber::<channels::Masks>(Shape::image(sizes.segmenter_size, sizes.segmenter_size))?;
    let truths =
        ipc.subscriber::<channels::SimTruth>(Shape::image(sizes.frame_width, sizes.frame_height))?;
    let requests = ipc.value_publisher::<channels::ScanRequests>()?;
    let length_mm = base.robot.control.scan_length_m * 1e3;
    let bar = ProgressBar::new(length_mm.round() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:32} {pos:>3}/{len} mm  {msg}")
            .map_err(|e| format!("progress style: {e}"))?,
    );
    let status_file = status_path(&base.system.run_dir, domain.name());
    let mut waiting = String::new();
    let mut seen = Seen::default();
    let deadline = started + Duration::from_secs_f64(args.max_seconds);
    let mut start_sent_at: Option<Instant> = None;
    let mut phase_began: Option<(ScanPhase, Instant)> = None;
    let mut display = Vec::new();
    let mut display_problems = Vec::new();
    let outcome = loop {
        if let Some(status) = system.exited() {
            break Err(format!(
                "the system stopped by itself ({status}); see {}",
                log.display()
            ));
        }
        if Instant::now() > deadline {
            let never_up = if start_sent_at.is_none() && !waiting.is_empty() {
                format!(" (never started: waiting for {waiting})")
            } else {
                String::new()
            };
            break Err(format!(
                "the scan did not finish within {} s{never_up}; see {}",
                args.max_seconds,
                log.display()
            ));
        }
        while let Some(state) = states.receive()? {
            seen.newest = Some(state);
        }
        while let Some(truth) = truths.receive()? {
            seen.take_truth(truth.header());
        }
        while let Some(mask) = masks.receive()? {
            seen.take_mask(mask.header());
        }
        while let Some(snapshot) = latency.receive()? {
            if name_str(&snapshot.process) == "controller"
                && let Some(row) = snapshot.row("end-to-end")
            {
                seen.end_to_end = Some((row.p50_ns, row.p99_ns, row.max_ns, row.count, row.misses));
            }
        }
        let Some(state) = seen.newest else {
            bar.set_message("waiting for the robot");
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        let phase = ScanPhase::from_code(state.scan_state);
        let active = state.session_state == SessionState::CommandingActive.to_wire() as u8;
        // Start the scan once the robot is commandable and every service is up (a scan begun
        // while one still loads its model would run without it: the vessel maps, at nice 19,
        // can take seconds on a busy machine); ask again if the request was lost.
        if start_sent_at.is_none() {
            waiting = match read_status(&status_file) {
                Ok(status) if status.supervisor_pid == system.pid() => status.not_up().join(", "),
                _ => "the supervisor's status".to_string(),
            };
        }
        if !waiting.is_empty() {
            bar.set_message(format!("waiting for {waiting}"));
            std::thread::sleep(Duration::from_millis(50));
            continue;
        }
        if active
            && phase == Some(ScanPhase::Idle)
            && start_sent_at.is_none_or(|t| t.elapsed() > Duration::from_secs(2))
        {
            requests.send(ScanRequest {
                t_ns: russ_core::monotonic_ns(),
                kind: ScanRequest::START,
            })?;
            start_sent_at = Some(Instant::now());
        }
        if phase == Some(ScanPhase::Scan) && seen.scan_started.is_none() {
            seen.scan_started = Some(Instant::now());
        }
        if display_on && let Some(phase) = phase {
            if phase_began.is_none_or(|(p, _)| p != phase) {
                phase_began = Some((phase, Instant::now()));
            }
            let taken = display
                .iter()
                .any(|s: &DisplaySnapshot| s.phase == phase.name());
            if let (false, Some(delay), Some((_, began))) =
                (taken, snapshot_delay(phase), phase_began)
                && began.elapsed() >= delay
            {
                let png = out.join(format!("display-{}.png", phase.name()));
                match crate::display_cmd::snapshot(&ipc, &png, Duration::from_secs(2)) {
                    Ok(_) => display.push(DisplaySnapshot {
                        phase: phase.name().to_string(),
                        png,
                    }),
                    Err(e) => display_problems.push(format!("{}: {e}", phase.name())),
                }
            }
        }
        bar.set_position((state.scanned_m * 1e3).round().max(0.0) as u64);
        bar.set_message(progress_line(&state, &seen));
        if phase == Some(ScanPhase::Done) {
            seen.scan_ended = Some(Instant::now());
            break Ok(());
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    bar.finish_and_clear();
    // This node goes first: stopping, the supervisor removes the domain's files.
    drop((states, latency, masks, truths, requests, ipc));
    system.stop();
    println!("{}", headline(&seen, started, length_mm, outcome.is_ok()));
    for problem in &display_problems {
        println!("russ demo: no display snapshot of phase {problem}");
    }
    let recording = newest_recording(out)
        .ok_or_else(|| format!("no recording in {}; see {}", out.display(), log.display()))?;
    Ok(Scanned {
        recording,
        display,
        outcome: outcome.map_err(Into::into),
    })
}

fn progress_line(state: &RobotState, seen: &Seen) -> String {
    let phase = ScanPhase::from_code(state.scan_state).map_or("?", ScanPhase::name);
    let session = format!(
        "{:?}",
        SessionState::from_wire(i32::from(state.session_state))
    );
    let e2e = seen
        .end_to_end
        .map_or("-".to_string(), |(_, p99, _, _, misses)| {
            format!("{:.1} ms p99, {misses} over budget", p99 as f64 * 1e-6)
        });
    let gaze = if state.gaze_silent != 0 {
        "  GAZE SILENT"
    } else {
        ""
    };
    let followed = match seen.followed {
        Followed::Unknown => "-".to_string(),
        Followed::NoTarget => "no target".to_string(),
        Followed::Target => "a target".to_string(),
        Followed::Vessel(0) => "no phantom vessel".to_string(),
        Followed::Vessel(id) => format!("vessel {id}"),
    };
    format!(
        "{phase:<8} following {followed:<17} force {:.1}/{:.1} N  {session}  end-to-end {e2e}{gaze}",
        state.force_z_n, state.force_setpoint_n
    )
}

/// The newest recording in `dir`.
pub(crate) fn newest_recording(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| e == "mcap")
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("recording-"))
        })
        .max()
}

/// The demo's own line: whether and when the scan finished.
fn headline(seen: &Seen, started: Instant, length_mm: f64, completed: bool) -> String {
    let scanned_mm = seen.newest.map_or(0.0, |st| st.scanned_m * 1e3);
    let mut s = format!(
        "russ demo: scan {} after {:.0} s: {scanned_mm:.1} of {length_mm:.0} mm",
        if completed {
            "completed"
        } else {
            "NOT completed"
        },
        started.elapsed().as_secs_f64()
    );
    if let (Some(a), Some(b)) = (seen.scan_started, seen.scan_ended) {
        s += &format!(" (the sweep took {:.1} s)", (b - a).as_secs_f64());
    }
    s
}
