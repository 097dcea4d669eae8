//! The 1 kHz loop allocates nothing after start-up: a counting global allocator counts every
//! allocation made on the loop's thread while a robot on loopback UDP sends monitoring
//! messages at 1 kHz and the scan runs (approach: IK steps, force estimate, guards), with
//! masks arriving through the latest-value slot.

use crossbeam_channel::bounded;
use russ_controller::MaskInput;
use russ_controller::rt_loop::{LoopShared, RtLoop};
use russ_core::clock::Trace;
use russ_core::messages::{GazePresence, ScanRequest};
use russ_robot::config::{RealtimeMode, RobotSection};
use russ_robot::control::VisionInput;
use russ_robot::fri::{
    ConnectionInfo, ConnectionQuality, FriBuffer, MONITORING_MESSAGE_ID, MessageHeader,
    MonitorData, MonitoringMessage, SessionState,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only adds a relaxed counter increment.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTED.try_with(Cell::get).unwrap_or(false) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's layout goes to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTED.try_with(Cell::get).unwrap_or(false) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .unwrap()
}

#[test]
fn the_loop_allocates_nothing_after_start_up() {
    let robot = UdpSocket::bind("127.0.0.1:0").unwrap();
    let client_port = free_port();
    let mut config = RobotSection::default();
    config.link.controller_address = format!("127.0.0.1:{client_port}");
    config.link.robot_address = robot.local_addr().unwrap().to_string();
    config.controller.realtime = RealtimeMode::Off;
    let mut rt_loop = RtLoop::open(&config).unwrap();
    let shared = Arc::new(LoopShared::new(
        Arc::new(AtomicBool::new(false)),
        ScanRequest::START,
    ));
    let (tx, rx) = bounded(512);
    let loop_shared = Arc::clone(&shared);
    let rt_thread = std::thread::spawn(move || {
        COUNTED.with(|c| c.set(true));
        rt_loop.run(&loop_shared, &tx)
    });

    // The robot: full monitoring messages, COMMANDING_ACTIVE, at 1 kHz for 2.5 s.
    let home = russ_robot::config::DEFAULT_HOME_JOINT_RAD;
    let to: std::net::SocketAddr = ([127, 0, 0, 1], client_port).into();
    let mut buffer: FriBuffer = [0; 1500];
    let mut reply = [0u8; 1500];
    robot.set_nonblocking(true).unwrap();
    let start = Instant::now();
    let (mut warm, mut replies) = (None, 0u64);
    for sequence in 0u32.. {
        let elapsed = start.elapsed();
        if elapsed >= Duration::from_millis(2500) {
            break;
        }
        if warm.is_none() && elapsed >= Duration::from_millis(500) {
            warm = Some(ALLOCATIONS.load(Ordering::Relaxed));
        }
        let message = MonitoringMessage {
            connection_info: Some(ConnectionInfo {
                session_state: SessionState::CommandingActive,
                quality: ConnectionQuality::Excellent,
                send_period_ms: Some(1),
                receive_multiplier: Some(1),
            }),
            monitor_data: Some(MonitorData {
                measured_joint_position_rad: Some(home),
                external_torque_nm: Some([0.0; 7]),
                ..MonitorData::default()
            }),
            ..MonitoringMessage::new(MessageHeader {
                message_identifier: MONITORING_MESSAGE_ID,
                sequence_counter: sequence,
                reflected_sequence_counter: 0,
            })
        };
        let len = message.encode(&mut buffer).unwrap();
        robot.send_to(&buffer[..len], to).unwrap();
        if sequence % 33 == 0 {
            shared.publish_mask(
                Some(MaskInput {
                    vision: VisionInput {
                        capture_ns: russ_core::monotonic_ns(),
                        lateral_error_m: 0.001,
                        confidence_offset_m: 0.0005,
                    },
                    trace: Trace::new(u64::from(sequence), russ_core::monotonic_ns()),
                }),
                GazePresence::default(),
            );
        }
        while robot.recv_from(&mut reply).is_ok() {
            replies += 1;
        }
        while rx.try_recv().is_ok() {}
        std::thread::sleep(Duration::from_millis(1));
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    shared.shutdown.store(true, Ordering::Relaxed);
    let summary = rt_thread.join().unwrap();
    let warm = warm.expect("the run passed its warm-up");
    eprintln!("{replies} replies; {summary}");
    assert!(replies > 500, "{replies} replies");
    assert!(shared.cycles.load(Ordering::Relaxed) > 500);
    assert_eq!(
        after - warm,
        0,
        "allocations on the 1 kHz thread after start-up ({warm} during it)"
    );
}
