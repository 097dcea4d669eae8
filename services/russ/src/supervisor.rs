//! `russ up`: start the configured services as processes and keep them alive.
//!
//! Each service runs in its own process group, so a terminal's Ctrl-C reaches only the
//! supervisor, which then stops the children in order (SIGTERM, then SIGKILL after the grace
//! period). Children also get SIGTERM from the kernel if the supervisor dies
//! (`PR_SET_PDEATHSIG`), so no service outlives it. A child is restarted according to its
//! policy with exponential backoff, killed and restarted when its heartbeats stop (for
//! `supervisor.heartbeat_timeout_ms`, or the service's own `heartbeat_timeout_ms`; the first
//! within `startup_grace_ms`, likewise), and given up
//! on after `max_restarts` restarts inside `restart_window_s`.

use crate::status::{ServiceStatus, SystemStatus, write_status};
use russ_config::{RestartPolicy, ServiceSpec};
use russ_core::latency::name_str;
use russ_ipc::{Domain, Ipc, ValueSubscriber, channels, remove_domain_files};
use russ_system::SystemConfig;
use std::collections::VecDeque;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use thiserror::Error;

const POLL: Duration = Duration::from_millis(20);
const STATUS_PERIOD: Duration = Duration::from_millis(200);

#[derive(Debug, Error)]
pub enum SupervisorError {
    #[error("--only names {0:?}, which the config does not define (defined: {1:?})")]
    UnknownService(String, Vec<String>),
    #[error("no service to start (all disabled or filtered out)")]
    NothingToStart,
    #[error("{0}")]
    Ipc(String),
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
    #[error(
        "domain {domain} is in use by the supervisor {} (lock {}): a second system would join \
         its channels; stop it first, or give this one another domain (system.domain or \
         RUSS_DOMAIN)",
        .pid.map_or("of another process".to_string(), |p| format!("pid {p}")),
        .lock.display()
    )]
    DomainInUse {
        domain: String,
        pid: Option<u32>,
        lock: PathBuf,
    },
    #[error("cannot take the domain lock {}: {source}", .lock.display())]
    DomainLock {
        lock: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// The machine-wide lock of an iceoryx2 domain: held by the one supervisor running a system
/// in it (an flock, released by the kernel however the holder ends), the holder's pid inside.
pub struct DomainLock {
    _file: std::fs::File,
}

impl DomainLock {
    /// `<temp dir>/russ-domain-<domain>.lock`: a domain's shared memory is machine-wide, so its
    /// lock is too, whatever run_dir a config names.
    pub fn path(domain: &str) -> PathBuf {
        std::env::temp_dir().join(format!("russ-domain-{domain}.lock"))
    }

    /// Takes the lock of `domain`, or says which supervisor holds it.
    pub fn acquire(domain: &str) -> Result<Self, SupervisorError> {
        use std::io::{Read, Seek, Write};
        let lock = Self::path(domain);
        let io = |source| SupervisorError::DomainLock {
            lock: lock.clone(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock)
            .map_err(io)?;
        // An advisory lock (flock) the kernel releases however the holder ends.
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                return Err(SupervisorError::DomainInUse {
                    domain: domain.to_string(),
                    pid: text.trim().parse().ok(),
                    lock,
                });
            }
            Err(std::fs::TryLockError::Error(source)) => return Err(io(source)),
        }
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        write!(file, "{}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(DomainLock { _file: file })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Running,
    Backoff,
    Exited,
    Failed,
    GaveUp,
}

impl State {
    fn name(self) -> &'static str {
        match self {
            State::Running => "running",
            State::Backoff => "backoff",
            State::Exited => "exited",
            State::Failed => "failed",
            State::GaveUp => "gave-up",
        }
    }
}

struct Supervised {
    name: String,
    spec: ServiceSpec,
    program: PathBuf,
    args: Vec<String>,
    child: Option<Child>,
    state: State,
    started: Instant,
    /// The last heartbeat whose progress count grew (or the first one).
    last_beat: Option<Instant>,
    /// The last heartbeat at all, and its progress count.
    last_any_beat: Option<(Instant, u64)>,
    restart_times: VecDeque<Instant>,
    restarts: u32,
    next_start: Instant,
    last_exit: Option<String>,
    /// Restart delays, copied from the supervisor section.
    backoff_initial_ms: u64,
    backoff_max_ms: u64,
}

/// Options of `russ up`.
pub struct UpOptions {
    pub config_path: PathBuf,
    pub only: Option<Vec<String>>,
    pub domain: Domain,
    /// Leave the operator display out.
    pub headless: bool,
}

/// The service that needs a graphical session.
pub const DISPLAY_SERVICE: &str = "display";

/// Whether the operator display can open its window here; if not, why.
pub fn graphical_session() -> Result<(), &'static str> {
    if std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty()) {
        Ok(())
    } else if std::env::var_os("WAYLAND_DISPLAY").is_some_and(|d| !d.is_empty()) {
        Err(
            "a Wayland session without X11 (DISPLAY is not set; the display needs X11 for \
             its window's position)",
        )
    } else {
        Err("no graphical session (DISPLAY is not set)")
    }
}

/// Whether `config` runs the operator display (where there is a graphical session).
pub fn display_enabled(config: &SystemConfig) -> bool {
    config
        .services
        .get(DISPLAY_SERVICE)
        .is_some_and(|s| s.enabled)
}

/// Why the operator display that `config` enables is left out of a system started with
/// `headless`; `None` when it runs, or when the config does not enable it.
pub fn display_left_out(config: &SystemConfig, headless: bool) -> Option<String> {
    if !display_enabled(config) {
        None
    } else if headless {
        Some("--headless".to_string())
    } else {
        graphical_session().err().map(str::to_string)
    }
}

/// Where the binary of service `name` lives: beside the running `russ`.
fn default_program(name: &str) -> PathBuf {
    let dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_default();
    dir.join(format!("russ-{name}"))
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => "ended".to_string(),
    }
}

/// Makes the child get SIGTERM when the thread that spawns it dies, however it dies (SIGKILL
/// included): without this a killed parent leaves its children running a system nobody
/// supervises. Spawn from a thread that lives as long as the child should.
pub(crate) fn terminate_with_parent(cmd: &mut Command) -> &mut Command {
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        })
    }
}

fn send_signal(child: &Child, signal: i32) {
    // SAFETY: kill(2) with a pid we spawned and have not reaped yet, so it cannot name another process.
    unsafe {
        libc::kill(child.id() as libc::pid_t, signal);
    }
}

pub struct Supervisor {
    config: SystemConfig,
    opts: UpOptions,
    services: Vec<Supervised>,
    shutdown: Arc<AtomicBool>,
    status_path: PathBuf,
    _domain_lock: DomainLock,
}

impl Supervisor {
    /// A supervisor for `config`; refuses a domain another supervisor runs a system in.
    pub fn new(config: SystemConfig, opts: UpOptions) -> Result<Self, SupervisorError> {
        let domain_lock = DomainLock::acquire(opts.domain.name())?;
        let defined: Vec<String> = config.services.keys().cloned().collect();
        if let Some(only) = &opts.only {
            for name in only {
                if !config.services.contains_key(name) {
                    return Err(SupervisorError::UnknownService(name.clone(), defined));
                }
            }
        }
        let now = Instant::now();
        // `--only` names what to start, the display included.
        let display_out = opts
            .only
            .is_none()
            .then(|| display_left_out(&config, opts.headless))
            .flatten();
        if let Some(why) = &display_out {
            eprintln!("russ up: {why}: the operator display is left out");
        }
        let services: Vec<Supervised> = config
            .services
            .iter()
            .filter(|(name, spec)| match &opts.only {
                Some(only) => only.contains(name),
                None => {
                    spec.enabled && !(display_out.is_some() && name.as_str() == DISPLAY_SERVICE)
                }
            })
            .map(|(name, spec)| {
                let (program, args) = match spec.command.split_first() {
                    Some((p, rest)) => (PathBuf::from(p), rest.to_vec()),
                    None => (default_program(name), Vec::new()),
                };
                Supervised {
                    name: name.clone(),
                    spec: spec.clone(),
                    program,
                    args,
                    child: None,
                    state: State::Backoff,
                    started: now,
                    last_beat: None,
                    last_any_beat: None,
                    restart_times: VecDeque::new(),
                    restarts: 0,
                    next_start: now,
                    last_exit: None,
                    backoff_initial_ms: config.supervisor.backoff_initial_ms,
                    backoff_max_ms: config.supervisor.backoff_max_ms,
                }
            })
            .collect();
        if services.is_empty() {
            return Err(SupervisorError::NothingToStart);
        }
        let shutdown = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(signal, Arc::clone(&shutdown))
                .map_err(SupervisorError::Signals)?;
        }
        let status_path = crate::status::status_path(&config.system.run_dir, opts.domain.name());
        Ok(Supervisor {
            config,
            opts,
            services,
            shutdown,
            status_path,
            _domain_lock: domain_lock,
        })
    }

    /// Runs until SIGINT/SIGTERM, then stops every child and cleans the domain's shared memory.
    pub fn run(mut self) -> Result<(), SupervisorError> {
        // Resources left by a previous run that was killed would otherwise make services open
        // stale state; removing dead nodes' resources is safe while live nodes use theirs.
        let cleaned = remove_domain_files(&self.opts.domain);
        if cleaned > 0 {
            eprintln!("russ up: removed the resources of {cleaned} dead iceoryx2 node(s)");
        }
        let ipc = Ipc::open(
            &format!("russ-supervisor-{}", std::process::id()),
            &self.opts.domain,
        )
        .map_err(|e| SupervisorError::Ipc(e.to_string()))?;
        let heartbeats = ipc
            .value_subscriber::<channels::Heartbeats>()
            .map_err(|e| SupervisorError::Ipc(e.to_string()))?;
        let mut last_status = Instant::now() - STATUS_PERIOD;
        while !self.shutdown.load(Ordering::Relaxed) {
            self.poll_heartbeats(&heartbeats);
            self.reap_and_watch();
            self.start_due();
            if last_status.elapsed() >= STATUS_PERIOD {
                self.write_status(true);
                last_status = Instant::now();
            }
            std::thread::sleep(POLL);
        }
        self.stop_all();
        drop(heartbeats);
        drop(ipc);
        // Children killed with SIGKILL leave their resources; clean them, then make sure.
        remove_domain_files(&self.opts.domain);
        let left = self.opts.domain.remove_leftover_files();
        if !left.is_empty() {
            eprintln!(
                "russ up: removed {} leftover iceoryx2 file(s) of domain {}",
                left.len(),
                self.opts.domain.name()
            );
        }
        self.write_status(false);
        Ok(())
    }

    fn poll_heartbeats(&mut self, heartbeats: &ValueSubscriber<channels::Heartbeats>) {
        let now = Instant::now();
        while let Ok(Some(beat)) = heartbeats.receive() {
            let name = name_str(&beat.service);
            if let Some(s) = self.services.iter_mut().find(|s| s.name == name)
                && s.child.as_ref().is_some_and(|c| c.id() == beat.pid)
            {
                // A beat whose work-loop count did not grow is no sign of life of that loop.
                let progressed = s.last_any_beat.is_none_or(|(_, p)| p != beat.progress);
                if progressed {
                    s.last_beat = Some(now);
                }
                s.last_any_beat = Some((now, beat.progress));
            }
        }
    }

    fn reap_and_watch(&mut self) {
        let default_timeout = self.config.supervisor.heartbeat_timeout_ms;
        let default_grace = self.config.supervisor.startup_grace_ms;
        for s in &mut self.services {
            let timeout =
                Duration::from_millis(s.spec.heartbeat_timeout_ms.unwrap_or(default_timeout));
            let grace = Duration::from_millis(s.spec.startup_grace_ms.unwrap_or(default_grace));
            let Some(child) = s.child.as_mut() else {
                continue;
            };
            match child.try_wait() {
                Ok(Some(status)) => {
                    s.child = None;
                    s.after_exit(describe(status), !status.success());
                }
                Ok(None) => {
                    let silent_for = match s.last_beat {
                        Some(t) => t.elapsed(),
                        None => s.started.elapsed().saturating_sub(grace),
                    };
                    let overdue = match s.last_beat {
                        Some(_) => silent_for > timeout,
                        None => s.started.elapsed() > grace,
                    };
                    if overdue {
                        send_signal(child, libc::SIGKILL);
                        let _ = child.wait();
                        s.child = None;
                        let beating = s
                            .last_any_beat
                            .is_some_and(|(at, _)| at.elapsed() <= timeout);
                        let why = if s.last_any_beat.is_none() {
                            format!(
                                "killed: no first heartbeat within its start-up grace of {} ms",
                                grace.as_millis()
                            )
                        } else if beating {
                            format!(
                                "killed: heartbeats, but its work loop made no progress for {} ms",
                                silent_for.max(timeout).as_millis()
                            )
                        } else {
                            format!(
                                "killed: no heartbeat for {} ms",
                                silent_for.max(timeout).as_millis()
                            )
                        };
                        s.after_exit(why, true);
                    }
                }
                Err(e) => eprintln!("russ up: {}: cannot query child: {e}", s.name),
            }
        }
    }

    fn start_due(&mut self) {
        let now = Instant::now();
        for s in &mut self.services {
            if s.state == State::Backoff && now >= s.next_start {
                s.spawn(&self.opts);
            }
        }
    }

    fn stop_all(&mut self) {
        for s in &self.services {
            if let Some(child) = &s.child {
                send_signal(child, libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_millis(self.config.supervisor.stop_grace_ms);
        loop {
            let mut alive = 0;
            for s in &mut self.services {
                if let Some(child) = s.child.as_mut() {
                    match child.try_wait() {
                        Ok(Some(status)) => {
                            s.last_exit = Some(describe(status));
                            s.child = None;
                            s.state = State::Exited;
                        }
                        _ => alive += 1,
                    }
                }
            }
            if alive == 0 {
                break;
            }
            if Instant::now() >= deadline {
                for s in &mut self.services {
                    if let Some(mut child) = s.child.take() {
                        eprintln!(
                            "russ up: {}: did not stop within the grace period; SIGKILL",
                            s.name
                        );
                        send_signal(&child, libc::SIGKILL);
                        let _ = child.wait();
                        s.last_exit = Some("killed after stop grace period".into());
                        s.state = State::Exited;
                    }
                }
                break;
            }
            std::thread::sleep(POLL);
        }
    }

    fn write_status(&self, running: bool) {
        let status = SystemStatus {
            supervisor_pid: std::process::id(),
            domain: self.opts.domain.name().to_string(),
            config: self.opts.config_path.display().to_string(),
            running,
            services: self
                .services
                .iter()
                .map(|s| ServiceStatus {
                    name: s.name.clone(),
                    pid: s.child.as_ref().map(Child::id),
                    state: s.state.name().to_string(),
                    restarts: s.restarts,
                    heartbeat_age_ms: s.last_beat.map(|t| t.elapsed().as_millis() as u64),
                    last_exit: s.last_exit.clone(),
                })
                .collect(),
        };
        if let Err(e) = write_status(&self.status_path, &status) {
            eprintln!("russ up: cannot write {}: {e}", self.status_path.display());
        }
    }
}

impl Supervised {
    fn spawn(&mut self, opts: &UpOptions) {
        let mut cmd = Command::new(&self.program);
        cmd.args(&self.args)
            .env("RUSS_CONFIG", &opts.config_path)
            .env("RUSS_DOMAIN", opts.domain.name())
            .env("RUSS_SERVICE", &self.name)
            .process_group(0);
        terminate_with_parent(&mut cmd);
        self.started = Instant::now();
        self.last_beat = None;
        self.last_any_beat = None;
        match cmd.spawn() {
            Ok(child) => {
                eprintln!("russ up: {} started (pid {})", self.name, child.id());
                self.child = Some(child);
                self.state = State::Running;
            }
            Err(e) => {
                let why = format!("cannot start {}: {e}", self.program.display());
                eprintln!("russ up: {}: {why}", self.name);
                // A missing binary will not appear by retrying quickly; back off like a crash.
                self.state = State::Failed;
                self.last_exit = Some(why.clone());
                self.schedule_restart(why);
            }
        }
    }

    /// Decides what happens after the child ended (`failed`: non-zero exit, signal or hang).
    fn after_exit(&mut self, why: String, failed: bool) {
        eprintln!("russ up: {}: {why}", self.name);
        self.last_exit = Some(why.clone());
        let restart = match self.spec.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failed,
            RestartPolicy::Always => true,
        };
        if !restart {
            self.state = if failed { State::Failed } else { State::Exited };
            return;
        }
        self.schedule_restart(why);
    }

    fn schedule_restart(&mut self, why: String) {
        let spec = &self.spec;
        let now = Instant::now();
        let window = Duration::from_secs(spec.restart_window_s);
        while self
            .restart_times
            .front()
            .is_some_and(|t| now.duration_since(*t) > window)
        {
            self.restart_times.pop_front();
        }
        if self.restart_times.len() >= spec.max_restarts as usize {
            let reason = format!(
                "gave up after {} restarts in {} s; last: {why}",
                spec.max_restarts, spec.restart_window_s
            );
            eprintln!("russ up: {}: {reason}", self.name);
            // `russ status` shows why the service is no longer restarted.
            self.last_exit = Some(reason);
            self.state = State::GaveUp;
            return;
        }
        let doublings = self.restart_times.len().min(20) as u32;
        let delay_ms = self
            .backoff_initial_ms
            .saturating_mul(1u64 << doublings)
            .min(self.backoff_max_ms);
        self.restart_times.push_back(now);
        self.restarts += 1;
        self.state = State::Backoff;
        self.next_start = now + Duration::from_millis(delay_ms);
    }
}
