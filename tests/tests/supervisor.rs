//! `russ up` with helper services that crash, hang and ignore SIGTERM.

use russ_ipc::Domain;
use russ_tests::{Peer, bin, pid_alive, unique_domain};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(30);

struct System {
    _dir: tempfile::TempDir,
    config: std::path::PathBuf,
    run_dir: std::path::PathBuf,
    domain: String,
}

/// Writes a config with one fake service per `(name, mode, after_ms, extra)`.
fn system(tag: &str, services: &[(&str, &str, u64, &str)]) -> System {
    let dir = tempfile::tempdir().unwrap();
    let domain = unique_domain(tag);
    let run_dir = dir.path().join("run");
    let fake = bin("fake_service");
    let mut text = format!(
        "[system]\ndomain = \"{domain}\"\nrun_dir = \"{}\"\n\n[supervisor]\nheartbeat_timeout_ms = 600\nstartup_grace_ms = 3000\nstop_grace_ms = 1000\nbackoff_initial_ms = 50\nbackoff_max_ms = 200\n",
        run_dir.display()
    );
    for (name, mode, after, extra) in services {
        text += &format!(
            "\n[services.{name}]\ncommand = [\"{}\", \"{mode}\", \"{after}\"]\n{extra}\n",
            fake.display()
        );
    }
    let config = dir.path().join("system.toml");
    std::fs::write(&config, text).unwrap();
    System {
        _dir: dir,
        config,
        run_dir,
        domain,
    }
}

fn up(sys: &System) -> Peer {
    let mut cmd = Command::new(bin("russ"));
    cmd.args(["up", "--config"])
        .arg(&sys.config)
        .env_remove("RUSS_DOMAIN");
    Peer::spawn(cmd)
}

fn status(sys: &System) -> Value {
    read_status(&sys.run_dir.join(&sys.domain).join("status.json"))
}

/// A `russ up` status file, or null while it does not exist (yet).
fn read_status(path: &Path) -> Value {
    std::fs::read(path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null)
}

fn service<'a>(status: &'a Value, name: &str) -> Option<&'a Value> {
    status["services"]
        .as_array()?
        .iter()
        .find(|s| s["name"] == name)
}

/// Polls the status file until `pred` holds for service `name`.
fn wait_for(sys: &System, name: &str, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + WAIT;
    loop {
        let st = status(sys);
        if let Some(s) = service(&st, name)
            && pred(s)
        {
            return s.clone();
        }
        assert!(
            Instant::now() < deadline,
            "{name} never reached {what}; status: {st}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn russ_status(sys: &System) -> String {
    let out = Command::new(bin("russ"))
        .args(["status", "--config"])
        .arg(&sys.config)
        .env_remove("RUSS_DOMAIN")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "russ status failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn stop(mut russ: Peer, sys: &System) {
    russ.signal(libc::SIGTERM);
    let exit = russ.wait_exit(WAIT).expect("russ up stops on SIGTERM");
    assert!(exit.success(), "russ up exit: {exit:?}");
    let left = Domain::new(&sys.domain).unwrap().leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
}

#[test]
fn a_second_russ_up_on_a_running_domain_is_refused_and_leaves_the_system_untouched() {
    let sys = system("twice", &[("steady", "healthy", 0, "")]);
    let first = up(&sys);
    let running = wait_for(&sys, "steady", "heartbeats", |s| {
        s["heartbeat_age_ms"].is_u64()
    })
    .clone();
    let mut second = up(&sys);
    let refusal = second.expect_line(WAIT, "the refusal", |l| l.contains("is in use by"));
    assert!(
        refusal.contains(&format!("supervisor pid {}", first.child.id())),
        "{refusal}"
    );
    let exit = second.wait_exit(WAIT).expect("the second russ up exits");
    assert!(!exit.success());
    std::thread::sleep(Duration::from_millis(500));
    let after = wait_for(&sys, "steady", "still running", |s| s["state"] == "running");
    assert_eq!(
        after["pid"], running["pid"],
        "the running service was touched"
    );
    assert_eq!(after["restarts"], 0);
    stop(first, &sys);
}

#[test]
fn a_crashing_service_is_restarted_then_given_up_on() {
    let sys = system(
        "crash",
        &[(
            "crasher",
            "crash",
            100,
            "max_restarts = 2\nrestart_window_s = 60",
        )],
    );
    let russ = up(&sys);
    let s = wait_for(&sys, "crasher", "gave-up", |s| s["state"] == "gave-up");
    assert_eq!(s["restarts"], 2);
    assert!(
        s["last_exit"].as_str().unwrap().contains("exit status 3"),
        "{s}"
    );
    let table = russ_status(&sys);
    assert!(
        table.contains("crasher") && table.contains("gave-up"),
        "{table}"
    );
    assert!(
        table.contains("gave up after") && table.contains("last: exit status 3"),
        "the reason it gave up: {table}"
    );
    stop(russ, &sys);
}

#[test]
fn a_hung_service_is_killed_and_restarted() {
    let sys = system("hang", &[("hanger", "hang", 300, "max_restarts = 10")]);
    let russ = up(&sys);
    let first = wait_for(&sys, "hanger", "running with a pid", |s| s["pid"].is_u64()).clone();
    let s = wait_for(&sys, "hanger", "a restart after a missed heartbeat", |s| {
        s["restarts"].as_u64().unwrap_or(0) >= 1
            && s["last_exit"]
                .as_str()
                .is_some_and(|e| e.contains("no heartbeat"))
    });
    assert!(
        !pid_alive(first["pid"].as_u64().unwrap() as u32),
        "the hung process was not killed"
    );
    assert!(s["state"] == "running" || s["state"] == "backoff", "{s}");
    stop(russ, &sys);
}

#[test]
fn a_starved_service_with_a_heartbeat_timeout_of_its_own_outlasts_the_silence_that_kills_another() {
    // Both go silent for 1.2 s, twice the system's heartbeat timeout.
    let sys = system(
        "starve",
        &[
            ("patient", "starve", 1200, "heartbeat_timeout_ms = 3000"),
            ("impatient", "starve", 1200, "max_restarts = 10"),
        ],
    );
    let russ = up(&sys);
    let first = wait_for(&sys, "patient", "heartbeats", |s| {
        s["heartbeat_age_ms"].is_u64()
    });
    wait_for(
        &sys,
        "impatient",
        "a restart after a missed heartbeat",
        |s| {
            s["restarts"].as_u64().unwrap_or(0) >= 1
                && s["last_exit"]
                    .as_str()
                    .is_some_and(|e| e.contains("no heartbeat"))
        },
    );
    wait_for(&sys, "patient", "silent past the system's timeout", |s| {
        s["heartbeat_age_ms"].as_u64().is_some_and(|a| a > 800)
    });
    let after = wait_for(&sys, "patient", "beating again", |s| {
        s["heartbeat_age_ms"].as_u64().is_some_and(|a| a < 300)
    });
    assert_eq!(
        after["pid"], first["pid"],
        "the starved service was restarted"
    );
    assert_eq!(after["restarts"], 0, "{after}");
    assert_eq!(after["state"], "running", "{after}");
    stop(russ, &sys);
}

#[test]
fn a_slow_starting_service_with_a_start_up_grace_of_its_own_outlasts_the_grace_that_kills_another()
{
    // Both send their first heartbeat 4.5 s after they start, past the system's 3 s grace.
    let sys = system(
        "slow-start",
        &[
            ("patient", "slow-start", 4500, "startup_grace_ms = 9000"),
            ("impatient", "slow-start", 4500, "max_restarts = 10"),
        ],
    );
    let russ = up(&sys);
    let first = wait_for(&sys, "patient", "started with a pid", |s| s["pid"].is_u64());
    wait_for(
        &sys,
        "impatient",
        "a restart for want of a first heartbeat",
        |s| {
            s["restarts"].as_u64().unwrap_or(0) >= 1
                && s["last_exit"].as_str().is_some_and(|e| {
                    e.contains("no first heartbeat within its start-up grace of 3000 ms")
                })
        },
    );
    let beating = wait_for(&sys, "patient", "its first heartbeat", |s| {
        s["heartbeat_age_ms"].is_u64()
    });
    assert_eq!(
        beating["pid"], first["pid"],
        "the slow starter was restarted"
    );
    assert_eq!(beating["restarts"], 0, "{beating}");
    assert_eq!(beating["state"], "running", "{beating}");
    stop(russ, &sys);
}

#[test]
fn a_service_whose_work_loop_stalls_behind_live_heartbeats_is_killed_and_restarted() {
    let sys = system("stall", &[("staller", "stall", 300, "max_restarts = 10")]);
    let russ = up(&sys);
    let first = wait_for(&sys, "staller", "running with a pid", |s| s["pid"].is_u64()).clone();
    let s = wait_for(&sys, "staller", "a restart after its loop stalled", |s| {
        s["restarts"].as_u64().unwrap_or(0) >= 1
            && s["last_exit"]
                .as_str()
                .is_some_and(|e| e.contains("heartbeats, but its work loop made no progress"))
    });
    assert!(
        !pid_alive(first["pid"].as_u64().unwrap() as u32),
        "the stalled process was not killed"
    );
    assert!(s["state"] == "running" || s["state"] == "backoff", "{s}");
    stop(russ, &sys);
}

#[test]
fn sigterm_stops_every_child_even_one_that_ignores_it_and_leaves_no_iceoryx2_file() {
    let sys = system(
        "term",
        &[
            ("good", "healthy", 0, ""),
            ("stubborn", "ignore-term", 0, "restart = \"always\""),
        ],
    );
    let russ = up(&sys);
    let good = wait_for(&sys, "good", "heartbeats", |s| {
        s["heartbeat_age_ms"].is_u64()
    });
    let stubborn = wait_for(&sys, "stubborn", "heartbeats", |s| {
        s["heartbeat_age_ms"].is_u64()
    });
    let pids = [
        good["pid"].as_u64().unwrap() as u32,
        stubborn["pid"].as_u64().unwrap() as u32,
    ];
    stop(russ, &sys);
    for pid in pids {
        assert!(!pid_alive(pid), "child {pid} outlived the supervisor");
    }
    let st = status(&sys);
    assert_eq!(st["running"], false);
    assert!(
        service(&st, "stubborn").unwrap()["last_exit"]
            .as_str()
            .unwrap()
            .contains("grace"),
        "{st}"
    );
    assert!(Path::new(&sys.run_dir).exists());
}

/// Child pids of `pid` (its main thread's children: the ones it spawned).
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

/// `russ experiment` runs `russ up` of the simulated system as its child. Killed (SIGTERM, the
/// default action: no destructor runs), it must not leave that system running unsupervised:
/// the kernel's parent-death signal stops `russ up`, which stops its services and cleans the
/// run's iceoryx2 domain.
#[test]
fn a_killed_experiment_takes_its_system_down() {
    let out = tempfile::tempdir().unwrap();
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
    let mut cmd = Command::new(bin("russ"));
    cmd.args(["experiment", "orientation", "--sweeps", "1", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(out.path())
        .env_remove("RUSS_DOMAIN");
    let mut experiment = Peer::spawn(cmd);
    let pid = experiment.child.id();
    // The first run is sweep 1 with the correction; its `russ up` writes its status there.
    let domain = format!("exp-{}-s1-with", pid % 100_000);
    let status_path = out
        .path()
        .join("runs/sweep1-with")
        .join(&domain)
        .join("status.json");
    let deadline = Instant::now() + WAIT;
    let (up, services) = loop {
        let st = read_status(&status_path);
        let pids: Vec<u32> = st["services"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|s| s["pid"].as_u64())
            .map(|p| p as u32)
            .collect();
        let ups = children(pid);
        if ups.len() == 1
            && !pids.is_empty()
            && pids.len() == st["services"].as_array().unwrap().len()
        {
            break (ups[0], pids);
        }
        assert!(
            Instant::now() < deadline,
            "the experiment's system never started all its services; status: {st}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    experiment.signal(libc::SIGTERM);
    experiment
        .wait_exit(WAIT)
        .expect("the experiment dies of SIGTERM");
    let deadline = Instant::now() + WAIT;
    for p in std::iter::once(up).chain(services) {
        while pid_alive(p) {
            assert!(
                Instant::now() < deadline,
                "process {p} (russ up {up} or one of its services) outlived the killed experiment"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let left = Domain::new(&domain).unwrap().leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
}
