//! `russ bench`: `host` (how late the machine wakes a real-time thread, [`host`]),
//! `transport` (one hop between two processes, [`transport`]), `inference` (the models,
//! [`inference`]), `pipeline` (below) and `all` (each of them, bounded, into `BENCHMARKS.md`).
//!
//! `russ bench pipeline`: the whole simulated system under `russ up` for a set time, in each
//! estimator mode, scanning all the while (the scan is autostarted and started again whenever
//! it is done). It listens on the real channels and writes `pipeline.md` and `pipeline.json`:
//! the machine (CPU, cores, kernel, whether SCHED_FIFO and mlockall are granted), FRI session
//! drops, the robot's grading of the replies (on time, late, missing) and its own schedule
//! overruns, scans started and completed, every latency table (per stage, end-to-end with
//! budget misses, the controller loop's receive-to-send and period) and each service's
//! largest resident memory.
//!
//! Each run gets a generated config in the output folder, its own iceoryx2 domain and UDP
//! ports (as `russ experiment` does), so it neither disturbs nor is disturbed by another system.

pub mod host;
pub mod inference;
pub mod transport;

use crate::experiment::{System, free_udp_port, set_toml_key, toml_string};
use crate::status::{read_status, status_path};
use russ_core::latency::{FrameAccount, LatencySnapshot, name_str};
use russ_core::messages::{LinkHealth, ScanRequest};
use russ_core::monotonic_ns;
use russ_ipc::{Domain, Ipc, channels};
use russ_robot::control::ScanPhase;
use russ_robot::link::LinkConditionCounts;
use russ_system::SystemConfig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(clap::Subcommand)]
pub enum BenchCmd {
    /// The whole simulated system, both estimator modes: latency, FRI link, memory.
    Pipeline(PipelineArgs),
    /// One hop between two processes: iceoryx2, a Unix socket and UDP, 64 B to 4 MiB.
    Transport(transport::TransportArgs),
    /// The sending process of `russ bench transport` (started by it).
    #[command(hide = true)]
    TransportSend(transport::SendArgs),
    /// Inference latency of the estimator and segmenter models: variants, threads, providers.
    Inference(inference::InferenceArgs),
    /// One provider and thread count of `russ bench inference` (started by it).
    #[command(hide = true)]
    InferenceRun(inference::RunArgs),
    /// How late this machine wakes a SCHED_FIFO thread on a 1 ms schedule (the floor under
    /// every 1 kHz figure).
    Host(host::HostArgs),
    /// Every benchmark, bounded (about 20 minutes on 2 cores), into one BENCHMARKS.md.
    All(AllArgs),
}

#[derive(clap::Args)]
pub struct AllArgs {
    /// The base config (the simulated system).
    #[arg(long, default_value = "config/sim.toml")]
    pub config: PathBuf,
    /// How long each estimator mode of the pipeline benchmark runs, s.
    #[arg(long, default_value_t = 330.0)]
    pub pipeline_seconds: f64,
    /// How long the host measurement runs, s.
    #[arg(long, default_value_t = 20.0)]
    pub host_seconds: f64,
    /// Messages per transport case at 1 kHz (a tenth at 30 Hz).
    #[arg(long, default_value_t = 300)]
    pub transport_samples: usize,
    /// Model variants of the inference benchmark.
    #[arg(long, value_delimiter = ',', default_value = "lite,paper", value_parser = inference::parse_variant)]
    pub inference_variants: Vec<russ_infer::Variant>,
    /// Longest time one inference row may take, s (the paper models take seconds per run on
    /// a CPU: a few runs each is all that fits).
    #[arg(long, default_value_t = 12.0)]
    pub inference_max_seconds: f64,
    /// Folder for every benchmark's own files.
    #[arg(long, default_value = "bench-results")]
    pub out: PathBuf,
    /// The combined report.
    #[arg(long, default_value = "BENCHMARKS.md")]
    pub benchmarks: PathBuf,
}

#[derive(clap::Args)]
pub struct PipelineArgs {
    /// The base config (the simulated system).
    #[arg(long, default_value = "config/sim.toml")]
    pub config: PathBuf,
    /// How long each estimator mode runs, s.
    #[arg(long, default_value_t = 600.0)]
    pub seconds: f64,
    /// Which estimator modes to run: heuristic, model or both.
    #[arg(long, default_value = "both")]
    pub estimator: String,
    /// Folder for pipeline.md, pipeline.json and each run's config and log.
    #[arg(long, default_value = "bench-results")]
    pub out: PathBuf,
}

/// The machine a benchmark ran on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
    pub kernel: String,
    /// This process could switch a thread to SCHED_FIFO.
    pub sched_fifo_granted: bool,
    /// mlockall is permitted (root or an unlimited memlock limit).
    pub mlockall_granted: bool,
}

impl Machine {
    pub fn probe() -> Machine {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = cpuinfo
            .lines()
            .find_map(|l| l.strip_prefix("model name"))
            .and_then(|l| l.split_once(':'))
            .map_or_else(|| "unknown".into(), |(_, v)| v.trim().to_string());
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .map_or_else(|_| "unknown".into(), |k| k.trim().to_string());
        let sched_fifo_granted = std::thread::spawn(|| {
            let param = libc::sched_param { sched_priority: 1 };
            // SAFETY: a valid sched_param for this short-lived thread only.
            unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
        })
        .join()
        .unwrap_or(false);
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit fills the struct it is given; geteuid has no preconditions.
        let mlockall_granted = unsafe {
            libc::geteuid() == 0
                || (libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) == 0
                    && limit.rlim_cur == libc::RLIM_INFINITY)
        };
        Machine {
            cpu,
            cores: std::thread::available_parallelism().map_or(0, |n| n.get()),
            kernel,
            sched_fifo_granted,
            mlockall_granted,
        }
    }

    pub fn markdown(&self) -> String {
        format!(
            "Machine: {} ({} cores), Linux {}; SCHED_FIFO {}, mlockall {}.\n",
            self.cpu,
            self.cores,
            self.kernel,
            if self.sched_fifo_granted {
                "granted"
            } else {
                "not granted"
            },
            if self.mlockall_granted {
                "granted"
            } else {
                "not granted"
            },
        )
    }
}

/// One latency row as measured.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub process: String,
    pub row: String,
    pub count: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub misses: u64,
}

/// The frame account of a run: captured = commanded + late + dropped + in flight.
#[derive(Debug, Clone, Serialize)]
pub struct Frames {
    pub captured: u64,
    pub commanded: u64,
    pub late: u64,
    pub dropped: u64,
    /// `{process} {reason}` -> frames.
    pub dropped_by: BTreeMap<String, u64>,
    pub in_flight: i64,
    /// The account in one line, as `russ latency` prints it.
    pub line: String,
}

impl Frames {
    fn of(account: &FrameAccount) -> Frames {
        Frames {
            captured: account.captured,
            commanded: account.commanded,
            late: account.late,
            dropped: account.dropped_total(),
            dropped_by: account
                .dropped
                .iter()
                .map(|(process, reason, n)| (format!("{process} {}", reason.name()), *n))
                .collect(),
            in_flight: account.in_flight(),
            line: account.line(),
        }
    }
}

/// One estimator mode's run.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineRun {
    pub estimator: String,
    pub seconds: f64,
    /// Times the robot's session left COMMANDING_ACTIVE (robot-sim's count).
    pub session_drops: u64,
    pub replies_on_time: u64,
    pub replies_late: u64,
    pub replies_missing: u64,
    /// Late or missing among the replies the robot expected, %.
    pub bad_reply_percent: f64,
    pub robot_schedule_overruns: u64,
    pub scans_started: u64,
    pub scans_completed: u64,
    pub controller_link_conditions: String,
    pub robot_link_conditions: String,
    pub latency: Vec<Row>,
    /// Where the captured frames ended (`docs/ARCHITECTURE.md`, Frame accounting).
    pub frames: Frames,
    /// CPU time the hypervisor took from this machine's vCPUs during the run (/proc/stat
    /// steal), % of all CPU time: stalls no scheduling inside the machine can prevent.
    pub host_steal_percent: f64,
    /// Largest resident memory seen per service, MiB.
    pub resident_mib: BTreeMap<String, f64>,
    /// Why the run ended early, if it did.
    pub failure: Option<String>,
}

/// `russ bench ...`.
pub fn run(cmd: BenchCmd) -> Result<(), crate::CliError> {
    match cmd {
        BenchCmd::Pipeline(args) => run_pipeline(&args).map(|_| ()),
        BenchCmd::Transport(args) => transport::run(&args).map(|_| ()),
        BenchCmd::TransportSend(args) => transport::send(&args),
        BenchCmd::Inference(args) => inference::run(&args).map(|_| ()),
        BenchCmd::InferenceRun(args) => inference::run_one(&args),
        BenchCmd::Host(args) => host::run(&args).map(|_| ()),
        BenchCmd::All(args) => run_all(&args),
    }
}

/// `russ bench all`: transport, inference and pipeline with bounds that keep the whole run
/// near 20 minutes on 2 cores, then one BENCHMARKS.md made of their tables.
fn run_all(args: &AllArgs) -> Result<(), crate::CliError> {
    let started = Instant::now();
    host::run(&host::HostArgs {
        seconds: args.host_seconds,
        out: args.out.clone(),
    })?;
    let transport = transport::TransportArgs {
        samples: args.transport_samples,
        sizes: None,
        out: args.out.clone(),
    };
    transport::run(&transport)?;
    let inference = inference::InferenceArgs {
        config: args.config.clone(),
        runs: 200,
        warmup: 10,
        threads: vec![1, 2],
        variants: args.inference_variants.clone(),
        models: None,
        max_seconds: args.inference_max_seconds,
        out: args.out.clone(),
    };
    inference::run(&inference)?;
    let pipeline = PipelineArgs {
        config: args.config.clone(),
        seconds: args.pipeline_seconds,
        estimator: "both".into(),
        out: args.out.clone(),
    };
    run_pipeline(&pipeline)?;
    let mut md = format!(
        "# Benchmarks\n\nWritten by `russ bench all --config {} --pipeline-seconds {} \
         --host-seconds {} --transport-samples {} --inference-variants {} \
         --inference-max-seconds {} --out {}` at {}, in {:.1} min. Each section below is one \
         benchmark's own report (`{}/*.md`, with JSON beside it).\n",
        args.config.display(),
        args.pipeline_seconds,
        args.host_seconds,
        args.transport_samples,
        args.inference_variants
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(","),
        args.inference_max_seconds,
        args.out.display(),
        humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
        started.elapsed().as_secs_f64() / 60.0,
        args.out.display(),
    );
    for name in ["host.md", "pipeline.md", "inference.md", "transport.md"] {
        let path = args.out.join(name);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        // One level down: each report's title becomes a section of this file.
        md.push('\n');
        for line in text.lines() {
            if line.starts_with('#') {
                md.push('#');
            }
            md.push_str(line);
            md.push('\n');
        }
    }
    std::fs::write(&args.benchmarks, &md)
        .map_err(|e| format!("{}: {e}", args.benchmarks.display()))?;
    println!("bench all: wrote {}", args.benchmarks.display());
    Ok(())
}

/// Runs the pipeline benchmark and writes its files; returns the runs.
pub fn run_pipeline(args: &PipelineArgs) -> Result<Vec<PipelineRun>, crate::CliError> {
    let modes: Vec<&str> = match args.estimator.as_str() {
        "both" => vec!["heuristic", "model"],
        "heuristic" => vec!["heuristic"],
        "model" => vec!["model"],
        other => return Err(format!("--estimator {other:?}: heuristic, model or both").into()),
    };
    if args.seconds.is_nan() || args.seconds < 1.0 {
        return Err(format!("--seconds {}: at least 1", args.seconds).into());
    }
    let base_text = std::fs::read_to_string(&args.config)
        .map_err(|e| format!("{}: {e}", args.config.display()))?;
    let base = SystemConfig::parse(&base_text, &args.config)?;
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let out = std::fs::canonicalize(&args.out)?;
    let russ = std::env::current_exe().map_err(|e| format!("cannot find russ: {e}"))?;
    let machine = Machine::probe();
    let mut runs = Vec::new();
    for mode in modes {
        println!("bench pipeline: estimator {mode}, {} s ...", args.seconds);
        let run = run_mode(&russ, &base_text, &base, mode, args.seconds, &out)?;
        println!(
            "  session drops {}, bad replies {:.3} %, scans {} / {}, {}",
            run.session_drops,
            run.bad_reply_percent,
            run.scans_completed,
            run.scans_started,
            run.failure.as_deref().unwrap_or("ok")
        );
        runs.push(run);
    }
    let command = format!(
        "russ bench pipeline --config {} --seconds {} --estimator {} --out {}",
        args.config.display(),
        args.seconds,
        args.estimator,
        args.out.display()
    );
    let markdown = pipeline_markdown(&machine, &command, &runs);
    let json = serde_json::json!({
        "command": command,
        "machine": machine,
        "runs": runs,
    });
    write_report(&out, "pipeline", &markdown, &json)?;
    print!("\n{markdown}");
    Ok(runs)
}

/// Writes a benchmark's `NAME.md` and `NAME.json` into `out`.
fn write_report(
    out: &Path,
    name: &str,
    markdown: &str,
    json: &impl Serialize,
) -> Result<(), crate::CliError> {
    let json = serde_json::to_string_pretty(json)?;
    for (file, text) in [
        (format!("{name}.md"), markdown),
        (format!("{name}.json"), &json),
    ] {
        let path = out.join(file);
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

fn run_mode(
    russ: &Path,
    base_text: &str,
    base: &SystemConfig,
    mode: &str,
    seconds: f64,
    out: &Path,
) -> Result<PipelineRun, crate::CliError> {
    let run_dir = out.join(format!("run-{mode}"));
    std::fs::create_dir_all(&run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
    let domain = format!("bench-{}-{mode}", std::process::id());
    let mut text = base_text.to_string();
    let mut set = |table: &str, key: &str, value: String| {
        text = set_toml_key(&text, table, key, &value);
    };
    set("system", "domain", toml_string(&domain));
    set(
        "system",
        "run_dir",
        toml_string(&run_dir.display().to_string()),
    );
    let port = |what| free_udp_port().map_err(|e| format!("{what}: {e}"));
    set(
        "robot.link",
        "controller_address",
        toml_string(&format!("127.0.0.1:{}", port("controller")?)),
    );
    set(
        "robot.link",
        "robot_address",
        toml_string(&format!("127.0.0.1:{}", port("robot")?)),
    );
    set("robot.controller", "autostart_scan", "true".into());
    set("models", "estimator", toml_string(mode));
    if let Ok(manifest) = std::fs::canonicalize(&base.models.runtime.manifest) {
        set(
            "models.runtime",
            "manifest",
            toml_string(&manifest.display().to_string()),
        );
    }
    let config_path = run_dir.join("config.toml");
    let config = SystemConfig::parse(&text, &config_path)?;
    let estimator = match config.models.estimator {
        russ_perception::EstimatorMode::Model => "model",
        russ_perception::EstimatorMode::Heuristic => "heuristic",
    };
    if estimator != mode || !config.robot.controller.autostart_scan {
        return Err(format!(
            "the generated config {} does not hold the benchmark's settings",
            config_path.display()
        )
        .into());
    }
    std::fs::write(&config_path, &text).map_err(|e| format!("{}: {e}", config_path.display()))?;
    let domain_handle = Domain::new(&domain)?;
    let ipc = Ipc::open(
        &format!("russ-bench-{}", std::process::id()),
        &domain_handle,
    )?;
    let latency = ipc.value_subscriber::<channels::Latency>()?;
    let health = ipc.value_subscriber::<channels::LinkHealths>()?;
    let states = ipc.value_subscriber::<channels::RobotStates>()?;
    let requests = ipc.value_publisher::<channels::ScanRequests>()?;
    let log = run_dir.join("russ-up.log");
    let mut system = System::start(russ, &config_path, &domain, &log, true)?;

    let mut tables: BTreeMap<(String, u32), LatencySnapshot> = BTreeMap::new();
    let mut ends: BTreeMap<u8, LinkHealth> = BTreeMap::new();
    let mut resident: BTreeMap<String, f64> = BTreeMap::new();
    let (mut scans_started, mut scans_completed) = (0u64, 0u64);
    let mut last_phase = None;
    let mut failure = None;
    let status_file = status_path(&config.system.run_dir, &domain);
    let cpu_before = cpu_times();
    let started = Instant::now();
    let mut next_sample = started;
    while started.elapsed().as_secs_f64() < seconds {
        if let Some(status) = system.exited() {
            failure = Some(format!(
                "russ up exited early ({status}); see {}",
                log.display()
            ));
            break;
        }
        while let Ok(Some(snapshot)) = latency.receive() {
            let key = (name_str(&snapshot.process).to_string(), snapshot.pid);
            tables.insert(key, snapshot);
        }
        while let Ok(Some(h)) = health.receive() {
            ends.insert(h.side, h);
        }
        while let Ok(Some(state)) = states.receive() {
            let phase = ScanPhase::from_code(state.scan_state);
            if phase != last_phase {
                match phase {
                    Some(ScanPhase::Approach) => scans_started += 1,
                    Some(ScanPhase::Done) => {
                        scans_completed += 1;
                        // Keep the system scanning for the whole run.
                        let _ = requests.send(ScanRequest {
                            t_ns: monotonic_ns(),
                            kind: ScanRequest::START,
                        });
                    }
                    _ => {}
                }
                last_phase = phase;
            }
        }
        if Instant::now() >= next_sample {
            if let Ok(status) = read_status(&status_file) {
                for service in status.services {
                    if let Some(mib) = service.pid.and_then(resident_mib) {
                        let slot = resident.entry(service.name).or_insert(0.0);
                        *slot = slot.max(mib);
                    }
                }
            }
            next_sample = Instant::now() + Duration::from_secs(1);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let elapsed = started.elapsed().as_secs_f64();
    let host_steal_percent = match (cpu_before, cpu_times()) {
        (Some((total0, steal0)), Some((total1, steal1))) if total1 > total0 => {
            100.0 * (steal1 - steal0) as f64 / (total1 - total0) as f64
        }
        _ => f64::NAN,
    };
    // This process's ports go first: stopping, the supervisor removes the domain's files.
    drop((latency, health, states, requests, ipc));
    system.stop();

    let robot = ends.get(&LinkHealth::ROBOT).copied().unwrap_or_default();
    let client = ends.get(&LinkHealth::CLIENT).copied().unwrap_or_default();
    let expected = robot.replies_on_time + robot.replies_late + robot.replies_missing;
    let bad = robot.replies_late + robot.replies_missing;
    let ms = |ns: u64| ns as f64 * 1e-6;
    // One process, one snapshot: a service restarted during the run has an older one too.
    let mut newest: BTreeMap<&str, &LatencySnapshot> = BTreeMap::new();
    for ((process, _), snapshot) in &tables {
        let slot = newest.entry(process.as_str()).or_insert(snapshot);
        if snapshot.t_ns > slot.t_ns {
            *slot = snapshot;
        }
    }
    let newest: Vec<LatencySnapshot> = newest.into_values().copied().collect();
    let frames = Frames::of(&FrameAccount::of(&newest));
    let latency_rows = tables
        .iter()
        .flat_map(|((process, _), snapshot)| {
            snapshot.rows().iter().map(move |r| Row {
                process: process.clone(),
                row: name_str(&r.name).to_string(),
                count: r.count,
                p50_ms: ms(r.p50_ns),
                p99_ms: ms(r.p99_ns),
                max_ms: ms(r.max_ns),
                misses: r.misses,
            })
        })
        .collect();
    Ok(PipelineRun {
        estimator: mode.to_string(),
        seconds: elapsed,
        session_drops: robot.session_drops,
        replies_on_time: robot.replies_on_time,
        replies_late: robot.replies_late,
        replies_missing: robot.replies_missing,
        bad_reply_percent: if expected == 0 {
            f64::NAN
        } else {
            100.0 * bad as f64 / expected as f64
        },
        robot_schedule_overruns: robot.schedule_overruns,
        scans_started,
        scans_completed,
        controller_link_conditions: LinkConditionCounts::from_slots(client.counts).summary(),
        robot_link_conditions: LinkConditionCounts::from_slots(robot.counts).summary(),
        latency: latency_rows,
        frames,
        host_steal_percent,
        resident_mib: resident,
        failure,
    })
}

/// All CPU time and the steal part of it so far, in ticks (the `cpu` line of /proc/stat).
fn cpu_times() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let fields: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|f| f.parse().ok())
        .collect();
    // user nice system idle iowait irq softirq steal ...
    Some((fields.iter().take(8).sum(), *fields.get(7)?))
}

/// VmRSS of a process, MiB.
fn resident_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kib: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some(kib / 1024.0)
}

fn pipeline_markdown(machine: &Machine, command: &str, runs: &[PipelineRun]) -> String {
    let mut md = format!(
        "# Pipeline benchmark\n\n`{command}`\n\n{}\n",
        machine.markdown()
    );
    let _ = writeln!(
        md,
        "| estimator | s | session drops | late / missing replies | bad % | robot-sim overruns | scans done / started | end-to-end p50 / p99 / max ms | budget misses | frames captured / commanded / late / dropped | fri recv->send p99 ms | fri period p99 ms | host steal % |"
    );
    let _ = writeln!(
        md,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for run in runs {
        let find = |process: &str, row: &str| {
            run.latency
                .iter()
                .find(|r| r.process == process && r.row == row)
        };
        let e2e = find("controller", "end-to-end");
        let _ = writeln!(
            md,
            "| {} | {:.0} | {} | {} / {} | {:.3} | {} | {} / {} | {} | {} | {} / {} / {} / {} | {} | {} | {:.2} |",
            run.estimator,
            run.seconds,
            run.session_drops,
            run.replies_late,
            run.replies_missing,
            run.bad_reply_percent,
            run.robot_schedule_overruns,
            run.scans_completed,
            run.scans_started,
            e2e.map_or("-".into(), |r| format!(
                "{:.1} / {:.1} / {:.1}",
                r.p50_ms, r.p99_ms, r.max_ms
            )),
            e2e.map_or("-".into(), |r| format!("{} of {}", r.misses, r.count)),
            run.frames.captured,
            run.frames.commanded,
            run.frames.late,
            run.frames.dropped,
            find("controller-loop", "fri recv->send")
                .map_or("-".into(), |r| format!("{:.3}", r.p99_ms)),
            find("controller-loop", "fri period")
                .map_or("-".into(), |r| format!("{:.3}", r.p99_ms)),
            run.host_steal_percent,
        );
    }
    for run in runs {
        let _ = writeln!(
            md,
            "\n## estimator {}\n\nLink conditions: controller {}; robot-sim {}.{}\n\n{}.\n\n| process | row | count | p50 ms | p99 ms | max ms | over budget |\n|---|---|---:|---:|---:|---:|---:|",
            run.estimator,
            run.controller_link_conditions,
            run.robot_link_conditions,
            run.failure
                .as_ref()
                .map_or(String::new(), |f| format!(" Ended early: {f}.")),
            run.frames.line,
        );
        for r in &run.latency {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {} |",
                r.process, r.row, r.count, r.p50_ms, r.p99_ms, r.max_ms, r.misses
            );
        }
        let memory: Vec<String> = run
            .resident_mib
            .iter()
            .map(|(name, mib)| format!("{name} {mib:.0}"))
            .collect();
        let _ = writeln!(
            md,
            "\nResident memory, largest seen, MiB: {}.",
            memory.join(", ")
        );
    }
    md
}
