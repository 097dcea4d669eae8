//! `russ scan start|stop|resume|status`: drive the controller's scan state machine and show the
//! robot's state, over the `ScanRequests` and `RobotStates` channels.

use russ_core::messages::{RobotState, ScanRequest};
use russ_core::monotonic_ns;
use russ_ipc::{Domain, Ipc, channels};
use russ_robot::control::ScanPhase;
use russ_robot::fri::{ConnectionQuality, SafetyState, SessionState};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct ScanArgs {
    #[command(subcommand)]
    pub action: ScanAction,
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// How long to wait for the controller's robot state (and, for start and stop, for it to
    /// show the request took effect), ms.
    #[arg(long, global = true, default_value_t = 1000)]
    pub wait_ms: u64,
}

#[derive(clap::Subcommand, Clone, Copy)]
pub enum ScanAction {
    /// Start a scan: approach, contact, force ramp, then advance along the vessel.
    Start,
    /// Stop the scan: retract from any phase.
    Stop,
    /// Resume the scan a restarted controller found interrupted: approach and contact from
    /// the probe's measured pose, then advance from where the scan was.
    Resume,
    /// The controller's newest robot state.
    Status,
}

pub fn run(args: &ScanArgs, domain: &Domain) -> Result<(), crate::CliError> {
    let ipc = Ipc::open(&format!("russ-scan-{}", std::process::id()), domain)?;
    match args.action {
        ScanAction::Start => request(&ipc, ScanRequest::START, args.wait_ms, domain),
        ScanAction::Stop => request(&ipc, ScanRequest::STOP, args.wait_ms, domain),
        ScanAction::Resume => request(&ipc, ScanRequest::RESUME, args.wait_ms, domain),
        ScanAction::Status => {
            let states = ipc.value_subscriber::<channels::RobotStates>()?;
            let deadline = Instant::now() + Duration::from_millis(args.wait_ms);
            loop {
                if let Some(state) = states.receive_latest()? {
                    print!("{}", format_state(&state, monotonic_ns()));
                    return Ok(());
                }
                if Instant::now() >= deadline {
                    return Err(format!(
                        "no robot state within {} ms (is the controller running in domain {}?)",
                        args.wait_ms,
                        domain.name()
                    )
                    .into());
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

/// Sends the request and waits, with the publisher alive, until the controller's state shows
/// it took effect: a publisher that goes away at once can take its undelivered sample with it.
fn request(ipc: &Ipc, kind: u8, wait_ms: u64, domain: &Domain) -> Result<(), crate::CliError> {
    let states = ipc.value_subscriber::<channels::RobotStates>()?;
    let requests = ipc.value_publisher::<channels::ScanRequests>()?;
    let reached = requests.send(ScanRequest {
        t_ns: monotonic_ns(),
        kind,
    })?;
    if reached == 0 {
        return Err(format!(
            "no controller is listening for scan requests in domain {}",
            domain.name()
        )
        .into());
    }
    let took_effect = |phase: ScanPhase| match kind {
        ScanRequest::START | ScanRequest::RESUME => {
            !matches!(phase, ScanPhase::Idle | ScanPhase::Done)
        }
        _ => matches!(phase, ScanPhase::Retract | ScanPhase::Done),
    };
    let what = match kind {
        ScanRequest::START => "start",
        ScanRequest::RESUME => "resume",
        _ => "stop",
    };
    let deadline = Instant::now() + Duration::from_millis(wait_ms);
    while Instant::now() < deadline {
        while let Some(state) = states.receive()? {
            if let Some(phase) = ScanPhase::from_code(state.scan_state)
                && took_effect(phase)
            {
                println!("scan {what}: phase {}", phase.name());
                return Ok(());
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Err(format!(
        "scan {what} sent, but the controller's state did not change within {wait_ms} ms{}",
        if kind == ScanRequest::RESUME {
            " (the controller's log says whether it has an interrupted scan)"
        } else {
            ""
        }
    )
    .into())
}

/// The state as the lines `russ scan status` prints.
pub fn format_state(state: &RobotState, now_ns: u64) -> String {
    let phase = ScanPhase::from_code(state.scan_state).map_or("unknown", ScanPhase::name);
    let vision = if state.vision_age_ns == u64::MAX {
        "none".to_string()
    } else {
        format!("{:.1} ms old", state.vision_age_ns as f64 * 1e-6)
    };
    let gaze = match (state.gaze_silent != 0, state.gaze_silent_for_ns) {
        (true, u64::MAX) => "SILENT: no usable sample from the tracker yet".to_string(),
        (true, ns) => format!("SILENT for {:.1} s", ns as f64 * 1e-9),
        (false, ns) => format!("present (newest sample {:.0} ms ago)", ns as f64 * 1e-6),
    };
    let [x, y, z] = state.probe_pose.position_m;
    format!(
        "scan phase     {phase}\n\
         session        {:?} (quality {:?}, safety {:?})\n\
         force z        {:.2} N (set point {:.2} N)\n\
         scanned        {:.1} mm\n\
         probe tip      [{:.4}, {:.4}, {:.4}] m (base frame)\n\
         vision         {vision}\n\
         gaze           {gaze}\n\
         lost packets   {}\n\
         guard actions  {}\n\
         state age      {:.1} ms\n",
        SessionState::from_wire(i32::from(state.session_state)),
        ConnectionQuality::from_wire(i32::from(state.quality)),
        SafetyState::from_wire(i32::from(state.safety_state)),
        state.force_z_n,
        state.force_setpoint_n,
        state.scanned_m * 1e3,
        x,
        y,
        z,
        state.lost_packets,
        state.guard_interventions,
        now_ns.saturating_sub(state.t_ns) as f64 * 1e-6,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_names_the_phase_session_and_force() {
        let state = RobotState {
            t_ns: 1_000_000,
            session_state: 4,
            quality: 3,
            scan_state: ScanPhase::Scan.code(),
            force_z_n: 4.9,
            force_setpoint_n: 5.0,
            vision_age_ns: 12_000_000,
            ..RobotState::default()
        };
        let text = format_state(&state, 3_000_000);
        assert!(text.contains("scan phase     scan"), "{text}");
        assert!(text.contains("CommandingActive (quality Excellent, safety Normal)"));
        assert!(text.contains("4.90 N (set point 5.00 N)"));
        assert!(text.contains("12.0 ms old"));
        assert!(text.contains("state age      2.0 ms"));
        assert!(text.contains("gaze           present"), "{text}");
        let silent = RobotState {
            gaze_silent: 1,
            gaze_silent_for_ns: 5_200_000_000,
            ..state
        };
        assert!(format_state(&silent, 3_000_000).contains("gaze           SILENT for 5.2 s"));
    }
}
