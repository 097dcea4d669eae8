//! The status strip's four lines: scan and session, the followed vessel, latency, and a
//! banner when the robot cannot follow the image (else what the display itself counts and the
//! keys).

use crate::paint::StatusLine;
use russ_core::latency::LatencyRow;
use russ_core::messages::{RobotState, TargetVessel};
use russ_robot::control::ScanPhase;
use russ_robot::fri::{ConnectionQuality, SessionState};

const TEXT: u32 = 0x00e0_e0e0;
const STRIP: u32 = 0x0020_2020;
const BANNER_TEXT: u32 = 0x00ff_ffff;
const BANNER: u32 = 0x00b0_1010;
/// A robot state older than this means the controller is not publishing.
const ROBOT_STATE_MAX_AGE_NS: u64 = 500_000_000;

/// What the strip is made from.
#[derive(Debug, Clone, Copy, Default)]
pub struct StatusInputs {
    pub now_ns: u64,
    pub robot: Option<RobotState>,
    /// The controller's end-to-end row.
    pub e2e: Option<LatencyRow>,
    /// The newest mask's target.
    pub target: Option<TargetVessel>,
    /// Pictures shown per second, and frames not shown since the display started.
    pub shown_per_s: f64,
    pub dropped: u64,
    /// The controller's `robot.control.vision_max_age_ms`, ns.
    pub vision_max_age_ns: u64,
}

/// Why the robot does not follow the image now, if it does not.
pub fn banner(inputs: &StatusInputs) -> Option<String> {
    let Some(robot) = inputs
        .robot
        .filter(|r| inputs.now_ns.saturating_sub(r.t_ns) <= ROBOT_STATE_MAX_AGE_NS)
    else {
        return Some("NO ROBOT STATE: is the controller running?".into());
    };
    let phase = ScanPhase::from_code(robot.scan_state);
    let moving = matches!(
        phase,
        Some(ScanPhase::Approach | ScanPhase::Contact | ScanPhase::Scan)
    );
    let session = SessionState::from_wire(i32::from(robot.session_state));
    if moving && session != SessionState::CommandingActive {
        return Some(format!("ROBOT HOLDS: FRI session {session:?}"));
    }
    // Only the sweep follows the image; approach and contact run on the force alone.
    let following = phase == Some(ScanPhase::Scan);
    if following && robot.gaze_silent != 0 {
        return Some(format!(
            "GAZE SILENT {:.1} s: ROBOT HOLDS",
            robot.gaze_silent_for_ns as f64 * 1e-9
        ));
    }
    if following && robot.vision_age_ns > inputs.vision_max_age_ns {
        return Some(if robot.vision_age_ns == u64::MAX {
            "NO VISION: ROBOT HOLDS".into()
        } else {
            format!(
                "VISION STALE {} ms: ROBOT HOLDS",
                robot.vision_age_ns / 1_000_000
            )
        });
    }
    None
}

/// The strip's lines.
pub fn lines(inputs: &StatusInputs) -> Vec<StatusLine> {
    let line = |text: String| StatusLine {
        text,
        color: TEXT,
        background: STRIP,
    };
    let robot = inputs.robot.unwrap_or_default();
    let phase = ScanPhase::from_code(robot.scan_state).map_or("?", ScanPhase::name);
    let first = if inputs.robot.is_some() {
        format!(
            "{} {:?}/{:?} force {:.1}/{:.1} N",
            phase.to_uppercase(),
            SessionState::from_wire(i32::from(robot.session_state)),
            ConnectionQuality::from_wire(i32::from(robot.quality)),
            robot.force_z_n,
            robot.force_setpoint_n
        )
    } else {
        "no robot state".into()
    };
    let second = match inputs.target.filter(|t| t.found != 0) {
        Some(t) => format!(
            "following x {:+.1} mm depth {:.1} mm, scanned {:.0} mm",
            t.centroid_mm[0],
            t.centroid_mm[1],
            robot.scanned_m * 1e3
        ),
        None => format!("no target vessel, scanned {:.0} mm", robot.scanned_m * 1e3),
    };
    let vision = match robot.vision_age_ns {
        u64::MAX => "none".to_string(),
        age => format!("{} ms", age / 1_000_000),
    };
    let third = match inputs.e2e {
        Some(e2e) => format!(
            "e2e p99 {:.1} ms, {} of {} late, vision {vision}",
            e2e.p99_ns as f64 * 1e-6,
            e2e.misses,
            e2e.count
        ),
        None => format!("e2e: no table yet, vision {vision}"),
    };
    let fourth = match banner(inputs) {
        Some(text) => StatusLine {
            text,
            color: BANNER_TEXT,
            background: BANNER,
        },
        None => line(format!(
            "{:.0} fps {} dropped  S/X/R scan  H/A maps",
            inputs.shown_per_s, inputs.dropped
        )),
    };
    vec![line(first), line(second), line(third), fourth]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scanning(now_ns: u64) -> StatusInputs {
        StatusInputs {
            now_ns,
            robot: Some(RobotState {
                t_ns: now_ns - 1_000_000,
                scan_state: ScanPhase::Scan.code(),
                session_state: SessionState::CommandingActive.to_wire() as u8,
                quality: 3,
                vision_age_ns: 30_000_000,
                force_z_n: 4.9,
                force_setpoint_n: 5.0,
                ..RobotState::default()
            }),
            vision_max_age_ns: 70_000_000,
            ..StatusInputs::default()
        }
    }

    #[test]
    fn a_scan_following_fresh_vision_has_no_banner_and_every_line_fits_a_1024_px_window() {
        let inputs = scanning(10_000_000_000);
        assert_eq!(banner(&inputs), None);
        for line in lines(&inputs) {
            assert!(
                line.text.len() as u32 * crate::text::CHAR_PX <= 1024 - 16,
                "{:?}",
                line.text
            );
        }
        assert!(
            lines(&inputs)[0]
                .text
                .starts_with("SCAN CommandingActive/Excellent")
        );
    }

    #[test]
    fn stale_vision_a_dropped_session_gaze_silence_and_no_controller_each_raise_the_banner() {
        let now = 10_000_000_000;
        let mut stale = scanning(now);
        stale.robot.as_mut().unwrap().vision_age_ns = 120_000_000;
        assert_eq!(banner(&stale).unwrap(), "VISION STALE 120 ms: ROBOT HOLDS");
        let mut dropped = scanning(now);
        dropped.robot.as_mut().unwrap().session_state = 2;
        assert!(banner(&dropped).unwrap().contains("MonitoringReady"));
        let mut silent = scanning(now);
        let r = silent.robot.as_mut().unwrap();
        (r.gaze_silent, r.gaze_silent_for_ns) = (1, 1_500_000_000);
        assert_eq!(banner(&silent).unwrap(), "GAZE SILENT 1.5 s: ROBOT HOLDS");
        let mut gone = scanning(now);
        gone.robot.as_mut().unwrap().t_ns = now - 2_000_000_000;
        assert!(banner(&gone).unwrap().starts_with("NO ROBOT STATE"));
        assert_eq!(lines(&gone)[3].background, BANNER);
        let mut contact = stale;
        contact.robot.as_mut().unwrap().scan_state = ScanPhase::Contact.code();
        assert_eq!(banner(&contact), None, "contact runs on the force alone");
    }
}
