//! A lossy UDP link on loopback, for tests: a proxy between an FRI robot and its client that
//! drops, delays, duplicates, reorders and damages datagrams in each direction as its
//! [`Faults`] say, changeable while it runs, and tallies what it did so that a test can check
//! the fault really happened.
//!
//! It knows nothing of FRI beyond the first bytes of a message (the header's identifier, for
//! [`Faults::wrong_id`]), so it is no second copy of the project's codec.
//!
//! ```text
//! robot --> client_face [proxy] robot_face --> client
//!       <--                                <--
//! ```
//! The robot is configured to talk to `client_face`, the client to `robot_face`; each end sees
//! every datagram come from its configured peer address, as on a real network path.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What happens to the datagrams of one direction. Probabilities are per datagram; all zero
/// (the default) is a clean link.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// Dropped.
    pub drop: f64,
    /// Every `burst_every`-th datagram starts a burst of `burst_len` dropped ones (0: none).
    pub burst_every: u32,
    pub burst_len: u32,
    /// Added to every datagram's transit, ms.
    pub delay_ms: f64,
    /// Held back by `late_ms` more.
    pub late: f64,
    pub late_ms: f64,
    /// Sent twice.
    pub duplicate: f64,
    /// Held back and sent after the next datagram.
    pub reorder: f64,
    /// Cut to a random shorter length.
    pub truncate: f64,
    /// Padded with random bytes past FRI's largest message (1500 bytes).
    pub oversize: f64,
    /// One to four random bytes flipped.
    pub corrupt: f64,
    /// The message identifier changed (by one, in its first varint byte).
    pub wrong_id: f64,
    /// Followed by a datagram of random bytes from the same address.
    pub random: f64,
    /// Also copied to the receiver from a second socket (another sender on the network).
    pub foreign_copy: f64,
}

/// Declares [`Tally`] with one counter per field and its field-wise sum and difference.
macro_rules! tally {
    ($($field:ident),* $(,)?) => {
        /// What the proxy did in one direction.
        #[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
        pub struct Tally {
            $(pub $field: u64,)*
        }

        impl Tally {
            fn add(&mut self, other: &Tally) {
                $(self.$field += other.$field;)*
            }

            /// What was done since `before` (an earlier tally of the same direction).
            pub fn since(&self, before: &Tally) -> Tally {
                Tally {
                    $($field: self.$field - before.$field,)*
                }
            }
        }
    };
}

tally!(
    received,
    forwarded,
    dropped,
    late,
    duplicated,
    reordered,
    truncated,
    oversized,
    corrupted,
    wrong_id,
    random,
    foreign_copies,
);

impl Tally {
    /// Datagrams of the direction the fault took, held back, doubled or damaged (random
    /// datagrams and foreign copies come in addition and take nothing).
    pub fn affected(&self) -> u64 {
        self.dropped
            + self.late
            + self.duplicated
            + self.reordered
            + self.truncated
            + self.oversized
            + self.corrupted
            + self.wrong_id
    }
}

/// The two directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Robot to client: the monitoring messages.
    ToClient = 0,
    /// Client to robot: the command messages.
    ToRobot = 1,
}

struct Shared {
    faults: Mutex<[Faults; 2]>,
    tally: Mutex<[Tally; 2]>,
    stop: AtomicBool,
}

/// The running proxy; stops when dropped.
pub struct LossyLink {
    /// Where the robot sends (the proxy as the client).
    pub client_face: SocketAddr,
    /// Where the client sends (the proxy as the robot).
    pub robot_face: SocketAddr,
    /// The second sender's address (see [`Faults::foreign_copy`]).
    pub foreign: SocketAddr,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl LossyLink {
    /// Binds both faces and the second sender on free loopback ports and forwards between
    /// `robot` and `client`, clean until [`LossyLink::set`]; `seed` fixes every random choice.
    pub fn start(robot: SocketAddr, client: SocketAddr, seed: u64) -> LossyLink {
        let bind = || UdpSocket::bind("127.0.0.1:0").expect("bind a proxy socket");
        let (client_face, robot_face, foreign) = (bind(), bind(), bind());
        let addr = |s: &UdpSocket| s.local_addr().expect("proxy address");
        let shared = Arc::new(Shared {
            faults: Mutex::new([Faults::default(); 2]),
            tally: Mutex::new([Tally::default(); 2]),
            stop: AtomicBool::new(false),
        });
        let link = |direction, from: &UdpSocket, to: &UdpSocket, source, dest, seed| Forward {
            direction,
            input: from.try_clone().expect("clone socket"),
            output: to.try_clone().expect("clone socket"),
            foreign: foreign.try_clone().expect("clone socket"),
            source,
            dest,
            rng: ChaCha8Rng::seed_from_u64(seed),
            shared: shared.clone(),
            queue: BinaryHeap::new(),
            order: 0,
            held: None,
            burst_left: 0,
            since_burst: 0,
        };
        let to_client = link(
            Direction::ToClient,
            &client_face,
            &robot_face,
            robot,
            client,
            seed,
        );
        let to_robot = link(
            Direction::ToRobot,
            &robot_face,
            &client_face,
            client,
            robot,
            seed ^ 0x9e37_79b9_7f4a_7c15,
        );
        LossyLink {
            client_face: addr(&client_face),
            robot_face: addr(&robot_face),
            foreign: addr(&foreign),
            threads: vec![
                std::thread::spawn(move || to_client.run()),
                std::thread::spawn(move || to_robot.run()),
            ],
            shared,
        }
    }

    /// Applies `faults` to `direction` from now on (datagrams already queued keep their fate).
    pub fn set(&self, direction: Direction, faults: Faults) {
        self.shared.faults.lock().expect("faults")[direction as usize] = faults;
    }

    /// Makes both directions clean again.
    pub fn clear(&self) {
        *self.shared.faults.lock().expect("faults") = [Faults::default(); 2];
    }

    /// What was done in `direction` so far.
    pub fn tally(&self, direction: Direction) -> Tally {
        self.shared.tally.lock().expect("tally")[direction as usize]
    }
}

impl Drop for LossyLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

/// FRI's largest message, bytes.
const FRI_MAX_BYTES: usize = 1500;

struct Forward {
    direction: Direction,
    input: UdpSocket,
    output: UdpSocket,
    foreign: UdpSocket,
    /// The only sender taken on `input`.
    source: SocketAddr,
    dest: SocketAddr,
    rng: ChaCha8Rng,
    shared: Arc<Shared>,
    /// Datagrams waiting for their release time, in release order (then arrival order).
    queue: BinaryHeap<Reverse<(Instant, u64, Vec<u8>)>>,
    order: u64,
    /// A datagram held back to go out after the next one.
    held: Option<Vec<u8>>,
    burst_left: u32,
    since_burst: u32,
}

impl Forward {
    fn run(mut self) {
        network_priority();
        let mut buffer = [0u8; 65536];
        while !self.shared.stop.load(Ordering::Relaxed) {
            let wait = self
                .queue
                .peek()
                .map(|Reverse((at, _, _))| at.saturating_duration_since(Instant::now()))
                .unwrap_or(Duration::from_millis(2))
                .clamp(Duration::from_micros(50), Duration::from_millis(2));
            self.input
                .set_read_timeout(Some(wait))
                .expect("read timeout");
            // Errors (timeouts, ICMP refusals while an end restarts) only mean nothing came.
            if let Ok((len, from)) = self.input.recv_from(&mut buffer)
                && from == self.source
            {
                self.take(buffer[..len].to_vec());
            }
            self.release_due();
        }
    }

    fn take(&mut self, mut datagram: Vec<u8>) {
        let faults = self.shared.faults.lock().expect("faults")[self.direction as usize];
        let mut tally = Tally {
            received: 1,
            ..Tally::default()
        };
        let rng = &mut self.rng;
        let hit = |rng: &mut ChaCha8Rng, p: f64| p > 0.0 && rng.random_bool(p.min(1.0));
        if faults.burst_every > 0 {
            self.since_burst += 1;
            if self.since_burst >= faults.burst_every {
                self.since_burst = 0;
                self.burst_left = faults.burst_len;
            }
        }
        let dropped = if self.burst_left > 0 {
            self.burst_left -= 1;
            true
        } else {
            hit(rng, faults.drop)
        };
        if dropped {
            tally.dropped = 1;
            self.add(tally);
            return;
        }
        if hit(rng, faults.foreign_copy) {
            let _ = self.foreign.send_to(&datagram, self.dest);
            tally.foreign_copies = 1;
        }
        if hit(rng, faults.wrong_id) && change_identifier(&mut datagram) {
            tally.wrong_id = 1;
        }
        if hit(rng, faults.truncate) && datagram.len() > 1 {
            let keep = rng.random_range(1..datagram.len());
            datagram.truncate(keep);
            tally.truncated = 1;
        }
        if hit(rng, faults.oversize) {
            let extra = FRI_MAX_BYTES + 1 - datagram.len().min(FRI_MAX_BYTES);
            let pad = rng.random_range(extra..extra + 200);
            datagram.extend((0..pad).map(|_| rng.random::<u8>()));
            tally.oversized = 1;
        }
        if hit(rng, faults.corrupt) && !datagram.is_empty() {
            for _ in 0..rng.random_range(1..=4) {
                let at = rng.random_range(0..datagram.len());
                datagram[at] ^= rng.random_range(1..=255u8);
            }
            tally.corrupted = 1;
        }
        let mut delay = faults.delay_ms;
        if hit(rng, faults.late) {
            delay += faults.late_ms;
            tally.late = 1;
        }
        let duplicate = hit(rng, faults.duplicate);
        let reorder = hit(rng, faults.reorder);
        let random = hit(rng, faults.random).then(|| {
            let len = rng.random_range(1..FRI_MAX_BYTES);
            (0..len).map(|_| rng.random::<u8>()).collect::<Vec<u8>>()
        });
        let at = Instant::now() + Duration::from_secs_f64(delay.max(0.0) / 1e3);
        if reorder && self.held.is_none() {
            self.held = Some(datagram);
            tally.reordered = 1;
        } else {
            if duplicate {
                self.schedule(at, datagram.clone());
                tally.duplicated = 1;
            }
            self.schedule(at, datagram);
            if let Some(held) = self.held.take() {
                self.schedule(at, held);
            }
        }
        if let Some(noise) = random {
            self.schedule(at, noise);
            tally.random = 1;
        }
        self.add(tally);
    }

    fn schedule(&mut self, at: Instant, datagram: Vec<u8>) {
        self.order += 1;
        self.queue.push(Reverse((at, self.order, datagram)));
    }

    fn release_due(&mut self) {
        let now = Instant::now();
        let mut sent = 0;
        while self
            .queue
            .peek()
            .is_some_and(|Reverse((at, _, _))| *at <= now)
        {
            let Reverse((_, _, datagram)) = self.queue.pop().expect("peeked");
            // A refused send (the far end restarting) is a loss, as on a real link.
            let _ = self.output.send_to(&datagram, self.dest);
            sent += 1;
        }
        if sent > 0 {
            self.add(Tally {
                forwarded: sent,
                ..Tally::default()
            });
        }
    }

    fn add(&self, t: Tally) {
        self.shared.tally.lock().expect("tally")[self.direction as usize].add(&t);
    }
}

/// Puts the calling thread on SCHED_FIFO 95 where permitted, above both FRI ends (robot-sim
/// 90, the controller 80): a network is not on the endpoints' CPUs, so the proxy must not wait
/// for theirs. Without the permission it stays on the normal scheduler.
fn network_priority() {
    let param = libc::sched_param { sched_priority: 95 };
    // SAFETY: sets the calling thread's own policy; `param` outlives the call.
    unsafe {
        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param);
    }
}

/// Changes an FRI message's identifier by one, keeping every length: the message opens with
/// its header (field 1, length-delimited, short), whose first field is the identifier (field
/// 1, varint). False when the bytes do not open that way.
fn change_identifier(datagram: &mut [u8]) -> bool {
    let opens_with_header = datagram.len() > 3 && datagram[0] == 0x0a && datagram[1] < 0x80;
    if opens_with_header && datagram[2] == 0x08 {
        datagram[3] ^= 0x01;
        true
    } else {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_identifier_of_a_reference_message_changes_by_one_and_nothing_else() {
        let vector = crate::fri_vector("commanding_active.bin");
        let mut changed = vector.clone();
        assert!(change_identifier(&mut changed));
        let differing: Vec<usize> = (0..vector.len())
            .filter(|&i| vector[i] != changed[i])
            .collect();
        assert_eq!(differing, vec![3]);
    }
}
