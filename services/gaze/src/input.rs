//! The three gaze sources. Each turns its samples into [`GazePoint`]s through the one
//! [`GazeIngest`] path (checks, clock alignment, screen mapping), so simulated, live and replayed
//! gaze are judged and counted alike.

use nix::sys::socket::{ControlMessageOwned, MsgFlags, recvmsg, setsockopt, sockopt};
use russ_core::messages::{MAX_VESSELS, OperatorTruthSlot, SimTruthHeader};
use russ_gaze::{
    FrameGeometry, GazeIngest, GazePoint, OperatorModel, OperatorParams, OperatorTruth,
    ReplayError, ReplayReader, SimulatedGaze, TrackerSample, VisibleVessel,
    datagram::MAX_DATAGRAM_LEN,
};
use std::fs::File;
use std::io::{BufReader, ErrorKind, IoSliceMut};
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::Path;

/// Why a source could not start.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("cannot bind the gaze UDP socket to {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("cannot open gaze replay file {path}: {source}")]
    OpenReplay {
        path: String,
        source: std::io::Error,
    },
    #[error("gaze replay file {path}: {source}")]
    Replay { path: String, source: ReplayError },
    #[error("{0}")]
    Operator(#[from] russ_gaze::GazeParamsError),
    #[error(transparent)]
    Recording(#[from] russ_recorder::playback::PlaybackError),
}

/// Gaze datagrams from a tracker bridge, read without blocking.
///
/// The kernel drops datagrams that arrive while the socket's receive buffer is full (a flood,
/// or the service held up); those never reach [`GazeIngest`], whose sequence-gap count cannot
/// tell them from loss on the way when several senders share the port. `SO_RXQ_OVFL` makes the
/// kernel hand its own drop count to every receive, so [`UdpInput::kernel_drops`] is exact.
#[derive(Debug)]
pub struct UdpInput {
    socket: UdpSocket,
    /// One byte more than the largest valid datagram, so an oversized one is seen as such
    /// (the kernel truncates a datagram to the buffer).
    buffer: [u8; MAX_DATAGRAM_LEN + 1],
    /// Room for the kernel's drop count beside each datagram, made once.
    control: Vec<u8>,
    /// Socket errors other than "nothing to read".
    pub socket_errors: u64,
    /// Datagrams the kernel dropped for a full receive buffer since the socket was bound (as of
    /// the last datagram read).
    pub kernel_drops: u64,
}

/// A refused datagram or a socket error, for the caller's rate-limited log.
#[derive(Debug)]
pub enum UdpProblem {
    Datagram(russ_gaze::DatagramError),
    Socket(std::io::Error),
}

impl std::fmt::Display for UdpProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            UdpProblem::Datagram(e) => write!(f, "dropped: {e}"),
            UdpProblem::Socket(e) => write!(f, "socket: {e}"),
        }
    }
}

impl UdpInput {
    pub fn bind(addr: SocketAddr) -> Result<Self, InputError> {
        let bind = |addr| -> std::io::Result<UdpSocket> {
            let socket = UdpSocket::bind(addr)?;
            socket.set_nonblocking(true)?;
            setsockopt(&socket, sockopt::RxqOvfl, &1).map_err(std::io::Error::from)?;
            Ok(socket)
        };
        let socket = bind(addr).map_err(|source| InputError::Bind { addr, source })?;
        Ok(Self {
            socket,
            buffer: [0; MAX_DATAGRAM_LEN + 1],
            control: nix::cmsg_space!(u32),
            socket_errors: 0,
            kernel_drops: 0,
        })
    }

    /// The bound address (the port the OS chose when binding port 0).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Reads the queued datagrams, at most [`DATAGRAMS_PER_POLL`], through `ingest` into
    /// `points`, stamping each with `now_ns()` at arrival; each refused datagram or socket
    /// error goes to `problem`.
    pub fn poll(
        &mut self,
        ingest: &mut GazeIngest,
        now_ns: impl Fn() -> i64,
        points: &mut Vec<GazePoint>,
        mut problem: impl FnMut(UdpProblem),
    ) {
        for _ in 0..DATAGRAMS_PER_POLL {
            match self.receive() {
                Ok(len) => {
                    if let Err(e) = ingest.ingest_datagram(&self.buffer[..len], now_ns(), points) {
                        problem(UdpProblem::Datagram(e));
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    // ICMP errors and the like: count and try again on the next poll.
                    self.socket_errors += 1;
                    problem(UdpProblem::Socket(e));
                    return;
                }
            }
        }
    }
}

/// Most datagrams one poll reads: a flood faster than the service parses must not keep its
/// work loop from returning (and from sending heartbeats); what is left stays queued in the
/// socket, and what overflows it is counted by the kernel (`kernel_drops`).
pub const DATAGRAMS_PER_POLL: usize = 4096;

impl UdpInput {
    /// One datagram into the buffer; its length. Takes the kernel's drop count along.
    fn receive(&mut self) -> std::io::Result<usize> {
        let mut iov = [IoSliceMut::new(&mut self.buffer)];
        let message = recvmsg::<()>(
            self.socket.as_raw_fd(),
            &mut iov,
            Some(&mut self.control),
            MsgFlags::MSG_DONTWAIT,
        )
        .map_err(std::io::Error::from)?;
        if let Ok(cmsgs) = message.cmsgs() {
            for cmsg in cmsgs {
                if let ControlMessageOwned::RxqOvfl(drops) = cmsg {
                    self.kernel_drops = u64::from(drops);
                }
            }
        }
        Ok(message.bytes)
    }
}

/// A replay file played against the live frame clock: its first sample is placed at the first
/// frame's capture, and every later sample keeps its recorded distance from it.
#[derive(Debug)]
pub struct ReplayInput {
    path: String,
    reader: Option<ReplayReader<BufReader<File>>>,
    next: Option<TrackerSample>,
    /// Host time minus recorded time, ns, fixed at the first frame.
    offset_ns: Option<i64>,
    /// Lines that could not be parsed (skipped).
    pub bad_lines: u64,
}

impl ReplayInput {
    /// Opens `path` and checks its header.
    pub fn open(path: &str) -> Result<Self, InputError> {
        let file = File::open(Path::new(path)).map_err(|source| InputError::OpenReplay {
            path: path.to_string(),
            source,
        })?;
        let reader =
            ReplayReader::new(BufReader::new(file)).map_err(|source| InputError::Replay {
                path: path.to_string(),
                source,
            })?;
        Ok(Self {
            path: path.to_string(),
            reader: Some(reader),
            next: None,
            offset_ns: None,
            bad_lines: 0,
        })
    }

    /// Whether every sample has been played.
    pub fn finished(&self) -> bool {
        self.reader.is_none() && self.next.is_none()
    }

    /// Plays every sample up to host time `until_ns` through `ingest` into `points`; a bad
    /// line is skipped and reported to `problem`, a read error ends the replay.
    pub fn play_until(
        &mut self,
        until_ns: i64,
        ingest: &mut GazeIngest,
        points: &mut Vec<GazePoint>,
        mut problem: impl FnMut(&str, &ReplayError),
    ) {
        loop {
            if self.next.is_none() {
                self.next = self.read_sample(&mut problem);
            }
            let Some(sample) = self.next else { return };
            let offset = *self
                .offset_ns
                .get_or_insert(until_ns.saturating_sub(sample.timestamp_ns));
            let host_ns = sample.timestamp_ns.saturating_add(offset);
            if host_ns > until_ns {
                return;
            }
            // A recorded sample "arrives" at its own time: the aligner sees no delay.
            ingest.ingest_sample(sample, host_ns, points);
            self.next = None;
        }
    }

    fn read_sample(
        &mut self,
        problem: &mut impl FnMut(&str, &ReplayError),
    ) -> Option<TrackerSample> {
        loop {
            let reader = self.reader.as_mut()?;
            match reader.next_sample() {
                Ok(Some(sample)) => return Some(sample),
                Ok(None) => {
                    self.reader = None;
                    return None;
                }
                Err(e @ ReplayError::BadLine { .. }) => {
                    self.bad_lines += 1;
                    problem(&self.path, &e);
                }
                Err(e) => {
                    problem(&self.path, &e);
                    self.reader = None;
                    return None;
                }
            }
        }
    }
}

/// The simulated sonographer looking at the simulator's visible vessels.
#[derive(Debug)]
pub struct SimInput {
    operator: OperatorModel,
    samples: Vec<SimulatedGaze>,
    vessels: Vec<VisibleVessel>,
    /// Sequence number of the truth the vessels came from.
    truth_seq: Option<u64>,
    last_capture_ns: Option<i64>,
    /// What the operator meant in the last frame.
    pub truth: Option<OperatorTruth>,
}

impl SimInput {
    pub fn new(params: &OperatorParams) -> Result<Self, InputError> {
        Ok(Self {
            operator: OperatorModel::new(params.clone())?,
            // A 2 kHz tracker (the largest rate accepted) gives about 67 samples per frame.
            samples: Vec::with_capacity(256),
            vessels: Vec::with_capacity(MAX_VESSELS),
            truth_seq: None,
            last_capture_ns: None,
            truth: None,
        })
    }

    /// Takes the visible vessels of the simulator's truth for frame `header.trace.seq`.
    pub fn set_truth(&mut self, header: &SimTruthHeader) {
        self.vessels.clear();
        let n = (header.n_vessels as usize).min(MAX_VESSELS);
        self.vessels.extend(
            header.vessels[..n]
                .iter()
                .filter(|v| v.id != 0 && v.centroid_px.iter().all(|c| c.is_finite()))
                .map(|v| VisibleVessel {
                    id: v.id,
                    centroid_px: v.centroid_px,
                }),
        );
        self.truth_seq = Some(header.trace.seq);
    }

    /// Sequence number of the truth in use, if any arrived.
    pub fn truth_seq(&self) -> Option<u64> {
        self.truth_seq
    }

    /// Simulates the operator over the interval that ends at this frame's capture (after the
    /// previous frame's capture, up to and including this one, or `first_interval_ns` for the
    /// first frame) and runs the samples through `ingest` into `points`. Returns the
    /// operator's intention in that interval; `None` for a frame not after the previous one.
    pub fn step(
        &mut self,
        capture_ns: i64,
        frame: FrameGeometry,
        first_interval_ns: i64,
        ingest: &mut GazeIngest,
        points: &mut Vec<GazePoint>,
    ) -> Option<OperatorTruth> {
        if self.last_capture_ns.is_some_and(|last| capture_ns <= last) {
            return None;
        }
        let start_ns = self
            .last_capture_ns
            .unwrap_or(capture_ns.saturating_sub(first_interval_ns));
        self.last_capture_ns = Some(capture_ns);
        self.samples.clear();
        // The model's intervals are [start, end): shift by 1 ns to get (previous, capture].
        let truth = self.operator.step(
            start_ns + 1,
            capture_ns + 1,
            &self.vessels,
            frame,
            &mut self.samples,
        );
        let mapping = *ingest.mapping();
        for sample in &self.samples {
            // The simulated tracker shares the host clock and has no delay.
            let tracker = sample.to_tracker_sample(&mapping);
            ingest.ingest_sample(tracker, sample.timestamp_ns, points);
        }
        self.truth = Some(truth);
        Some(truth)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use russ_gaze::GazeIngestParams;
    use std::io::Write;

    fn ingest() -> GazeIngest {
        GazeIngest::new(&GazeIngestParams::default(), 64, 64).unwrap()
    }

    #[test]
    fn replay_starts_at_the_first_frame_keeps_spacing_and_skips_bad_lines() {
        let mut file = tempfile::NamedTempFile::new().unwrap();
        writeln!(
            file,
            "# gaze-russ gaze replay v1\nt_ns,screen_x,screen_y,valid\n\
             1000000000,0.5,0.5,1\nnot,a,line\n1010000000,,,0\n1020000000,0.5,0.5,1"
        )
        .unwrap();
        let mut replay = ReplayInput::open(file.path().to_str().unwrap()).unwrap();
        let (mut ingest, mut points, mut problems) = (ingest(), Vec::new(), 0);
        replay.play_until(5_000_000_000, &mut ingest, &mut points, |_, _| {
            problems += 1
        });
        assert_eq!(points.len(), 1);
        assert_eq!(points[0].host_ns, 5_000_000_000);
        assert_eq!(points[0].pixel_xy, [32.0, 32.0]);
        replay.play_until(5_015_000_000, &mut ingest, &mut points, |_, _| {
            problems += 1
        });
        // The blink at +10 ms is counted by the ingest path, not turned into a point.
        assert_eq!(points.len(), 1);
        assert_eq!(ingest.counters().samples_tracker_invalid, 1);
        assert!(!replay.finished());
        replay.play_until(5_020_000_000, &mut ingest, &mut points, |_, _| {
            problems += 1
        });
        assert_eq!(points.len(), 2);
        assert_eq!(points[1].host_ns, 5_020_000_000);
        replay.play_until(6_000_000_000, &mut ingest, &mut points, |_, _| {
            problems += 1
        });
        assert!(replay.finished());
        assert_eq!((replay.bad_lines, problems), (1, 1));
    }

    #[test]
    fn a_replay_file_without_the_header_is_refused_at_open() {
        let mut file = tempfile::NamedTempFile::new().unwrap();
        writeln!(file, "t_ns,x,y\n1,2,3").unwrap();
        let err = ReplayInput::open(file.path().to_str().unwrap()).unwrap_err();
        assert!(
            err.to_string().contains("not a gaze replay v1 file"),
            "{err}"
        );
        assert!(matches!(
            ReplayInput::open("/nonexistent/gaze.csv"),
            Err(InputError::OpenReplay { .. })
        ));
    }

    #[test]
    fn udp_input_drains_the_socket_and_reports_refused_datagrams() {
        let mut udp = UdpInput::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let target = udp.local_addr().unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        let now = russ_core::monotonic_ns() as i64;
        let mut valid = Vec::new();
        russ_gaze::encode(0, &[TrackerSample::gaze(now, [0.5, 0.5])], &mut valid).unwrap();
        sender.send_to(b"GZRS", target).unwrap();
        sender.send_to(&valid, target).unwrap();
        let (mut ingest, mut points, mut problems) = (ingest(), Vec::new(), Vec::new());
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while points.is_empty() && std::time::Instant::now() < deadline {
            udp.poll(
                &mut ingest,
                || russ_core::monotonic_ns() as i64,
                &mut points,
                |p| problems.push(p.to_string()),
            );
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(points.len(), 1);
        assert_eq!(problems.len(), 1);
        assert!(problems[0].contains("shorter than"), "{problems:?}");
        assert_eq!(ingest.counters().datagrams_bad_length, 1);
    }

    #[test]
    fn datagrams_the_kernel_dropped_for_a_full_buffer_are_counted_exactly() {
        let mut udp = UdpInput::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        // The smallest receive buffer Linux allows: a few datagrams fill it.
        setsockopt(&udp.socket, sockopt::RcvBuf, &1).unwrap();
        let target = udp.local_addr().unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        let now = russ_core::monotonic_ns() as i64;
        let send = |seq: u64| {
            let mut datagram = Vec::new();
            let sample = TrackerSample::gaze(now + seq as i64 * 1000, [0.5, 0.5]);
            russ_gaze::encode(seq as u32, &[sample], &mut datagram).unwrap();
            sender.send_to(&datagram, target).unwrap();
        };
        let (mut ingest, mut points) = (ingest(), Vec::new());
        let mut poll = |udp: &mut UdpInput| {
            udp.poll(
                &mut ingest,
                || russ_core::monotonic_ns() as i64,
                &mut points,
                |p| panic!("{p}"),
            );
        };
        let flood = 300u64;
        for seq in 0..flood {
            send(seq);
        }
        poll(&mut udp);
        // The kernel gives its count with the datagrams queued after the drops: the next one.
        send(flood);
        poll(&mut udp);
        let accepted = ingest.counters().datagrams_accepted;
        assert!(udp.kernel_drops > 0, "nothing dropped: buffer not full?");
        // On loopback nothing is lost on the way: what was not read, the kernel dropped.
        assert_eq!(accepted + udp.kernel_drops, flood + 1);
    }
}

/// The gaze of a russ recording (`russ replay`): the samples the gaze service published, each
/// handed to the frame whose recorded capture closes its interval, so that every heatmap gets
/// the points it was recorded with however fast the frames now come. The binner works on the
/// recorded capture times ([`RecordingInput::frame_time_ns`]); the samples have been checked
/// and mapped already and are not judged again.
#[derive(Debug)]
pub struct RecordingInput {
    points: Vec<GazePoint>,
    next: usize,
    /// Recorded capture time by frame number.
    captures: std::collections::HashMap<u64, i64>,
    /// The simulated operator's truth by frame number (empty for a lab recording).
    operator: std::collections::HashMap<u64, OperatorTruthSlot>,
    /// Samples handed out.
    pub played: u64,
    /// Frames whose number is not in the recording (their own capture time is used).
    pub unknown_frames: u64,
}

impl RecordingInput {
    pub fn open(path: &Path) -> Result<Self, InputError> {
        let (playback, _) = russ_recorder::playback::Playback::read(path)?;
        let mut points: Vec<GazePoint> = playback
            .gaze_samples
            .iter()
            .filter(|s| s.valid)
            .map(|s| GazePoint {
                host_ns: i64::try_from(s.t_ns).unwrap_or(i64::MAX),
                pixel_xy: [s.x_px, s.y_px],
            })
            .collect();
        // Recorded in publication order, which is time order; a stable sort keeps it so.
        points.sort_by_key(|p| p.host_ns);
        let captures = playback
            .frames
            .iter()
            .map(|f| {
                (
                    f.info.seq,
                    i64::try_from(f.info.capture_ns).unwrap_or(i64::MAX),
                )
            })
            .collect();
        let operator = playback
            .operator
            .values()
            .map(|o| {
                let slot = OperatorTruthSlot {
                    intended_vessel: o.intended_vessel,
                    glancing: u8::from(o.glancing),
                };
                (o.seq, slot)
            })
            .collect();
        Ok(RecordingInput {
            points,
            next: 0,
            captures,
            operator,
            played: 0,
            unknown_frames: 0,
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The recorded capture time of frame `seq`, or `live_ns` for a frame not recorded.
    pub fn frame_time_ns(&mut self, seq: u64, live_ns: i64) -> i64 {
        match self.captures.get(&seq) {
            Some(&t) => t,
            None => {
                self.unknown_frames += 1;
                live_ns
            }
        }
    }

    /// The simulated operator's truth recorded with frame `seq`.
    pub fn operator(&self, seq: u64) -> Option<OperatorTruthSlot> {
        self.operator.get(&seq).copied()
    }

    /// Hands out every sample up to `frame_time_ns` (recorded clock).
    pub fn play_until(&mut self, frame_time_ns: i64, out: &mut Vec<GazePoint>) {
        while let Some(&p) = self.points.get(self.next)
            && p.host_ns <= frame_time_ns
        {
            out.push(p);
            self.next += 1;
            self.played += 1;
        }
    }

    pub fn finished(&self) -> bool {
        self.next >= self.points.len()
    }
}
