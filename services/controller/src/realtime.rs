//! Real-time settings of the 1 kHz thread: SCHED_FIFO and locked memory, where permitted.
//!
//! Both need privileges (CAP_SYS_NICE / an rtprio limit, CAP_IPC_LOCK / a memlock limit) that a
//! developer machine or CI runner usually lacks; the loop then runs on the normal scheduler,
//! which works on an idle host but gives no latency guarantee. Each refusal is reported once,
//! at startup, with what to change.

use std::io;

/// What could and could not be set up.
#[derive(Debug, Default)]
pub struct RealtimeReport {
    /// SCHED_FIFO priority in effect, if any.
    pub fifo_priority: Option<i32>,
    pub fifo_error: Option<io::Error>,
    pub memory_locked: bool,
    pub lock_error: Option<io::Error>,
}

impl RealtimeReport {
    /// One warning line per refused setting, for the service's startup log.
    pub fn warnings(&self) -> Vec<String> {
        let mut lines = Vec::new();
        if let Some(e) = &self.fifo_error {
            lines.push(format!(
                "warning: SCHED_FIFO not permitted ({e}); the 1 kHz loop runs on the normal \
                 scheduler (grant CAP_SYS_NICE or an rtprio limit, e.g. LimitRTPRIO= in systemd)"
            ));
        }
        if let Some(e) = &self.lock_error {
            lines.push(format!(
                "warning: mlockall not permitted ({e}); page faults may delay the loop \
                 (grant CAP_IPC_LOCK or raise the memlock limit, e.g. LimitMEMLOCK=infinity)"
            ));
        }
        lines
    }
}

/// Puts the calling thread under SCHED_FIFO at `priority` (0: leave the scheduler alone) and,
/// with `lock_memory`, locks current and future pages of the process.
pub fn enter_realtime(priority: i32, lock_memory: bool) -> RealtimeReport {
    let mut report = RealtimeReport::default();
    if priority > 0 {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            report.fifo_priority = Some(priority);
        } else {
            report.fifo_error = Some(io::Error::last_os_error());
        }
    }
    if lock_memory {
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            report.memory_locked = true;
        } else {
            report.lock_error = Some(io::Error::last_os_error());
        }
    }
    report
}
