//! `russ experiment orientation`: the orientation-correction experiment (the paper's Table II).
//!
//! For each sweep the probe starts tilted about its own y axis (its home pose rotated about the
//! tip, so the face meets the curved skin with one edge first) and the whole simulated system
//! runs twice under `russ up`: once with the confidence-based orientation correction on, once
//! with `robot.control.k_theta_per_s = 0`. Each run gets a generated config in the output folder, its
//! own iceoryx2 domain and its own UDP ports, so it cannot disturb (or be disturbed by) another
//! system on the machine. The experiment listens on the real channels: the vessel masks (`d_c`,
//! the target centroid), the controller's robot states (phase, force) and robot-sim's true probe
//! pose (tilt against the skin normal), and keeps what arrives while the controller is in its
//! scan phase. A run ends when the scan phase ends, or fails at the time limit.
//!
//! Output: `orientation.json` (every figure), `orientation.md` (the table), and per run
//! `runs/<sweepN-with|without>/`: its config, the `russ up` log and `frames.csv` (per-frame
//! values of the scan phase).

use crate::supervisor::terminate_with_parent;
use russ_core::messages::{ProbeTruth, RobotState, VesselMaskHeader};
use russ_core::monotonic_ns;
use russ_ipc::{Domain, Ipc, Shape, channels, remove_domain_files};
use russ_robot::control::ScanPhase;
use russ_robot::kinematics::{IkParams, JointArray, Kinematics};
use russ_robot::nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};
use russ_sim::Phantom;
use russ_system::SystemConfig;
use serde::Serialize;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(clap::Subcommand)]
pub enum ExperimentCmd {
    /// Mean |d_c| of tilted-start sweeps with and without the orientation correction.
    Orientation(OrientationArgs),
}

#[derive(clap::Args)]
pub struct OrientationArgs {
    /// The base config (the simulated system, e.g. config/sim.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Number of sweeps; each runs once with and once without the correction.
    #[arg(long, default_value_t = 3)]
    pub sweeps: usize,
    /// Folder for orientation.md, orientation.json, the per-run CSVs and logs.
    #[arg(long)]
    pub out: PathBuf,
    /// Smallest start tilt about probe y, deg; sweep i uses min + i * step, alternating sign.
    #[arg(long, default_value_t = 8.0)]
    pub min_tilt_deg: f64,
    /// Tilt added per sweep, deg.
    #[arg(long, default_value_t = 2.0)]
    pub tilt_step_deg: f64,
    /// A run whose scan phase has not ended after this long counts as failed, s.
    #[arg(long, default_value_t = 150.0)]
    pub time_limit_s: f64,
}

/// Why the experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("{0}")]
    Config(String),
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot find the tilted home pose of sweep {sweep}: {source}")]
    Ik {
        sweep: usize,
        source: russ_robot::kinematics::IkError,
    },
    #[error("channels of domain {domain}: {detail}")]
    Ipc { domain: String, detail: String },
    #[error("--sweeps must be at least 1 and the tilts within 1-30 deg (got {0})")]
    Plan(String),
}

fn io_error(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ExperimentError {
    let what = what.into();
    move |source| ExperimentError::Io { what, source }
}

/// One run of the system: a sweep's start tilt, with or without the correction.
#[derive(Debug, Clone, Copy)]
struct RunPlan {
    sweep: usize,
    start_tilt_rad: f64,
    gaze_seed: u64,
    correction: bool,
}

impl RunPlan {
    fn mode(&self) -> &'static str {
        if self.correction { "with" } else { "without" }
    }

    fn tag(&self) -> String {
        format!("sweep{}-{}", self.sweep, self.mode())
    }
}

/// Count, mean, standard deviation and largest magnitude of a series.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    count: u64,
    sum: f64,
    sum_sq: f64,
    max_abs: f64,
}

impl Moments {
    fn push(&mut self, v: f64) {
        self.count += 1;
        self.sum += v;
        self.sum_sq += v * v;
        self.max_abs = self.max_abs.max(v.abs());
    }

    fn mean(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.sum / self.count as f64
        }
    }

    fn std(&self) -> f64 {
        if self.count < 2 {
            return f64::NAN;
        }
        let mean = self.mean();
        (self.sum_sq / self.count as f64 - mean * mean)
            .max(0.0)
            .sqrt()
    }
}

/// What one run measured during its scan phase.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub sweep: usize,
    /// "with" or "without" the orientation correction.
    pub mode: &'static str,
    pub k_theta_per_s: f64,
    /// Tilt of the home pose about probe y against the vertical, deg.
    pub start_tilt_deg: f64,
    /// Tilt about probe y against the skin normal when the scan phase began, deg.
    pub scan_start_tilt_deg: f64,
    /// Same, at the last pose of the scan phase, deg.
    pub final_tilt_deg: f64,
    /// Mean |d_c| over the scan-phase frames, mm.
    pub mean_abs_d_c_mm: f64,
    /// Mean |d_c| over the second half of the scan-phase frames, mm.
    pub mean_abs_d_c_second_half_mm: f64,
    /// Mean |e_x| of the target centroid over the frames with a target, mm.
    pub mean_abs_e_x_mm: f64,
    /// Controller's force estimate minus the set point over the scan phase, N.
    pub force_error_mean_n: f64,
    pub force_error_std_n: f64,
    pub force_error_max_abs_n: f64,
    /// robot-sim's true contact force minus the set point, largest magnitude, N.
    pub true_force_error_max_abs_n: f64,
    /// Scan-phase masks with a target (the controller moves on these).
    pub frames_used: u64,
    /// Scan-phase masks without a target (the controller holds x, y and rotation).
    pub frames_without_target: u64,
    /// Share of scan-phase robot states whose vision was missing or older than the budget, %.
    pub vision_hold_percent: f64,
    pub scan_duration_s: f64,
    /// The scan phase ended within the time limit.
    pub completed: bool,
    /// Why the run failed, when it did.
    pub failure: Option<String>,
}

/// The tilt of the probe about its own y axis against the skin's outward normal `n`, rad:
/// `atan2(n . x_p, -n . z_p)`, zero when the probe's z axis points straight into the skin,
/// positive when the probe's +x end is lifted off the skin (a rotation about +y lifts it).
pub fn tilt_about_probe_y_rad(pose_in_phantom: &Isometry3<f64>, normal: &Vector3<f64>) -> f64 {
    let x = pose_in_phantom.rotation * Vector3::x();
    let z = pose_in_phantom.rotation * Vector3::z();
    normal.dot(&x).atan2(-normal.dot(&z))
}

/// The tilt of a true probe pose against the phantom's skin normal under the tip; `None` off
/// the ends of the phantom.
fn tilt_of(phantom: &Phantom, truth: &ProbeTruth) -> Option<f64> {
    let pose = Isometry3::from(&truth.pose_in_phantom);
    let tip = pose.translation.vector;
    let normal = phantom.skin_normal(tip.x, tip.y)?;
    Some(tilt_about_probe_y_rad(&pose, &normal))
}

/// Sets `key = value` in `[table]` of a TOML text written as one `key = value` per line:
/// replaces the key's line, or inserts the key after the table's header, or appends the table.
/// The result is parsed and checked by the caller (it is not a general TOML editor).
pub fn set_toml_key(text: &str, table: &str, key: &str, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let header = format!("[{table}]");
    let entry = format!("{key} = {value}");
    let is_header = |line: &str| line.trim_start().starts_with('[');
    let Some(start) = lines.iter().position(|l| l.trim() == header) else {
        lines.push(String::new());
        lines.push(header);
        lines.push(entry);
        return lines.join("\n") + "\n";
    };
    let end = lines[start + 1..]
        .iter()
        .position(|l| is_header(l))
        .map_or(lines.len(), |i| start + 1 + i);
    let existing = lines[start + 1..end].iter().position(|l| {
        l.split_once('=')
            .is_some_and(|(k, _)| k.trim() == key && !k.trim_start().starts_with('#'))
    });
    match existing {
        Some(i) => lines[start + 1 + i] = entry,
        None => lines.insert(start + 1, entry),
    }
    lines.join("\n") + "\n"
}

fn toml_array(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}

pub(crate) fn toml_string(s: &str) -> String {
    format!("{s:?}")
}

/// A loopback UDP port that is free now, for a generated system's FRI link.
pub(crate) fn free_udp_port() -> Result<u16, ExperimentError> {
    russ_system::loopback::free_udp_port().map_err(io_error("cannot find a free UDP port"))
}

/// The home joints of `base` with the probe rotated by `tilt_rad` about its own y axis at the
/// tip (the tip stays where it is).
fn tilted_home(
    base: &SystemConfig,
    tilt_rad: f64,
) -> Result<JointArray, russ_robot::kinematics::IkError> {
    let kinematics = Kinematics::new(&base.robot.control.tool);
    let home = base.robot.sim.home_joint_rad;
    let turn = UnitQuaternion::from_axis_angle(&Unit::new_normalize(Vector3::y()), tilt_rad);
    let mut target = kinematics.tip_pose(&home);
    target.rotation *= turn;
    let params = IkParams {
        max_iterations: 5000,
        ..base.robot.control.ik.clone()
    };
    kinematics.solve_ik(&home, &target, &params)
}

/// The config text of one run, and the parsed config (checked to hold what was set).
fn run_config(
    base_text: &str,
    base: &SystemConfig,
    plan: &RunPlan,
    run_dir: &Path,
    domain: &str,
) -> Result<(String, SystemConfig), ExperimentError> {
    let home = tilted_home(base, plan.start_tilt_rad).map_err(|source| ExperimentError::Ik {
        sweep: plan.sweep,
        source,
    })?;
    let controller_address = format!("127.0.0.1:{}", free_udp_port()?);
    let robot_address = format!("127.0.0.1:{}", free_udp_port()?);
    let k_theta = if plan.correction {
        base.robot.control.k_theta_per_s
    } else {
        0.0
    };
    let mut text = base_text.to_string();
    let run_dir_text = run_dir.display().to_string();
    let mut set = |table: &str, key: &str, value: String| {
        text = set_toml_key(&text, table, key, &value);
    };
    set("system", "domain", toml_string(domain));
    set("system", "run_dir", toml_string(&run_dir_text));
    set(
        "robot.link",
        "controller_address",
        toml_string(&controller_address),
    );
    set("robot.link", "robot_address", toml_string(&robot_address));
    set("robot.controller", "autostart_scan", "true".into());
    set("robot.sim", "home_joint_rad", toml_array(&home));
    set("robot.control", "k_theta_per_s", format!("{k_theta:?}"));
    set("gaze.operator", "seed", plan.gaze_seed.to_string());
    // Model files are found relative to the working directory; the generated config lives
    // elsewhere, so the manifest path is made absolute.
    if let Ok(manifest) = std::fs::canonicalize(&base.models.runtime.manifest) {
        set(
            "models.runtime",
            "manifest",
            toml_string(&manifest.display().to_string()),
        );
    }
    let path = run_dir.join("config.toml");
    let config =
        SystemConfig::parse(&text, &path).map_err(|e| ExperimentError::Config(e.to_string()))?;
    let held = config.robot.controller.autostart_scan
        && config.robot.control.k_theta_per_s == k_theta
        && config.robot.sim.home_joint_rad == home
        && config.robot.link.controller_address == controller_address
        && Path::new(&config.system.run_dir) == run_dir;
    if !held {
        return Err(ExperimentError::Config(format!(
            "the generated config {} does not hold the experiment's settings (is a [robot...] \
             table of the base config written in a form other than one `key = value` a line?)",
            path.display()
        )));
    }
    Ok((text, config))
}

/// `russ up` of one run; stopped (SIGTERM, then SIGKILL) when dropped, and sent SIGTERM by the
/// kernel if this process is killed before it can drop it.
pub(crate) struct System {
    child: Child,
}

impl System {
    /// `russ up` on `config`; `headless` leaves the operator display out.
    pub(crate) fn start(
        russ: &Path,
        config: &Path,
        domain: &str,
        log: &Path,
        headless: bool,
    ) -> Result<Self, ExperimentError> {
        let log_file = std::fs::File::create(log).map_err(io_error(log.display().to_string()))?;
        let log_err = log_file
            .try_clone()
            .map_err(io_error(log.display().to_string()))?;
        let child = terminate_with_parent(&mut Command::new(russ))
            .arg("up")
            .arg("--config")
            .arg(config)
            .args(headless.then_some("--headless"))
            .env("RUSS_DOMAIN", domain)
            .stdin(Stdio::null())
            .stdout(log_file)
            .stderr(log_err)
            .spawn()
            .map_err(io_error(format!("cannot start {} up", russ.display())))?;
        Ok(System { child })
    }

    /// The process id of its `russ up` (the supervisor's, in the status file).
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    pub(crate) fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    pub(crate) fn stop(&mut self) {
        if self.exited().is_some() {
            return;
        }
        // SAFETY: kill(2) on our own unreaped child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(15);
        while Instant::now() < deadline {
            if self.exited().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for System {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One row of a run's per-frame CSV.
const CSV_HEADER: &str = "t_s,d_c_mm,e_x_mm,target_found,tilt_deg,force_n,force_setpoint_n\n";

/// What the listener accumulates during one run's scan phase.
#[derive(Default)]
struct ScanRecord {
    scan_started_ns: Option<u64>,
    scan_ended_ns: Option<u64>,
    d_c_abs: Vec<f64>,
    e_x_abs: Moments,
    frames_used: u64,
    frames_without_target: u64,
    force_error: Moments,
    true_force_error: Moments,
    states: u64,
    vision_holds: u64,
    scan_start_tilt_rad: Option<f64>,
    last_tilt_rad: Option<f64>,
    csv: String,
}

impl ScanRecord {
    fn on_mask(&mut self, header: &VesselMaskHeader, state: &RobotState, tilt: Option<f64>) {
        let started = self.scan_started_ns.unwrap_or(header.trace.capture_ns);
        let d_c = f64::from(header.confidence.d_c_mm);
        let e_x = f64::from(header.target.centroid_mm[0]);
        let found = header.target.found != 0 && e_x.is_finite();
        if d_c.is_finite() {
            self.d_c_abs.push(d_c.abs());
        }
        if found {
            self.frames_used += 1;
            self.e_x_abs.push(e_x.abs());
        } else {
            self.frames_without_target += 1;
        }
        let _ = writeln!(
            self.csv,
            "{:.4},{d_c:.4},{e_x:.4},{},{:.4},{:.4},{:.4}",
            header.trace.capture_ns.saturating_sub(started) as f64 * 1e-9,
            u8::from(found),
            tilt.map_or(f64::NAN, f64::to_degrees),
            state.force_z_n,
            state.force_setpoint_n,
        );
    }

    fn on_state(&mut self, state: &RobotState, budget_ns: u64) {
        self.states += 1;
        self.force_error
            .push(state.force_z_n - state.force_setpoint_n);
        if state.vision_age_ns > budget_ns {
            self.vision_holds += 1;
        }
    }
}

/// Runs one plan to the end of its scan phase (or the time limit).
fn run_once(
    russ: &Path,
    base_text: &str,
    base: &SystemConfig,
    plan: &RunPlan,
    out: &Path,
    time_limit_s: f64,
) -> Result<RunResult, ExperimentError> {
    let tag = plan.tag();
    // The run's config and `russ up` run dir stay in the output folder, as evidence.
    let run_dir = out.join("runs").join(&tag);
    std::fs::create_dir_all(&run_dir).map_err(io_error(run_dir.display().to_string()))?;
    let run_dir =
        std::fs::canonicalize(&run_dir).map_err(io_error(run_dir.display().to_string()))?;
    let domain = format!(
        "exp-{}-{}",
        std::process::id() % 100_000,
        tag.replace("sweep", "s")
    );
    let (text, config) = run_config(base_text, base, plan, &run_dir, &domain)?;
    let config_path = run_dir.join("config.toml");
    std::fs::write(&config_path, &text).map_err(io_error(config_path.display().to_string()))?;
    let phantom = Phantom::new(&config.sim.phantom)
        .map_err(|e| ExperimentError::Config(format!("sim.phantom: {e}")))?;
    let budget_ns = (config.robot.control.vision_max_age_ms * 1e6) as u64;
    let force_setpoint_n = config.robot.control.force_setpoint_n;
    let expected_scan_s = config.robot.control.scan_length_m / config.robot.control.scan_speed_m_s;

    let ipc_domain = Domain::new(&domain).map_err(|e| ExperimentError::Ipc {
        domain: domain.clone(),
        detail: e.to_string(),
    })?;
    let ipc_error = |e: &dyn std::fmt::Display| ExperimentError::Ipc {
        domain: domain.clone(),
        detail: e.to_string(),
    };
    let mut system = System::start(
        russ,
        &config_path,
        &domain,
        &run_dir.join("russ-up.log"),
        true,
    )?;
    let ipc = Ipc::open(
        &format!("russ-experiment-{}", std::process::id()),
        &ipc_domain,
    )
    .map_err(|e| ipc_error(&e))?;
    let size = config.sizes.segmenter_size;
    let masks = ipc
        .subscriber::<channels::Masks>(Shape::image(size, size))
        .map_err(|e| ipc_error(&e))?;
    let states = ipc
        .value_subscriber::<channels::RobotStates>()
        .map_err(|e| ipc_error(&e))?;
    let truths = ipc
        .value_subscriber::<channels::ProbeTruths>()
        .map_err(|e| ipc_error(&e))?;

    let mut record = ScanRecord::default();
    let mut latest_state: Option<RobotState> = None;
    let mut latest_truth: Option<ProbeTruth> = None;
    let mut failure = None;
    let deadline = Instant::now() + Duration::from_secs_f64(time_limit_s);
    'listen: loop {
        if Instant::now() >= deadline {
            failure = Some(format!(
                "the scan phase did not end within {time_limit_s} s (see runs/{tag}/russ-up.log)"
            ));
            break;
        }
        if let Some(status) = system.exited() {
            failure = Some(format!(
                "russ up exited early ({status}); see runs/{tag}/russ-up.log"
            ));
            break;
        }
        while let Some(truth) = truths.receive().map_err(|e| ipc_error(&e))? {
            latest_truth = Some(truth);
        }
        let in_scan = |s: &RobotState| ScanPhase::from_code(s.scan_state) == Some(ScanPhase::Scan);
        while let Some(state) = states.receive().map_err(|e| ipc_error(&e))? {
            if in_scan(&state) {
                if record.scan_started_ns.is_none() {
                    record.scan_started_ns = Some(state.t_ns);
                    record.scan_start_tilt_rad = latest_truth.and_then(|t| tilt_of(&phantom, &t));
                }
                record.on_state(&state, budget_ns);
                if let Some(truth) = &latest_truth {
                    record
                        .true_force_error
                        .push(truth.contact_force_n - force_setpoint_n);
                    record.last_tilt_rad = tilt_of(&phantom, truth).or(record.last_tilt_rad);
                }
            } else if record.scan_started_ns.is_some() {
                record.scan_ended_ns = Some(state.t_ns);
                break 'listen;
            }
            latest_state = Some(state);
        }
        while let Some(mask) = masks.receive().map_err(|e| ipc_error(&e))? {
            if let Some(state) = latest_state.filter(in_scan) {
                let tilt = latest_truth.and_then(|t| tilt_of(&phantom, &t));
                record.on_mask(mask.header(), &state, tilt);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // This node goes first: `russ up` removes the domain's shared-memory files when it stops,
    // and ports still open on removed files only give warnings.
    drop((masks, states, truths, ipc));
    system.stop();
    remove_domain_files(&ipc_domain);
    std::fs::write(
        run_dir.join("frames.csv"),
        format!("{CSV_HEADER}{}", record.csv),
    )
    .map_err(io_error(format!("runs/{tag}/frames.csv")))?;

    let scan_duration_s = match (record.scan_started_ns, record.scan_ended_ns) {
        (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
        (Some(a), None) => monotonic_ns().saturating_sub(a) as f64 * 1e-9,
        _ => 0.0,
    };
    let completed = failure.is_none() && scan_duration_s >= 0.95 * expected_scan_s;
    if failure.is_none() && !completed {
        failure = Some(format!(
            "the scan phase ended after {scan_duration_s:.1} s, before the {expected_scan_s:.1} s \
             a full scan takes (force ceiling or a session loss? see runs/{tag}/russ-up.log)"
        ));
    }
    let half = record.d_c_abs.len() / 2;
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let deg = |r: Option<f64>| r.map_or(f64::NAN, f64::to_degrees);
    Ok(RunResult {
        sweep: plan.sweep,
        mode: plan.mode(),
        k_theta_per_s: config.robot.control.k_theta_per_s,
        start_tilt_deg: plan.start_tilt_rad.to_degrees(),
        scan_start_tilt_deg: deg(record.scan_start_tilt_rad),
        final_tilt_deg: deg(record.last_tilt_rad),
        mean_abs_d_c_mm: mean(&record.d_c_abs),
        mean_abs_d_c_second_half_mm: mean(&record.d_c_abs[half..]),
        mean_abs_e_x_mm: record.e_x_abs.mean(),
        force_error_mean_n: record.force_error.mean(),
        force_error_std_n: record.force_error.std(),
        force_error_max_abs_n: record.force_error.max_abs,
        true_force_error_max_abs_n: record.true_force_error.max_abs,
        frames_used: record.frames_used,
        frames_without_target: record.frames_without_target,
        vision_hold_percent: if record.states == 0 {
            f64::NAN
        } else {
            100.0 * record.vision_holds as f64 / record.states as f64
        },
        scan_duration_s,
        completed,
        failure,
    })
}

/// The plans of `sweeps` sweeps: start tilts `min + i * step`, alternating in sign, each run
/// with and then without the correction.
fn plans(args: &OrientationArgs) -> Result<Vec<RunPlan>, ExperimentError> {
    let largest = args.min_tilt_deg + args.tilt_step_deg * args.sweeps.saturating_sub(1) as f64;
    let tilts_ok = args.min_tilt_deg >= 1.0 && largest <= 30.0 && args.tilt_step_deg >= 0.0;
    if args.sweeps == 0 || !tilts_ok {
        return Err(ExperimentError::Plan(format!(
            "{} sweeps, tilts {} to {largest} deg",
            args.sweeps, args.min_tilt_deg
        )));
    }
    let mut plans = Vec::with_capacity(2 * args.sweeps);
    for i in 0..args.sweeps {
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        let tilt_deg = sign * (args.min_tilt_deg + args.tilt_step_deg * i as f64);
        for correction in [true, false] {
            plans.push(RunPlan {
                sweep: i + 1,
                start_tilt_rad: tilt_deg.to_radians(),
                gaze_seed: i as u64 + 1,
                correction,
            });
        }
    }
    Ok(plans)
}

/// The Markdown table of the results.
pub fn format_table(results: &[RunResult]) -> String {
    let mut s = String::from(
        "| sweep | correction | start tilt (deg) | tilt at scan start (deg) | final tilt (deg) | \
         mean abs d_c (mm) | mean abs d_c, 2nd half (mm) | mean abs e_x (mm) | \
         F - F_set mean / std / max abs (N) | true max abs (N) | frames used | no target | \
         vision hold (%) | scan (s) | result |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {:+.1} | {:+.2} | {:+.2} | {:.2} | {:.2} | {:.2} | {:+.3} / {:.3} / {:.3} | {:.3} | {} | {} | {:.1} | {:.1} | {} |",
            r.sweep,
            r.mode,
            r.start_tilt_deg,
            r.scan_start_tilt_deg,
            r.final_tilt_deg,
            r.mean_abs_d_c_mm,
            r.mean_abs_d_c_second_half_mm,
            r.mean_abs_e_x_mm,
            r.force_error_mean_n,
            r.force_error_std_n,
            r.force_error_max_abs_n,
            r.true_force_error_max_abs_n,
            r.frames_used,
            r.frames_without_target,
            r.vision_hold_percent,
            r.scan_duration_s,
            r.failure.as_deref().unwrap_or("ok"),
        );
    }
    s
}

/// `russ experiment ...`.
pub fn run(cmd: ExperimentCmd) -> Result<(), ExperimentError> {
    match cmd {
        ExperimentCmd::Orientation(args) => run_orientation(&args),
    }
}

fn run_orientation(args: &OrientationArgs) -> Result<(), ExperimentError> {
    let plans = plans(args)?;
    let base_text = std::fs::read_to_string(&args.config)
        .map_err(io_error(args.config.display().to_string()))?;
    let base = SystemConfig::parse(&base_text, &args.config)
        .map_err(|e| ExperimentError::Config(e.to_string()))?;
    std::fs::create_dir_all(&args.out).map_err(io_error(args.out.display().to_string()))?;
    // The services are found beside this executable, as `russ up` finds them.
    let russ = std::env::current_exe().map_err(io_error("cannot find the russ executable"))?;
    let mut results = Vec::with_capacity(plans.len());
    for plan in &plans {
        println!(
            "{}: start tilt {:+.1} deg, k_theta {} ...",
            plan.tag(),
            plan.start_tilt_rad.to_degrees(),
            if plan.correction { "on" } else { "0" }
        );
        let _ = std::io::stdout().flush();
        let result = run_once(&russ, &base_text, &base, plan, &args.out, args.time_limit_s)?;
        println!(
            "  mean |d_c| {:.2} mm, tilt {:+.2} -> {:+.2} deg, mean |e_x| {:.2} mm, {} frames, {}",
            result.mean_abs_d_c_mm,
            result.scan_start_tilt_deg,
            result.final_tilt_deg,
            result.mean_abs_e_x_mm,
            result.frames_used,
            result.failure.as_deref().unwrap_or("ok")
        );
        results.push(result);
    }
    let table = format_table(&results);
    let command = format!(
        "russ experiment orientation --config {} --sweeps {} --out {}",
        args.config.display(),
        args.sweeps,
        args.out.display()
    );
    let markdown = format!(
        "# Orientation correction: mean |d_c| with and without it\n\n`{command}`\n\n{table}\n\
         Tilts are about probe y against the skin normal under the tip (positive: the probe's +x \
         end lifted). d_c and e_x come from the segmenter's masks of the scan phase; forces from \
         the controller's robot states (estimate from external torques) and robot-sim's truth.\n"
    );
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "command": command,
        "runs": results,
    }))
    .map_err(|e| ExperimentError::Config(format!("cannot write the results as JSON: {e}")))?;
    for (name, text) in [("orientation.md", &markdown), ("orientation.json", &json)] {
        let path = args.out.join(name);
        std::fs::write(&path, text).map_err(io_error(path.display().to_string()))?;
    }
    print!("\n{table}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_toml_key_replaces_inserts_and_appends() {
        let text = "[a]\nx = 1 # old\ny = 2\n\n[b]\nz = 3\n";
        let replaced = set_toml_key(text, "a", "x", "5");
        assert_eq!(replaced, "[a]\nx = 5\ny = 2\n\n[b]\nz = 3\n");
        let inserted = set_toml_key(text, "b", "w", "\"s\"");
        assert_eq!(
            inserted,
            "[a]\nx = 1 # old\ny = 2\n\n[b]\nw = \"s\"\nz = 3\n"
        );
        let appended = set_toml_key(text, "c.d", "v", "true");
        assert!(appended.ends_with("\n[c.d]\nv = true\n"), "{appended}");
        // A key of the same name in another table is left alone.
        assert_eq!(
            set_toml_key(text, "b", "y", "9").matches("y = 2").count(),
            1
        );
    }

    #[test]
    fn tilt_is_the_rotation_about_probe_y_away_from_the_normal() {
        let up = Vector3::z();
        // Probe z pointing down into the skin: no tilt.
        let down = Isometry3::rotation(Vector3::x() * std::f64::consts::PI);
        assert!(tilt_about_probe_y_rad(&down, &up).abs() < 1e-12);
        let turned = down * Isometry3::rotation(Vector3::y() * 0.2);
        assert!((tilt_about_probe_y_rad(&turned, &up) - 0.2).abs() < 1e-12);
        // A positive tilt lifts the probe's +x end.
        let plus_x_end = turned * russ_robot::nalgebra::Point3::new(0.019, 0.0, 0.0);
        assert!(plus_x_end.z > 0.0);
    }

    #[test]
    fn tilted_home_rotates_the_probe_about_its_tip() {
        let base = SystemConfig::default();
        let kinematics = Kinematics::new(&base.robot.control.tool);
        let home = kinematics.tip_pose(&base.robot.sim.home_joint_rad);
        let q = tilted_home(&base, 0.15).expect("ik");
        let tilted = kinematics.tip_pose(&q);
        assert!((tilted.translation.vector - home.translation.vector).norm() < 1e-4);
        let relative = home.rotation.inverse() * tilted.rotation;
        let (axis, angle) = relative.axis_angle().expect("rotated");
        assert!((angle - 0.15).abs() < 1e-3, "{angle}");
        assert!(axis.y.abs() > 0.999, "{axis:?}");
    }

    #[test]
    fn plans_alternate_tilt_sign_and_pair_with_and_without() {
        let args = OrientationArgs {
            config: PathBuf::new(),
            sweeps: 3,
            out: PathBuf::new(),
            min_tilt_deg: 8.0,
            tilt_step_deg: 2.0,
            time_limit_s: 10.0,
        };
        let p = plans(&args).expect("plans");
        let tilts: Vec<f64> = p.iter().map(|p| p.start_tilt_rad.to_degrees()).collect();
        let expected = [8.0, 8.0, -10.0, -10.0, 12.0, 12.0];
        for (t, e) in tilts.iter().zip(expected) {
            assert!((t - e).abs() < 1e-9, "{tilts:?}");
        }
        assert!(p[0].correction && !p[1].correction);
        let none = OrientationArgs { sweeps: 0, ..args };
        assert!(plans(&none).is_err());
    }
}
