//! The one run loop every service binary runs in.
//!
//! A service is a type that implements [`Service`]: it names itself, says which config
//! sections it reads, opens its channels and does one step of work at a time. Its binary is
//! `fn main() -> ExitCode { russ_service::run::<TheService>() }`. [`run`] does everything
//! around the work, the same way for every process:
//!
//! - arguments (clap): `--config FILE` (else `$RUSS_CONFIG`, else `config/sim.toml`) and
//!   `--run-for-s N`;
//! - the config: [`Common`] (system, sizes, the service's own supervision entry) and the
//!   service's own sections, nothing else (`docs/ARCHITECTURE.md`, crates);
//! - logs through `tracing` on stderr, one line each, `name: [warning: ]message`, filtered by
//!   `$RUSS_LOG` (default `info`); [`Reporter`] rate-limits repeated problems;
//! - SIGINT/SIGTERM handlers that only set a flag, the main thread pinned to the service's
//!   configured CPU, the process's iceoryx2 node;
//! - heartbeats to the supervisor (with the service's progress count, so a hung work loop is
//!   found even while this thread still beats) and the latency table about once a second;
//! - the service's counters line every [`COUNTERS_PERIOD`] and at the end;
//! - shutdown: [`Service::stop`] once the flag is set, the time is up or a step says it is done.
//!
//! Errors stay typed up to here: a service's open or step error is printed with its whole
//! `source()` chain, and the exit status says which phase failed (2: start-up, 1: while running).

use russ_config::{Common, ConfigError};
use russ_core::latency::{LatencyRecorder, fixed_name};
use russ_core::messages::Heartbeat;
use russ_core::monotonic_ns;
use russ_core::validate::Validate;
use russ_ipc::{ChannelOpenError, Domain, Ipc, IpcOpenError, ValuePublisher, channels};
use serde::de::DeserializeOwned;
use std::fmt;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use thiserror::Error;

mod log;
pub mod realtime;

pub use log::Reporter;

/// Heartbeats go out this often; the supervisor's timeout is much longer.
const HEARTBEAT_PERIOD_NS: u64 = 200_000_000;
/// Latency tables go out this often.
const LATENCY_PERIOD_NS: u64 = 1_000_000_000;

/// How often [`Service::counters`] is printed.
pub const COUNTERS_PERIOD: Duration = Duration::from_secs(10);

/// Longest a step should wait for input, so that signals, heartbeats and the time limit are
/// looked at often enough.
pub const STEP_WAIT: Duration = Duration::from_millis(50);

/// Declares a service's [`Service::Config`]: a struct of the config sections it reads, each a
/// top-level key of the file, deserialised with its own type's defaults and validated under
/// its key. Other top-level keys are other services' and are not looked at. (The calling crate
/// depends on `serde`, which the derive names.)
///
/// ```text
/// russ_service::sections! {
///     /// The sections the controller reads.
///     pub struct ControllerConfig { robot: RobotSection }
/// }
/// ```
#[macro_export]
macro_rules! sections {
    ($(#[$meta:meta])* $vis:vis struct $name:ident {
        $($(#[$field_meta:meta])* $field:ident : $ty:ty),+ $(,)?
    }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Default, serde::Deserialize)]
        #[serde(default)]
        $vis struct $name {
            $($(#[$field_meta])* pub $field: $ty),+
        }

        impl $crate::__private::Validate for $name {
            fn validate(&self, at: &str, p: &mut $crate::__private::Problems) {
                $($crate::__private::Validate::validate(&self.$field, &$crate::__private::key(at, stringify!($field)), p);)+
            }
        }
    };
}

#[doc(hidden)]
pub mod __private {
    pub use russ_core::validate::{Problems, Validate, key};
}

/// One service process.
pub trait Service: Sized {
    /// The service's name: its binary is `russ-<NAME>`, its supervision entry
    /// `[services.<NAME>]`, and every log line starts with it.
    const NAME: &'static str;
    /// The config sections this service reads besides [`Common`] (a struct of the section
    /// types of its libraries; other sections of the file are not its business).
    type Config: DeserializeOwned + Validate + fmt::Debug;
    /// Why the service could not start or had to stop.
    type Error: std::error::Error + 'static;

    /// Opens the service's channels and devices.
    fn open(ctx: &mut Context, config: Self::Config) -> Result<Self, Self::Error>;

    /// Does one unit of work, waiting at most about [`STEP_WAIT`] for input.
    fn step(&mut self, ctx: &mut Context) -> Result<Step, Self::Error>;

    /// The latency the service records, published about once a second.
    fn latency(&self) -> Option<&LatencyRecorder> {
        None
    }

    /// The count of work the service's real work loop has done, when that loop is another
    /// thread than the one that steps (the controller's 1 kHz loop). `None`: the steps.
    fn progress(&self) -> Option<u64> {
        None
    }

    /// A line of the service's counters, printed on stdout every [`COUNTERS_PERIOD`] and when
    /// the service stops.
    fn counters(&self) -> Option<String> {
        None
    }

    /// Ends the service.
    fn stop(self, _ctx: &mut Context) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// What a step asks of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Continue,
    /// The service's work is finished (a replay that reached its end).
    Done,
}

/// The arguments every service takes.
#[derive(Debug, clap::Parser)]
struct Args {
    /// The system config (default: `$RUSS_CONFIG`, else `config/sim.toml`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Stop after this many seconds (benchmarks, tests).
    #[arg(long)]
    run_for_s: Option<f64>,
}

/// Why a service could not start.
#[derive(Debug, Error)]
pub enum StartError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Ipc(#[from] IpcOpenError),
    #[error(transparent)]
    Channel(#[from] ChannelOpenError),
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
}

/// `$RUSS_CONFIG`, else the simulated default `config/sim.toml`.
pub fn default_config_path() -> PathBuf {
    std::env::var_os("RUSS_CONFIG")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("config/sim.toml"))
}

/// Runs the service `S` with the process's arguments until it is stopped; the whole of a
/// service binary's `main`.
pub fn run<S: Service>() -> ExitCode {
    let args = <Args as clap::Parser>::parse();
    log::init(S::NAME);
    let path = args.config.unwrap_or_else(default_config_path);
    let (mut ctx, config) = match Context::open::<S::Config>(S::NAME, path) {
        Ok(opened) => opened,
        Err(e) => return fail(S::NAME, "cannot start", &e, 2),
    };
    let mut service = match S::open(&mut ctx, config) {
        Ok(service) => service,
        Err(e) => return fail(S::NAME, "cannot start", &e, 2),
    };
    let deadline_ns = args
        .run_for_s
        .map(|s| monotonic_ns().saturating_add((s.max(0.0) * 1e9) as u64));
    let counters_period_ns = COUNTERS_PERIOD.as_nanos() as u64;
    let mut next_counters_ns = monotonic_ns() + counters_period_ns;
    while ctx.running() && deadline_ns.is_none_or(|d| monotonic_ns() < d) {
        match service.step(&mut ctx) {
            Ok(Step::Continue) => {}
            Ok(Step::Done) => break,
            Err(e) => {
                let code = fail(S::NAME, "stopped", &e, 1);
                let _ = service.stop(&mut ctx);
                return code;
            }
        }
        ctx.tick(service.latency(), service.progress());
        if monotonic_ns() >= next_counters_ns {
            if let Some(line) = service.counters() {
                println!("{line}");
            }
            next_counters_ns = monotonic_ns() + counters_period_ns;
        }
    }
    if let Some(line) = service.counters() {
        println!("{line}");
    }
    match service.stop(&mut ctx) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => fail(S::NAME, "stopped", &e, 1),
    }
}

/// Logs `error` with its causes and returns the exit status `code`.
fn fail(name: &str, what: &str, error: &(dyn std::error::Error + 'static), code: u8) -> ExitCode {
    let text = russ_core::error_chain(error);
    tracing::error!("{what}: {text}");
    // A service that fails before its subscriber exists (argument errors are clap's) still
    // says why on stderr.
    if !tracing::dispatcher::has_been_set() {
        eprintln!("{name}: {what}: {text}");
    }
    ExitCode::from(code)
}

/// What a running service has besides its own state: its shared config, its iceoryx2 node,
/// the shutdown flag and the supervisor's heartbeat.
pub struct Context {
    pub name: &'static str,
    /// The system, sizes and supervision sections of the config.
    pub common: Common,
    pub config_path: PathBuf,
    pub domain: Domain,
    pub ipc: Ipc,
    shutdown: Arc<AtomicBool>,
    heartbeat: ValuePublisher<channels::Heartbeats>,
    latency: ValuePublisher<channels::Latency>,
    beats: u64,
    next_beat_ns: u64,
    next_latency_ns: u64,
}

impl Context {
    /// Loads the config at `path` (the common sections and `C`), installs the signal handlers,
    /// pins the thread and opens the node of service `name`.
    pub fn open<C: DeserializeOwned + Validate>(
        name: &'static str,
        path: PathBuf,
    ) -> Result<(Self, C), StartError> {
        let common: Common = russ_config::load(&path)?;
        let config: C = russ_config::load(&path)?;
        let shutdown = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(signal, Arc::clone(&shutdown))
                .map_err(StartError::Signals)?;
        }
        if let Some(cpu) = common.services.get(name).and_then(|s| s.cpu) {
            pin_current_thread(name, cpu);
        }
        // Before any thread exists, so that every thread the service starts inherits it.
        if let Some(nice) = common.services.get(name).and_then(|s| s.nice) {
            set_nice(name, nice);
        }
        // `RUSS_DOMAIN` wins over the file so tests and parallel systems can share a config.
        let domain = match std::env::var("RUSS_DOMAIN") {
            Ok(d) => Domain::new(&d)?,
            Err(_) => Domain::new(&common.system.domain)?,
        };
        let ipc = Ipc::open(name, &domain)?;
        let heartbeat = ipc.value_publisher::<channels::Heartbeats>()?;
        let latency = ipc.value_publisher::<channels::Latency>()?;
        let ctx = Context {
            name,
            common,
            config_path: path,
            domain,
            ipc,
            shutdown,
            heartbeat,
            latency,
            beats: 0,
            next_beat_ns: 0,
            next_latency_ns: monotonic_ns() + LATENCY_PERIOD_NS,
        };
        Ok((ctx, config))
    }

    /// False once SIGTERM or SIGINT arrived.
    pub fn running(&self) -> bool {
        !self.shutdown.load(Ordering::Relaxed)
    }

    /// The flag the signal handlers set, for threads that must stop with the process.
    pub fn shutdown_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.shutdown)
    }

    /// The frame-to-command latency budget from the config, ns.
    pub fn budget_ns(&self) -> u64 {
        (self.common.system.budget_ms * 1e6) as u64
    }

    /// The CPU the config gives this service, if any.
    pub fn cpu(&self) -> Option<usize> {
        self.common.services.get(self.name).and_then(|s| s.cpu)
    }

    /// Sends a heartbeat when one is due and, with `latency`, the latency table about once a
    /// second. Never blocks. [`run`] calls it after every step; only a process with a loop of
    /// its own (a test peer) calls it itself.
    pub fn tick(&mut self, latency: Option<&LatencyRecorder>, progress: Option<u64>) {
        let now = monotonic_ns();
        if now >= self.next_beat_ns {
            self.beats += 1;
            let beat = Heartbeat {
                service: fixed_name(self.name),
                pid: std::process::id(),
                t_ns: now,
                count: self.beats,
                progress: progress.unwrap_or(self.beats),
            };
            // A lost heartbeat is caught by the supervisor's timeout; nothing to do here.
            let _ = self.heartbeat.send(beat);
            self.next_beat_ns = now + HEARTBEAT_PERIOD_NS;
        }
        if let Some(rec) = latency
            && now >= self.next_latency_ns
        {
            let _ = self
                .latency
                .send(rec.snapshot(self.name, std::process::id(), now));
            self.next_latency_ns = now + LATENCY_PERIOD_NS;
        }
    }
}

/// Lets the calling thread run on every core but `cpu` (one reserved for a real-time thread),
/// warning (not failing) where that leaves no core.
pub fn keep_off_cpu(what: &str, cpu: usize) -> bool {
    let cores: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .filter(|&id| id != cpu)
        .collect();
    // SAFETY: cpu_set_t is plain data; CPU_SET writes within it for ids below CPU_SETSIZE;
    // pid 0 is the calling thread.
    let ok = !cores.is_empty()
        && unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &id in cores.iter().filter(|&&id| id < libc::CPU_SETSIZE as usize) {
                libc::CPU_SET(id, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
    if !ok {
        tracing::warn!("cannot keep the {what} off CPU {cpu} on this machine");
    }
    ok
}

/// Sets the calling thread's nice value, warning (not failing) when it is refused: a lower
/// value needs CAP_SYS_NICE, and the service still runs without it.
pub fn set_nice(what: &str, nice: i32) -> bool {
    // SAFETY: setpriority has no memory preconditions; on Linux PRIO_PROCESS with who = 0 sets
    // the calling thread, which threads created after it inherit.
    let ok = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } == 0;
    if !ok {
        tracing::warn!(
            "cannot set the {what}'s nice value to {nice}: {}; running at the default",
            std::io::Error::last_os_error()
        );
    }
    ok
}

/// Pins the calling thread to `cpu`, warning (not failing) when the core does not exist here:
/// a config written for the lab PC must still run on a smaller machine.
pub fn pin_current_thread(what: &str, cpu: usize) -> bool {
    let ok = core_affinity::get_core_ids()
        .and_then(|ids| ids.into_iter().find(|c| c.id == cpu))
        .is_some_and(core_affinity::set_for_current);
    if !ok {
        tracing::warn!("cannot pin the {what} to CPU {cpu} on this machine; running unpinned");
    }
    ok
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    crate::sections! {
        struct TwoSections {
            sizes: russ_config::Sizes,
            system: russ_config::SystemSection,
        }
    }

    fn parse(text: &str) -> Result<TwoSections, russ_config::ConfigError> {
        russ_config::parse(text, Path::new("service.toml"))
    }

    #[test]
    fn a_service_reads_its_sections_strictly_and_leaves_the_others_alone() {
        let config = parse("[sizes]\nframe_width = 128\n[robot.link]\nwhatever = 1\n").unwrap();
        assert_eq!(config.sizes.frame_width, 128);
        assert_eq!(
            config.system.budget_ms, 36.0,
            "an absent section has its defaults"
        );
        let typo = parse("[sizes]\nframe_widht = 128\n")
            .unwrap_err()
            .to_string();
        assert!(typo.contains("frame_widht"), "{typo}");
        let range = parse("[sizes]\nframe_width = 8\n").unwrap_err().to_string();
        assert!(range.contains("`sizes.frame_width` = 8"), "{range}");
    }
}
