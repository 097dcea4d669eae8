//! `russ bench host`: how late this machine wakes a real-time thread, before any of the
//! system runs. A SCHED_FIFO thread (priority 95, locked memory, as the robot-sim and the
//! controller loop ask for) sleeps to an absolute 1 ms schedule (`clock_nanosleep` with
//! `TIMER_ABSTIME`, the way a robot controller's cycle is timed) and records how long after
//! each scheduled time it ran. That lateness is the floor under every 1 kHz figure of the
//! pipeline benchmark: no scheduling inside the machine can wake the loops sooner than the
//! machine (or its hypervisor, whose steal time is reported beside it) lets them.
//!
//! This is the measurement `cyclictest` (rt-tests) makes, done here so that `russ bench all`
//! needs no extra tool and reports it in the same table format.

use super::{Machine, cpu_times, write_report};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct HostArgs {
    /// How long to measure, s.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Folder for host.md and host.json.
    #[arg(long, default_value = "bench-results")]
    pub out: PathBuf,
}

/// Wake-up lateness of the real-time thread.
#[derive(Debug, Clone, Serialize)]
pub struct HostReport {
    pub seconds: f64,
    /// Whether the thread got SCHED_FIFO; without it the figures are the ordinary scheduler's.
    pub sched_fifo: bool,
    pub wakeups: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Wake-ups later than a whole period (1 ms): a cycle the thread could not run at all.
    pub over_one_period: u64,
    /// Hypervisor steal, % of all CPU time during the measurement.
    pub host_steal_percent: f64,
}

const PERIOD_NS: u64 = 1_000_000;
const PRIORITY: i32 = 95;

/// Runs the measurement and writes `host.md` and `host.json`.
pub fn run(args: &HostArgs) -> Result<HostReport, crate::CliError> {
    if args.seconds.is_nan() || args.seconds < 1.0 {
        return Err(format!("--seconds {}: at least 1", args.seconds).into());
    }
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let machine = Machine::probe();
    let seconds = args.seconds;
    let before = cpu_times();
    let (histogram, sched_fifo) = std::thread::spawn(move || measure(seconds))
        .join()
        .map_err(|_| "the measuring thread panicked")??;
    let host_steal_percent = match (before, cpu_times()) {
        (Some((t0, s0)), Some((t1, s1))) if t1 > t0 => 100.0 * (s1 - s0) as f64 / (t1 - t0) as f64,
        _ => f64::NAN,
    };
    let us = |ns: u64| ns as f64 / 1e3;
    let over_one_period = histogram
        .iter_recorded()
        .filter(|v| v.value_iterated_to() > PERIOD_NS)
        .map(|v| v.count_at_value())
        .sum();
    let report = HostReport {
        seconds,
        sched_fifo,
        wakeups: histogram.len(),
        p50_us: us(histogram.value_at_quantile(0.5)),
        p99_us: us(histogram.value_at_quantile(0.99)),
        p999_us: us(histogram.value_at_quantile(0.999)),
        max_us: us(histogram.max()),
        over_one_period,
        host_steal_percent,
    };
    let command = format!(
        "russ bench host --seconds {} --out {}",
        args.seconds,
        args.out.display()
    );
    let mut md = format!(
        "# Host: real-time wake-up lateness\n\n`{command}`\n\n{}\n",
        machine.markdown()
    );
    let _ = writeln!(
        md,
        "A SCHED_FIFO {PRIORITY} thread{} on an absolute 1 ms schedule, the machine otherwise \
         idle: how long after each scheduled time it ran.\n\n\
         | s | wake-ups | p50 us | p99 us | p99.9 us | max us | later than 1 ms | host steal % |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|\n\
         | {:.0} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {} | {:.2} |",
        if sched_fifo {
            ""
        } else {
            " (SCHED_FIFO refused: the ordinary scheduler)"
        },
        report.seconds,
        report.wakeups,
        report.p50_us,
        report.p99_us,
        report.p999_us,
        report.max_us,
        report.over_one_period,
        report.host_steal_percent,
    );
    let json = serde_json::json!({
        "command": command,
        "machine": machine,
        "host": report,
    });
    write_report(&args.out, "host", &md, &json)?;
    print!("{md}");
    Ok(report)
}

/// On the calling thread: SCHED_FIFO if granted, then `seconds` of 1 ms absolute sleeps.
fn measure(seconds: f64) -> Result<(Histogram<u64>, bool), String> {
    let param = libc::sched_param {
        sched_priority: PRIORITY,
    };
    // SAFETY: a valid sched_param for the calling thread; mlockall has no memory
    // preconditions (it may fail, which only leaves page faults possible).
    let sched_fifo = unsafe {
        libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE);
        libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0
    };
    let mut histogram = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)
        .map_err(|e| format!("histogram: {e}"))?;
    let start = russ_core::monotonic_ns();
    let end = start + (seconds * 1e9) as u64;
    let mut next = start + PERIOD_NS;
    while next < end {
        let target = libc::timespec {
            tv_sec: (next / 1_000_000_000) as libc::time_t,
            tv_nsec: (next % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: a valid timespec; no remainder is needed with TIMER_ABSTIME.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &target,
                std::ptr::null_mut(),
            );
        }
        let now = russ_core::monotonic_ns();
        histogram.saturating_record(now.saturating_sub(next).max(1));
        // A missed period is skipped, not caught up in a burst (as a fixed-rate cycle does).
        next += PERIOD_NS;
        while next <= now {
            next += PERIOD_NS;
        }
    }
    Ok((histogram, sched_fifo))
}
