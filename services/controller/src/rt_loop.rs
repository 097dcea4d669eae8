//! The 1 kHz thread: it owns the FRI socket and the control cycle, and nothing else.
//!
//! It is clocked by the robot's monitoring messages (blocking receive with a short timeout, no
//! host timer). Everything it needs from the rest of the system arrives through [`LoopShared`],
//! written by the telemetry thread: the newest mask in a latest-value slot
//! (`crossbeam_utils::atomic::AtomicCell`, a seqlock for values this size: no allocation, no
//! syscall, never waits on the writer) and the pending scan request in an atomic. What it
//! reports leaves through a bounded queue whose `try_send` drops and counts when full. So the
//! loop makes no iceoryx2 call, no allocation, no log and no syscall but its socket's
//! (`docs/ARCHITECTURE.md`, Control, real-time rules).
//!
//! [`LoopShared::cycles`] counts the loop's iterations (receive timeouts included); it goes out
//! with the process's heartbeats, so a stalled or panicked loop is seen as a hang even while
//! the telemetry thread still beats.

use crate::{ControlCycle, FriLink, MaskInput, Telemetry};
use crossbeam_channel::{Sender, TrySendError};
use crossbeam_utils::atomic::AtomicCell;
use russ_core::clock::Stage;
use russ_core::messages::ScanRequest;
use russ_core::messages::{GazePresence, LINK_CONDITION_SLOTS};
use russ_core::monotonic_ns;
use russ_robot::config::{LinkAddressError, RealtimeMode, RobotSection};
use russ_robot::fri::{FRI_MAX_MESSAGE_BYTES, FriBuffer};
use russ_robot::link::LinkCondition;
use russ_service::realtime::{RealtimeRefused, enter_realtime};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};

/// The newest mask as the telemetry thread hands it over; `generation` grows with each mask.
#[derive(Debug, Clone, Copy, Default)]
pub struct MaskSlot {
    pub generation: u64,
    pub mask: Option<MaskInput>,
    /// The mask's gaze presence (a mask without a target has one too).
    pub gaze: GazePresence,
}

/// State shared between the 1 kHz thread and the telemetry thread, all lock-free.
pub struct LoopShared {
    pub shutdown: Arc<AtomicBool>,
    /// Pending scan request, taken by the 1 kHz thread.
    pub scan_request: AtomicU8,
    /// The newest mask, written by the telemetry thread.
    pub mask: AtomicCell<MaskSlot>,
    /// Iterations of the 1 kHz loop, receive timeouts included.
    pub cycles: AtomicU64,
    /// Telemetry entries dropped because the queue was full.
    pub telemetry_dropped: AtomicU64,
    /// Link condition counts by slot.
    pub link_counts: [AtomicU64; LINK_CONDITION_SLOTS],
    /// Failed socket receives and sends, in total.
    pub socket_errors: AtomicU64,
    /// Times the robot's session left COMMANDING_ACTIVE.
    pub session_drops: AtomicU64,
    /// The newest mask generation the loop has taken from the slot.
    pub mask_taken: AtomicU64,
    /// The loop's last fresh message ran the control law in COMMANDING_ACTIVE.
    pub commanding: AtomicBool,
    /// Masks the loop replaced before they gave a command, while commanding / while not
    /// (`CycleCounters`).
    pub masks_superseded: AtomicU64,
    pub masks_not_commanding: AtomicU64,
}

impl LoopShared {
    pub fn new(shutdown: Arc<AtomicBool>, scan_request: u8) -> Self {
        LoopShared {
            shutdown,
            scan_request: AtomicU8::new(scan_request),
            mask: AtomicCell::new(MaskSlot::default()),
            cycles: AtomicU64::new(0),
            telemetry_dropped: AtomicU64::new(0),
            link_counts: std::array::from_fn(|_| AtomicU64::new(0)),
            socket_errors: AtomicU64::new(0),
            session_drops: AtomicU64::new(0),
            mask_taken: AtomicU64::new(0),
            commanding: AtomicBool::new(false),
            masks_superseded: AtomicU64::new(0),
            masks_not_commanding: AtomicU64::new(0),
        }
    }

    /// Hands a new mask to the loop (the newest wins). Returns the mask it replaced if the
    /// loop never took that one from the slot. (A loop that loads the old mask between this
    /// load and store, and marks it taken after the check, has it counted twice: at most one
    /// frame of the account, against a compare-and-swap in the 1 kHz thread.)
    pub fn publish_mask(&self, mask: Option<MaskInput>, gaze: GazePresence) -> Option<MaskInput> {
        let previous = self.mask.load();
        let generation = previous.generation + 1;
        self.mask.store(MaskSlot {
            generation,
            mask,
            gaze,
        });
        let taken = self.mask_taken.load(Ordering::Acquire);
        previous.mask.filter(|_| previous.generation > taken)
    }
}

/// The 1 kHz thread's socket and cycle logic.
pub struct RtLoop {
    link: FriLink,
    robot: SocketAddr,
    cycle: ControlCycle,
    receive_timeout_ms: i32,
    realtime: RealtimeMode,
    realtime_priority: i32,
}

/// Why the 1 kHz loop could not open its socket.
#[derive(Debug, thiserror::Error)]
pub enum RtLoopOpenError {
    #[error(transparent)]
    Address(#[from] LinkAddressError),
    #[error("cannot bind FRI address {address}: {source}")]
    Bind {
        address: SocketAddr,
        source: std::io::Error,
    },
}

impl RtLoop {
    /// Binds the controller's FRI address from `robot`; takes datagrams from the robot's only.
    pub fn open(robot: &RobotSection) -> Result<Self, RtLoopOpenError> {
        let ends = robot.link.endpoints()?;
        let (address, peer) = (ends.controller, ends.robot);
        let link = FriLink::bind(address, peer)
            .map_err(|source| RtLoopOpenError::Bind { address, source })?;
        Ok(RtLoop {
            link,
            robot: peer,
            cycle: ControlCycle::new(robot.control.clone())
                .with_gaze_silence(robot.controller.on_gaze_silence),
            receive_timeout_ms: robot.link.receive_timeout_ms as i32,
            realtime: robot.controller.realtime,
            realtime_priority: robot.controller.realtime_priority,
        })
    }

    /// The scan a previous controller process left interrupted, for `ScanRequest::RESUME`.
    pub fn set_resumable(&mut self, scanned_m: Option<f64>) {
        self.cycle.set_resumable(scanned_m);
    }

    /// SCHED_FIFO and locked memory for the calling thread, as `[robot.controller] realtime`
    /// says; call on the loop's thread before [`RtLoop::run`].
    pub fn enter_realtime(&self) -> Result<String, RealtimeRefused> {
        enter_realtime(
            "controller 1 kHz loop",
            self.realtime,
            self.realtime_priority,
        )
        .map(|report| report.describe())
    }

    /// The startup line.
    pub fn describe(&self) -> String {
        let address = self
            .link
            .local_address()
            .map_or_else(|e| format!("? ({e})"), |a| a.to_string());
        format!(
            "FRI client on {address}, taking monitoring messages from {} only",
            self.robot
        )
    }

    /// Runs until `shared.shutdown`; returns the closing summary line.
    pub fn run(&mut self, shared: &LoopShared, tx: &Sender<Telemetry>) -> String {
        let send = |entry: Telemetry| {
            if let Err(TrySendError::Full(_)) = tx.try_send(entry) {
                shared.telemetry_dropped.fetch_add(1, Ordering::Relaxed);
            }
        };
        let mut out: FriBuffer = [0; FRI_MAX_MESSAGE_BYTES];
        // Sequence counter and receive time of the previous fresh monitoring message.
        let mut previous: Option<(u32, u64)> = None;
        let mut mask_generation = 0;
        let mut socket_errors = 0u64;
        while !shared.shutdown.load(Ordering::Relaxed) {
            shared.cycles.fetch_add(1, Ordering::Relaxed);
            let batch = match self.link.receive_batch(self.receive_timeout_ms) {
                Ok(batch) if !batch.is_empty() => batch,
                Ok(_) => {
                    self.cycle.set_foreign(self.link.foreign());
                    self.publish_conditions(shared, &send);
                    continue;
                }
                Err(_) => {
                    socket_errors += 1;
                    shared.socket_errors.store(socket_errors, Ordering::Relaxed);
                    continue;
                }
            };
            let received_ns = monotonic_ns();
            let request = shared
                .scan_request
                .swap(ScanRequest::NONE, Ordering::Relaxed);
            self.cycle.request(request);
            let slot = shared.mask.load();
            if slot.generation != mask_generation {
                mask_generation = slot.generation;
                self.cycle.set_mask(slot.mask);
                self.cycle.set_gaze(slot.gaze);
                shared.mask_taken.store(mask_generation, Ordering::Release);
            }
            let result = self.cycle.on_datagrams(batch.iter(), received_ns, &mut out);
            self.cycle.set_foreign(self.link.foreign());
            self.publish_conditions(shared, &send);
            let counters = self.cycle.counters();
            shared
                .session_drops
                .store(counters.session_drops, Ordering::Relaxed);
            shared
                .masks_superseded
                .store(counters.masks_superseded, Ordering::Relaxed);
            shared
                .masks_not_commanding
                .store(counters.masks_not_commanding, Ordering::Relaxed);
            shared
                .commanding
                .store(self.cycle.is_commanding(), Ordering::Relaxed);
            let Ok(output) = result else {
                continue;
            };
            let sequence = output.state.fri_sequence;
            let period_ns = match previous {
                Some((seq, at)) if sequence == seq.wrapping_add(1) => received_ns - at,
                _ => 0,
            };
            previous = Some((sequence, received_ns));
            let mut receive_to_send_ns = 0;
            if let Some(len) = output.reply_len {
                if self.link.reply(&out[..len]).is_err() {
                    socket_errors += 1;
                    shared.socket_errors.store(socket_errors, Ordering::Relaxed);
                }
                let sent_ns = monotonic_ns();
                receive_to_send_ns = sent_ns - received_ns;
                if let Some(mut trace) = output.first_command_of {
                    trace.set_done(Stage::Controller, sent_ns);
                    send(Telemetry::FirstCommand { trace, sent_ns });
                }
            }
            send(Telemetry::Cycle {
                receive_to_send_ns,
                period_ns,
            });
            send(Telemetry::State(output.state));
        }
        format!(
            "1 kHz loop stopped after {} cycles: link conditions: {}; {} superseded by a newer \
             one in the same receive, {} dropped for a full receive batch, {socket_errors} \
             socket errors, {} lost monitoring packets, {} holds",
            shared.cycles.load(Ordering::Relaxed),
            self.cycle.conditions().summary(),
            self.cycle.counters().superseded,
            self.link.overflow(),
            self.cycle.session().counters().lost,
            self.cycle.counters().holds,
        )
    }

    /// Copies the condition counts to the shared slots; a condition's first occurrence goes
    /// to the telemetry thread for the log.
    fn publish_conditions(&self, shared: &LoopShared, send: &impl Fn(Telemetry)) {
        let conditions = self.cycle.conditions();
        for condition in LinkCondition::ALL {
            let count = conditions.get(condition);
            let slot = &shared.link_counts[condition.index()];
            if slot.load(Ordering::Relaxed) == count {
                continue;
            }
            if slot.swap(count, Ordering::Relaxed) == 0 {
                send(Telemetry::FirstCondition {
                    condition,
                    error: self.cycle.first_error(condition),
                    from: (condition == LinkCondition::ForeignSender)
                        .then(|| self.link.first_foreign())
                        .flatten(),
                    robot_period_ms: (condition == LinkCondition::SendPeriodMismatch)
                        .then(|| self.cycle.mismatched_period_ms())
                        .flatten(),
                });
            }
        }
    }
}
