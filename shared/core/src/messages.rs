//! Every message that crosses a process boundary (`docs/ARCHITECTURE.md`, processes and channels).
//!
//! # Sizes
//! Image and tensor sizes are a config choice, so per-frame messages are **slice payloads with a
//! typed header**: the header (`*Header` types here) carries the trace and the dimensions, the
//! payload is a `[u8]` or `[f32]` slice of exactly `width * height` (times frames) elements,
//! written in place into shared memory. The channel layer (`russ-ipc`) records the shape as a
//! service attribute when it creates a service and requires it when it opens one, so two
//! processes configured with different sizes get a clear "shape mismatch" error at open instead
//! of reading garbage; each received sample is checked against its header as well.
//!
//! Fixed-size messages (robot state, probe truth, heartbeats, gaze samples) are plain values.
//!
//! All types are `#[repr(C)]`, `Copy`, heap-free and carry a stable `type_name`, which iceoryx2
//! compares (with size and alignment) when a process opens a service.

use crate::clock::Trace;
use crate::latency::NAME_LEN;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// Vessel instances a frame's truth or a mask header can describe.
pub const MAX_VESSELS: usize = 4;
/// Widest image (scan lines) whose per-line contact fits into [`SimTruthHeader`].
pub const MAX_SCAN_LINES: usize = 512;
/// Joints of the LBR iiwa.
pub const JOINTS: usize = 7;

/// A rigid pose: position in metres and orientation as a unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::Pose")]
pub struct Pose {
    pub position_m: [f64; 3],
    pub orientation_xyzw: [f64; 4],
}

impl Default for Pose {
    fn default() -> Self {
        Pose {
            position_m: [0.0; 3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

impl From<&Isometry3<f64>> for Pose {
    fn from(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Pose {
            position_m: [t.x, t.y, t.z],
            orientation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }
}

impl From<&Pose> for Isometry3<f64> {
    fn from(p: &Pose) -> Self {
        let [x, y, z, w] = p.orientation_xyzw;
        let [px, py, pz] = p.position_m;
        Isometry3::from_parts(
            Translation3::new(px, py, pz),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// Where a frame came from.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FrameSource {
    #[default]
    Sim = 0,
    Replay = 1,
    V4l2 = 2,
    /// A russ recording played back (`russ replay`).
    Recording = 3,
}

/// Header of a B-mode frame; payload: `width * height` u8 pixels, row-major, row 0 at the skin.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::UsFrameHeader")]
pub struct UsFrameHeader {
    pub trace: Trace,
    pub width: u32,
    pub height: u32,
    /// Pixel size, `[lateral, axial]`, in mm.
    pub pixel_spacing_mm: [f32; 2],
    /// Probe pose at capture, robot base frame (valid only if `pose_valid != 0`).
    pub probe_pose: Pose,
    pub pose_valid: u8,
    /// A [`FrameSource`] discriminant.
    pub source: u8,
}

impl UsFrameHeader {
    /// Refuses a frame whose header says another size than `(width, height)`, naming both:
    /// its pixels would be read with the wrong stride.
    pub fn check_size(&self, (width, height): (u32, u32)) -> Result<(), String> {
        if self.width == width && self.height == height {
            Ok(())
        } else {
            Err(format!(
                "frame {} says {}x{} px, the config {width}x{height} px",
                self.trace.seq, self.width, self.height
            ))
        }
    }
}

/// What the simulator knows about one vessel instance in a frame.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::VesselTruth")]
pub struct VesselTruth {
    /// Stable vessel id of the phantom (0 = empty slot).
    pub id: u8,
    pub area_px: u32,
    pub centroid_px: [f32; 2],
    /// Centroid in the image frame, `[lateral, depth]`, mm.
    pub centroid_mm: [f32; 2],
}

/// Header of the simulator's truth for one frame (same `trace.seq` as the frame); payload:
/// `width * height` u8 where bit `k` set means the pixel is inside the vessel in slot `k` of
/// `vessels` (several vessels can overlap near a bifurcation).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::SimTruthHeader")]
pub struct SimTruthHeader {
    pub trace: Trace,
    pub width: u32,
    pub height: u32,
    pub n_vessels: u32,
    pub vessels: [VesselTruth; MAX_VESSELS],
    /// Fraction of each scan line (image column) whose probe element touches the skin, 0..1.
    pub contact: [f32; MAX_SCAN_LINES],
}

impl Default for SimTruthHeader {
    fn default() -> Self {
        SimTruthHeader {
            trace: Trace::default(),
            width: 0,
            height: 0,
            n_vessels: 0,
            vessels: [VesselTruth::default(); MAX_VESSELS],
            contact: [0.0; MAX_SCAN_LINES],
        }
    }
}

/// One eye-tracker sample, mapped to image pixels and to the host clock.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::GazeSample")]
pub struct GazeSample {
    /// Host `CLOCK_MONOTONIC` ns (tracker time with the estimated offset removed).
    pub t_ns: u64,
    /// Pixel coordinates in the frame (column, row).
    pub x_px: f32,
    pub y_px: f32,
    /// Non-zero when the tracker marked the sample valid and it fell on the image.
    pub valid: u8,
}

/// Whether the operator's gaze reached the system when a frame's heatmap was made, as the gaze
/// service judged it; history, estimator and segmenter pass it on unchanged, so the controller
/// acts on the gaze behind the mask it follows (`docs/ARCHITECTURE.md`, gaze silence).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::GazePresence")]
pub struct GazePresence {
    /// Time since the tracker's newest usable sample (on or off the image) arrived, ns;
    /// `u64::MAX` when none has yet.
    pub silent_for_ns: u64,
    /// Non-zero when that is longer than `gaze.silence_ms`: the operator's intention is
    /// unknown.
    pub silent: u8,
}

/// Header of a per-frame raw gaze heatmap; payload: `width * height` f32 in [0, 1].
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::GazeHeatmapHeader")]
pub struct GazeHeatmapHeader {
    pub trace: Trace,
    pub width: u32,
    pub height: u32,
    /// Samples that fell in the frame's interval, and how many of them were valid.
    pub n_samples: u32,
    pub n_valid: u32,
    pub gaze: GazePresence,
    /// The simulated operator's truth for the frame's interval; all zero when the gaze is
    /// not simulated. For recordings and their reports only: no stage acts on it.
    pub operator: OperatorTruthSlot,
}

/// What the simulated operator meant during one frame interval (`docs/ARCHITECTURE.md`,
/// recording).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::OperatorTruthSlot")]
pub struct OperatorTruthSlot {
    /// The vessel the operator intended (0: not simulated).
    pub intended_vessel: u8,
    /// Non-zero when any sample of the interval belonged to a glance.
    pub glancing: u8,
}

/// Header of the estimator's input; payload: the gaze window (`frames * height * width` f32,
/// oldest frame first) followed by the mask window of the same shape.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::HistoryWindowHeader")]
pub struct HistoryWindowHeader {
    pub trace: Trace,
    pub frames: u32,
    pub width: u32,
    pub height: u32,
    /// Frames of real history in the window (the rest, at the old end, are zero).
    pub filled: u32,
    /// Mask frames that were missing when their gaze heatmap arrived (zero frames), in total.
    pub missing_masks: u64,
    /// The newest heatmap's.
    pub gaze: GazePresence,
}

/// How an attention map was made.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum AttentionSource {
    #[default]
    Model = 0,
    Heuristic = 1,
    RawGaze = 2,
    Zero = 3,
}

/// Header of an attention heatmap; payload: `width * height` f32 in [0, 1].
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::AttentionHeader")]
pub struct AttentionHeader {
    pub trace: Trace,
    pub width: u32,
    pub height: u32,
    /// An [`AttentionSource`] discriminant.
    pub source: u8,
    /// The window's.
    pub gaze: GazePresence,
}

/// The target vessel picked out of a predicted mask.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::TargetVessel")]
pub struct TargetVessel {
    /// Non-zero if a target was found in the mask.
    pub found: u8,
    pub area_px: u32,
    pub area_mm2: f32,
    pub centroid_px: [f32; 2],
    /// `[lateral from the image centre, depth]`, mm.
    pub centroid_mm: [f32; 2],
}

/// The scan-line confidence result of a frame (paper III-C).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::ConfidenceSummary")]
pub struct ConfidenceSummary {
    pub x_c_px: f32,
    pub d_c_mm: f32,
    pub theta_c_rad: f32,
    pub mean_confidence: f32,
}

/// Header of a segmentation result; payload: `width * height` u8 mask (0 or 1).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::VesselMaskHeader")]
pub struct VesselMaskHeader {
    pub trace: Trace,
    pub width: u32,
    pub height: u32,
    pub pixel_spacing_mm: [f32; 2],
    pub target: TargetVessel,
    pub confidence: ConfidenceSummary,
    /// Non-zero if the segmenter used an older attention map than this frame's.
    pub stale_attention: u8,
    /// The attention map's (the default, present, when the segmenter had none).
    pub gaze: GazePresence,
}

/// Header of a vessel map: the segmenter model's mask of a frame for an all-zero attention (every
/// vessel it finds), for the history's drift correction; payload: `width * height` u8 (0 or 1).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::VesselMapHeader")]
pub struct VesselMapHeader {
    /// The frame's trace (its `seq` pairs the map with that frame's gaze).
    pub trace: Trace,
    pub width: u32,
    pub height: u32,
    /// The maps' schedule: one for every frame whose `seq` is a multiple of this. The history
    /// learns from it which map to wait for.
    pub every_frames: u32,
}

/// The controller's view of the robot, published at up to the control rate.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::RobotState")]
pub struct RobotState {
    pub t_ns: u64,
    /// Sequence counter of the last monitoring message.
    pub fri_sequence: u32,
    pub session_state: u8,
    pub quality: u8,
    pub safety_state: u8,
    /// Scan state machine state (discriminant owned by the controller).
    pub scan_state: u8,
    pub measured_q_rad: [f64; JOINTS],
    pub commanded_q_rad: [f64; JOINTS],
    pub external_torque_nm: [f64; JOINTS],
    /// Probe tip pose, robot base frame.
    pub probe_pose: Pose,
    /// Estimated contact force along probe z, N.
    pub force_z_n: f64,
    pub force_setpoint_n: f64,
    /// Distance advanced along the vessel in this scan, m.
    pub scanned_m: f64,
    /// Age of the vision result used this cycle, ns (u64::MAX if none).
    pub vision_age_ns: u64,
    /// The newest mask's gaze presence: time since the operator's newest sample, ns
    /// (`u64::MAX`: none yet; 0 with no mask), and whether that is gaze silence.
    pub gaze_silent_for_ns: u64,
    pub gaze_silent: u8,
    pub lost_packets: u64,
    pub guard_interventions: u64,
}

/// The simulated robot's true probe pose (robot-sim -> grabber), for rendering.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::ProbeTruth")]
pub struct ProbeTruth {
    pub t_ns: u64,
    /// Probe tip pose in the phantom frame.
    pub pose_in_phantom: Pose,
    pub contact_force_n: f64,
}

/// A request to the controller's scan state machine (`russ scan start|stop`).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::ScanRequest")]
pub struct ScanRequest {
    pub t_ns: u64,
    /// One of the associated constants.
    pub kind: u8,
}

impl ScanRequest {
    /// No request (what the controller's request slot holds between requests).
    pub const NONE: u8 = 0;
    /// Start a scan (approach first); a finished one starts again.
    pub const START: u8 = 1;
    /// Stop: retract from any phase.
    pub const STOP: u8 = 2;
    /// Resume the scan a restarted controller found interrupted: approach and contact from the
    /// measured pose, then advance from where the scan was.
    pub const RESUME: u8 = 3;
}

/// A request to the (simulated) robot application: what an operator does at the smartPAD
/// (`russ robot start-overlay|stop-overlay|ack|end-session`).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::RobotAppRequest")]
pub struct RobotAppRequest {
    pub t_ns: u64,
    /// One of the associated constants.
    pub kind: u8,
}

impl RobotAppRequest {
    /// Start the motion with the FRI overlay (MONITORING_READY -> commanding).
    pub const START_OVERLAY: u8 = 1;
    /// End the overlay motion (commanding -> MONITORING_READY).
    pub const STOP_OVERLAY: u8 = 2;
    /// Acknowledge a safety stop (the session reopens).
    pub const ACKNOWLEDGE: u8 = 3;
    /// The robot application ends the FRI session (IDLE); `START_OVERLAY` runs it again.
    pub const END_SESSION: u8 = 4;
}

/// Slots of [`LinkHealth::counts`] (the FRI link conditions of `russ_robot::link`, with room).
pub const LINK_CONDITION_SLOTS: usize = 24;

/// One end of the FRI link: how often each link condition occurred since it started,
/// published about once a second (`russ status` prints it).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::LinkHealth")]
pub struct LinkHealth {
    pub t_ns: u64,
    pub pid: u32,
    /// [`LinkHealth::CLIENT`] (the controller) or [`LinkHealth::ROBOT`] (robot-sim).
    pub side: u8,
    /// Counts by `russ_robot::link::LinkCondition` slot.
    pub counts: [u64; LINK_CONDITION_SLOTS],
    /// The robot's grading of the client's replies (robot side only; 0 on the client's).
    pub replies_on_time: u64,
    pub replies_late: u64,
    pub replies_missing: u64,
    /// Send periods the robot's own loop missed (robot side only).
    pub schedule_overruns: u64,
    /// Times the session left COMMANDING_ACTIVE (either side, as each saw it).
    pub session_drops: u64,
}

impl LinkHealth {
    pub const CLIENT: u8 = 1;
    pub const ROBOT: u8 = 2;
}

/// Where the operator display draws the B-mode image (`docs/ARCHITECTURE.md`, operator
/// display): published by the display whenever it changes, and read by the gaze service, which
/// maps the tracker's screen coordinates to image pixels with it. Pixel rectangles are
/// `[left, top, width, height]`, monitor pixels, origin at the monitor's top-left corner.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::DisplayGeometry")]
pub struct DisplayGeometry {
    pub t_ns: u64,
    /// Counts the layouts the display has published since it started (1 for the first).
    pub revision: u64,
    pub pid: u32,
    /// The monitor the window is on: its size in pixels and in millimetres.
    pub monitor_px: [u32; 2],
    pub monitor_mm: [f32; 2],
    /// The window's drawable area on the monitor.
    pub window_px: [i32; 4],
    /// The drawn image on the monitor; it may reach past the monitor's edges.
    pub image_px: [f32; 4],
    /// The pixel grid of the frames drawn there (`sizes.frame_width x frame_height`).
    pub frame_px: [u32; 2],
}

impl DisplayGeometry {
    /// Whether the layout is usable: a positive monitor, image and frame size, all finite.
    pub fn is_usable(&self) -> bool {
        self.monitor_px.iter().all(|&v| v > 0)
            && self.frame_px.iter().all(|&v| v > 0)
            && self.image_px.iter().all(|v| v.is_finite())
            && self.image_px[2] > 0.0
            && self.image_px[3] > 0.0
    }

    /// The same layout apart from the stamp, the revision and the publisher's pid.
    pub fn same_layout(&self, other: &DisplayGeometry) -> bool {
        let strip = |g: &DisplayGeometry| DisplayGeometry {
            t_ns: 0,
            revision: 0,
            pid: 0,
            ..*g
        };
        strip(self) == strip(other)
    }
}

/// Longest file path a [`DisplayRequest`] carries, bytes.
pub const DISPLAY_PATH_LEN: usize = 256;
/// Longest text a [`DisplayReply`] carries, bytes.
pub const DISPLAY_MESSAGE_LEN: usize = 160;

/// A request to the operator display (`russ display --snapshot FILE`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::DisplayRequest")]
pub struct DisplayRequest {
    pub t_ns: u64,
    /// Chosen by the requester; the reply carries it back.
    pub id: u64,
    /// One of the associated constants.
    pub kind: u8,
    /// UTF-8, zero-padded: where to write the snapshot (an absolute path).
    pub path: [u8; DISPLAY_PATH_LEN],
}

impl Default for DisplayRequest {
    fn default() -> Self {
        DisplayRequest {
            t_ns: 0,
            id: 0,
            kind: 0,
            path: [0; DISPLAY_PATH_LEN],
        }
    }
}

impl DisplayRequest {
    /// Write what the window shows now as a PNG to `path`.
    pub const SNAPSHOT: u8 = 1;
}

/// The display's answer to a [`DisplayRequest`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::DisplayReply")]
pub struct DisplayReply {
    pub t_ns: u64,
    pub id: u64,
    /// Non-zero when the request was carried out.
    pub ok: u8,
    /// UTF-8, zero-padded: what was written, or why not.
    pub message: [u8; DISPLAY_MESSAGE_LEN],
}

impl Default for DisplayReply {
    fn default() -> Self {
        DisplayReply {
            t_ns: 0,
            id: 0,
            ok: 0,
            message: [0; DISPLAY_MESSAGE_LEN],
        }
    }
}

/// Copies `text` into a zero-padded byte field, cut at a char boundary; with whether it fit
/// whole.
pub fn fixed_text<const N: usize>(text: &str) -> ([u8; N], bool) {
    let mut out = [0u8; N];
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    (out, end == text.len())
}

/// The text of a field written by [`fixed_text`]; invalid UTF-8 reads as `None`.
pub fn text_of(bytes: &[u8]) -> Option<&str> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..end]).ok()
}

/// Liveness of a service, published every few hundred ms to the supervisor.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("russ::Heartbeat")]
pub struct Heartbeat {
    pub service: [u8; NAME_LEN],
    pub pid: u32,
    pub t_ns: u64,
    /// Heartbeats sent so far.
    pub count: u64,
    /// The service's work-loop count (the beats, for a service whose loop sends them): a count
    /// that stops growing is a hang, even while heartbeats still come.
    pub progress: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trips_through_nalgebra() {
        let iso = Isometry3::new(
            nalgebra::Vector3::new(0.1, -0.2, 0.3),
            nalgebra::Vector3::new(0.3, 0.2, -0.1),
        );
        let back: Isometry3<f64> = (&Pose::from(&iso)).into();
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
    }
}
