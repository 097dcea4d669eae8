//! `russ`: the command-line front of gaze-russ.

use clap::{Parser, Subcommand};
use russ_core::latency::{LatencySnapshot, format_table, name_str};
use russ_ipc::{Domain, Ipc, channels};
use russ_service::default_config_path;
use russ_system::SystemConfig;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "russ",
    version,
    about = "Gaze-guided robotic ultrasound: run, supervise and inspect the system"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Validate a config file and open every model it loads: exit 0, or print every problem
    /// and exit 1.
    Check {
        #[arg(long)]
        config: PathBuf,
    },
    /// The channel graph of a config's services: who publishes and who subscribes to each
    /// channel (optional subscriptions in brackets); `--dot FILE` also writes it for Graphviz.
    Graph {
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        dot: Option<PathBuf>,
    },
    /// Start the configured services and supervise them until SIGINT/SIGTERM.
    Up {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Comma-separated service names to start (default: every enabled service).
        #[arg(long, value_delimiter = ',')]
        only: Option<Vec<String>>,
        /// Leave the operator display out (it is also left out without a graphical session).
        #[arg(long)]
        headless: bool,
    },
    /// Each service's pid, state, restart count and heartbeat age, and the FRI link
    /// conditions of the controller and robot-sim.
    Status {
        #[arg(long)]
        config: Option<PathBuf>,
        /// How long to listen for the link conditions (published once a second), ms.
        #[arg(long, default_value_t = 1200)]
        link_ms: u64,
    },
    /// Ask the running operator display for what its window shows, as a PNG.
    Display {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where to write it.
        #[arg(long)]
        snapshot: PathBuf,
        /// How long to wait for the display's answer, ms.
        #[arg(long, default_value_t = 3000)]
        timeout_ms: u64,
    },
    /// The live latency table of every running stage.
    Latency {
        #[arg(long)]
        config: Option<PathBuf>,
        /// How long to listen for the services' tables, ms.
        #[arg(long, default_value_t = 1500)]
        listen_ms: u64,
    },
    /// The main job: start the simulated system, perform one whole scan, stop, and summarise.
    Demo(russ::demo::DemoArgs),
    /// The scan report of a recording: `OUT/report.html`, `OUT/summary.json`, the plots.
    Report {
        /// A recording of russ-recorder or `russ record`.
        recording: PathBuf,
        /// Where the report goes (default: beside the recording, `<name>-report/`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Feed a recording's frames and gaze back through the perception chain, record the new
    /// outputs, and compare the masks with the recorded ones.
    Replay(russ::replay::ReplayArgs),
    /// Record a running system's channels to an MCAP file until SIGINT (or `--seconds`).
    Record {
        #[arg(long)]
        config: Option<PathBuf>,
        /// The MCAP file to write.
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        seconds: Option<f64>,
        /// Also serve the channels live on this address over the Foxglove WebSocket protocol.
        #[arg(long, num_args = 0..=1, default_missing_value = russ::demo::LIVE_ADDRESS)]
        live: Option<std::net::SocketAddr>,
    },
    /// Drive the controller's scan (`russ scan start|stop|status`).
    Scan(russ::scan::ScanArgs),
    /// The operator's actions at the (simulated) robot: `russ robot start-overlay|stop-overlay|ack`.
    Robot(russ::robot_cmd::RobotArgs),
    /// Simulator tools (`russ sim compare`).
    #[command(subcommand)]
    Sim(russ::sim_cmd::SimCmd),
    /// Datasets (`russ dataset sim`).
    #[command(subcommand)]
    Dataset(russ::dataset_cmd::DatasetCmd),
    /// Gaze tools (`russ gaze plot`, `russ gaze pseudo-heatmap`).
    #[command(subcommand)]
    Gaze(russ::gaze_cmd::GazeCmd),
    /// Closed-loop experiments on the simulated system (`russ experiment orientation`).
    #[command(subcommand)]
    Experiment(russ::experiment::ExperimentCmd),
    /// Evaluations (`russ eval seg`: Table I Dice; `russ eval estimator`: switches, glances).
    #[command(subcommand)]
    Eval(russ::eval::EvalCmd),
    /// Benchmarks of the running system (`russ bench pipeline`).
    #[command(subcommand)]
    Bench(russ::bench::BenchCmd),
}

fn load(config: Option<PathBuf>) -> Result<(SystemConfig, PathBuf, Domain), russ::CliError> {
    let path = match config {
        Some(p) => p,
        None => default_config_path(),
    };
    let cfg = SystemConfig::load(&path)?;
    let domain = match std::env::var("RUSS_DOMAIN") {
        Ok(d) => Domain::new(&d),
        Err(_) => Domain::new(&cfg.system.domain),
    }?;
    Ok((cfg, path, domain))
}

fn run(cli: Cli) -> Result<(), russ::CliError> {
    match cli.command {
        Cmd::Scan(args) => {
            load(args.config.clone()).and_then(|(_, _, d)| russ::scan::run(&args, &d))
        }
        Cmd::Robot(args) => {
            load(args.config.clone()).and_then(|(_, _, d)| russ::robot_cmd::run(&args, &d))
        }
        Cmd::Demo(args) => russ::demo::run(&args),
        Cmd::Replay(args) => {
            let replayed = russ::replay::run(&args)?;
            println!("russ replay: {}", replayed.masks);
            println!("  recording: {}", replayed.recording.display());
            Ok(())
        }
        Cmd::Record {
            config,
            out,
            seconds,
            live,
        } => {
            let (cfg, path, domain) = load(config)?;
            println!(
                "{}",
                russ::record::run(&cfg, &path, &domain, &out, seconds, live)?
            );
            Ok(())
        }
        Cmd::Report { recording, out } => {
            let out = out.unwrap_or_else(|| {
                let stem = recording.file_stem().unwrap_or_default().to_string_lossy();
                recording.with_file_name(format!("{stem}-report"))
            });
            let report = russ::report::make(&recording, &out, russ::report::Extras::default())?;
            println!("{}", russ::report::summary_lines(&report.summary));
            println!("report: {}", report.html.display());
            println!("summary: {}", report.summary_json.display());
            Ok(())
        }
        Cmd::Sim(cmd) => russ::sim_cmd::run_sim(cmd),
        Cmd::Dataset(cmd) => russ::dataset_cmd::run_dataset(cmd),
        Cmd::Gaze(cmd) => russ::gaze_cmd::run(cmd),
        Cmd::Experiment(cmd) => Ok(russ::experiment::run(cmd)?),
        Cmd::Eval(cmd) => russ::eval::run(cmd),
        Cmd::Bench(cmd) => russ::bench::run(cmd),
        Cmd::Check { config } => {
            for line in russ::check_cmd::run(&config)? {
                println!("{line}");
            }
            Ok(())
        }
        Cmd::Graph { config, dot } => {
            let (cfg, _, _) = load(config)?;
            let graph = cfg.channel_graph();
            print!("{}", graph.text());
            if let Some(path) = dot {
                std::fs::write(&path, graph.dot())
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            }
            for problem in graph.problems() {
                eprintln!("russ graph: problem: {problem}");
            }
            Ok(())
        }
        Cmd::Up {
            config,
            only,
            headless,
        } => {
            let (cfg, config_path, domain) = load(config)?;
            let config_path = std::fs::canonicalize(&config_path).unwrap_or(config_path);
            let opts = russ::supervisor::UpOptions {
                config_path,
                only,
                domain,
                headless,
            };
            Ok(russ::supervisor::Supervisor::new(cfg, opts).and_then(|s| s.run())?)
        }
        Cmd::Status { config, link_ms } => {
            let (cfg, _, domain) = load(config)?;
            let path = russ::status::status_path(&cfg.system.run_dir, domain.name());
            let status = russ::status::read_status(&path).map_err(|e| {
                format!(
                    "{}: {e} (is `russ up` running for domain {}?)",
                    path.display(),
                    domain.name()
                )
            })?;
            // SAFETY: signal 0 only checks that the pid exists.
            let alive = unsafe { libc::kill(status.supervisor_pid as libc::pid_t, 0) } == 0;
            print!("{}", russ::status::format_status(&status, alive));
            if status.running && alive {
                let health =
                    russ::robot_cmd::read_link_health(&domain, Duration::from_millis(link_ms))?;
                print!("{}", russ::robot_cmd::format_link_health(&health));
            }
            Ok(())
        }
        Cmd::Display {
            config,
            snapshot,
            timeout_ms,
        } => {
            let (_, _, domain) = load(config)?;
            let ipc = Ipc::open(&format!("russ-display-{}", std::process::id()), &domain)?;
            let timeout = Duration::from_millis(timeout_ms);
            println!("{}", russ::display_cmd::snapshot(&ipc, &snapshot, timeout)?);
            Ok(())
        }
        Cmd::Latency { config, listen_ms } => {
            let (_, _, domain) = load(config)?;
            let ipc = Ipc::open(&format!("russ-latency-{}", std::process::id()), &domain)?;
            let sub = ipc.value_subscriber::<channels::Latency>()?;
            let mut newest: Vec<LatencySnapshot> = Vec::new();
            let deadline = Instant::now() + Duration::from_millis(listen_ms);
            while Instant::now() < deadline {
                while let Some(snap) = sub.receive()? {
                    match newest
                        .iter_mut()
                        .find(|s| s.pid == snap.pid && s.process == snap.process)
                    {
                        Some(slot) => *slot = snap,
                        None => newest.push(snap),
                    }
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            if newest.is_empty() {
                return Err(format!(
                    "no latency tables received in {listen_ms} ms (domain {})",
                    domain.name()
                )
                .into());
            }
            newest.sort_by(|a, b| name_str(&a.process).cmp(name_str(&b.process)));
            print!("{}", format_table(&newest));
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("russ: {}", russ_core::error_chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
