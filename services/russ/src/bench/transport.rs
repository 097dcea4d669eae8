//! `russ bench transport`: one hop between two processes, through the project's iceoryx2 frame
//! channel and, in the same run, a Unix domain stream socket and UDP on loopback.
//!
//! This process receives; for each case it spawns itself (`russ bench transport-send`) as the
//! sender, which writes the whole payload, stamps `CLOCK_MONOTONIC` into the message just
//! before handing it over, and sends on an absolute schedule at the case's rate. The receiver
//! records, per message, the time from that stamp to the moment the whole payload is in its
//! hands: for iceoryx2 the loaned sample (zero-copy: nothing is copied), for the sockets the
//! last byte read into its buffer. `event`: the receiver sleeps on the channel's event or a
//! blocking read; `poll`: it spins on a non-blocking receive. UDP carries one datagram of at
//! most 65,507 bytes, so the larger sizes have no UDP row. The frame channel keeps the newest 4
//! samples for a reader that is behind (the services want the newest frame, not a backlog), so
//! a held-up receiver shows as `received < sent` there, where the sockets queue everything.

use super::Machine;
use hdrhistogram::Histogram;
use russ_core::monotonic_ns;
use russ_ipc::{Domain, Ipc, Shape, channels};
use serde::Serialize;
use std::fmt::Write as _;
use std::io::{ErrorKind, Read, Write};
use std::net::UdpSocket;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Payload sizes, bytes: a gaze sample to a 2048 x 2048 frame.
const SIZES: [usize; 5] = [64, 4096, 65_536, 1 << 20, 4 << 20];
const RATES_HZ: [u32; 2] = [30, 1000];
/// Largest UDP payload on IPv4.
const UDP_MAX: usize = 65_507;
/// Messages sent before the measured ones (connection set-up, first-touch page faults).
const WARMUP: usize = 5;
/// Longest a case may take beyond its schedule before it is cut short.
const CASE_SLACK: Duration = Duration::from_secs(5);

#[derive(Debug, clap::Args)]
pub struct TransportArgs {
    /// Measured messages per case at 1 kHz; at 30 Hz a tenth (at least 30).
    #[arg(long, default_value_t = 1000)]
    pub samples: usize,
    /// Only these payload sizes, bytes (default: 64, 4096, 65536, 1 MiB, 4 MiB).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Option<Vec<usize>>,
    /// Folder for transport.md and transport.json.
    #[arg(long, default_value = "bench-results")]
    pub out: PathBuf,
}

/// The sender side of one case (spawned by `russ bench transport`).
#[derive(Debug, clap::Args)]
pub struct SendArgs {
    #[arg(long)]
    pub transport: Transport,
    #[arg(long)]
    pub size: usize,
    #[arg(long)]
    pub rate_hz: u32,
    #[arg(long)]
    pub count: usize,
    /// iceoryx2 domain, socket path or UDP address.
    #[arg(long)]
    pub endpoint: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    Iceoryx2,
    Uds,
    Udp,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Wait {
    Event,
    Poll,
}

/// One measured case.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    pub transport: Transport,
    pub wait: Wait,
    pub size_bytes: usize,
    pub rate_hz: u32,
    pub sent: usize,
    pub received: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// Runs every case and writes `transport.md` and `transport.json` into `args.out`.
pub fn run(args: &TransportArgs) -> Result<Vec<Case>, crate::CliError> {
    if args.samples < 10 {
        return Err(format!("--samples {}: at least 10", args.samples).into());
    }
    let sizes = args.sizes.clone().unwrap_or_else(|| SIZES.to_vec());
    if let Some(bad) = sizes.iter().find(|&&s| !(16..=64 << 20).contains(&s)) {
        return Err(format!("--sizes: {bad} bytes is outside 16 B to 64 MiB").into());
    }
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let russ = std::env::current_exe().map_err(|e| format!("cannot find russ: {e}"))?;
    let machine = Machine::probe();
    let mut cases = Vec::new();
    for &size in &sizes {
        for rate_hz in RATES_HZ {
            let samples = if rate_hz >= 1000 {
                args.samples
            } else {
                (args.samples / 10).max(30)
            };
            for transport in [Transport::Iceoryx2, Transport::Uds, Transport::Udp] {
                if transport == Transport::Udp && size > UDP_MAX {
                    continue;
                }
                for wait in [Wait::Event, Wait::Poll] {
                    let case = measure(&russ, transport, wait, size, rate_hz, samples)?;
                    println!(
                        "bench transport: {:?} {:?} {} B at {} Hz: p50 {:.1} us, p99 {:.1} us ({} of {})",
                        case.transport,
                        case.wait,
                        case.size_bytes,
                        case.rate_hz,
                        case.p50_us,
                        case.p99_us,
                        case.received,
                        case.sent
                    );
                    cases.push(case);
                }
            }
        }
    }
    let command = format!(
        "russ bench transport --samples {}{} --out {}",
        args.samples,
        args.sizes.as_ref().map_or_else(String::new, |s| format!(
            " --sizes {}",
            s.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
        )),
        args.out.display()
    );
    let markdown = markdown(&machine, &command, &cases);
    let json = serde_json::json!({
        "command": command,
        "machine": machine,
        "cases": cases,
    });
    super::write_report(&args.out, "transport", &markdown, &json)?;
    print!("\n{markdown}");
    Ok(cases)
}

/// The receiving side of one case.
enum Receiver {
    Iceoryx2(Box<IceoryxReceiver>),
    Uds {
        path: PathBuf,
        listener: UnixListener,
        stream: Option<UnixStream>,
    },
    Udp(UdpSocket),
}

struct IceoryxReceiver {
    domain: Domain,
    // Both dropped before the domain's files are removed.
    subscriber: Option<russ_ipc::SliceSubscriber<channels::Frames>>,
    ipc: Option<Ipc>,
}

/// The iceoryx2 frame channel carries `size` bytes as a `size/1024 x 1024` image (or one row).
fn shape_of(size: usize) -> Shape {
    if size >= 1024 && size.is_multiple_of(1024) {
        Shape::image(1024, (size / 1024) as u32)
    } else {
        Shape::image(size as u32, 1)
    }
}

fn measure(
    russ: &Path,
    transport: Transport,
    wait: Wait,
    size: usize,
    rate_hz: u32,
    samples: usize,
) -> Result<Case, crate::CliError> {
    let tag = format!("{}-{size}-{rate_hz}", std::process::id());
    let (mut receiver, endpoint) = match transport {
        Transport::Iceoryx2 => {
            // A domain per case: each size is a channel shape of its own.
            static CASE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
            let case = CASE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let name = format!("btr-{}-{case}", std::process::id());
            let domain = Domain::new(&name)?;
            let ipc = Ipc::open(&format!("bench-transport-rx-{tag}"), &domain)?;
            let subscriber = ipc.subscriber::<channels::Frames>(shape_of(size))?;
            (
                Receiver::Iceoryx2(Box::new(IceoryxReceiver {
                    domain,
                    subscriber: Some(subscriber),
                    ipc: Some(ipc),
                })),
                name,
            )
        }
        Transport::Uds => {
            let path = std::env::temp_dir().join(format!("russ-bench-{tag}.sock"));
            let _ = std::fs::remove_file(&path);
            let listener = UnixListener::bind(&path)?;
            let endpoint = path.display().to_string();
            (
                Receiver::Uds {
                    path,
                    listener,
                    stream: None,
                },
                endpoint,
            )
        }
        Transport::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0")?;
            let endpoint = socket.local_addr()?.to_string();
            (Receiver::Udp(socket), endpoint)
        }
    };
    let count = samples + WARMUP;
    let mut sender = spawn_sender(russ, transport, size, rate_hz, count, &endpoint)?;
    if let Receiver::Uds {
        listener, stream, ..
    } = &mut receiver
    {
        let (s, _) = listener.accept()?;
        if wait == Wait::Poll {
            s.set_nonblocking(true)?;
        }
        *stream = Some(s);
    }
    if let Receiver::Udp(socket) = &receiver {
        if wait == Wait::Poll {
            socket.set_nonblocking(true)?;
        } else {
            socket.set_read_timeout(Some(Duration::from_millis(100)))?;
        }
    }
    let deadline =
        Instant::now() + Duration::from_secs_f64(count as f64 / f64::from(rate_hz)) + CASE_SLACK;
    let mut histogram = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    let mut buffer = vec![0u8; size.max(UDP_MAX + 1)];
    let mut received = 0usize;
    while received < count && Instant::now() < deadline {
        if let Some(stamp_ns) = receive(&mut receiver, wait, size, &mut buffer)? {
            let latency = monotonic_ns().saturating_sub(stamp_ns);
            received += 1;
            if received > WARMUP {
                histogram.saturating_record(latency.max(1));
            }
        }
    }
    let _ = sender.kill();
    let _ = sender.wait();
    match receiver {
        Receiver::Iceoryx2(mut rx) => {
            rx.subscriber.take();
            rx.ipc.take();
            rx.domain.remove_leftover_files();
        }
        Receiver::Uds { path, .. } => {
            let _ = std::fs::remove_file(path);
        }
        Receiver::Udp(_) => {}
    }
    let us = |q: f64| histogram.value_at_quantile(q) as f64 / 1000.0;
    Ok(Case {
        transport,
        wait,
        size_bytes: size,
        rate_hz,
        sent: samples,
        received: received.saturating_sub(WARMUP),
        p50_us: us(0.5),
        p99_us: us(0.99),
        p999_us: us(0.999),
        max_us: histogram.max() as f64 / 1000.0,
    })
}

fn spawn_sender(
    russ: &Path,
    transport: Transport,
    size: usize,
    rate_hz: u32,
    count: usize,
    endpoint: &str,
) -> Result<Child, crate::CliError> {
    let transport = match transport {
        Transport::Iceoryx2 => "iceoryx2",
        Transport::Uds => "uds",
        Transport::Udp => "udp",
    };
    Ok(Command::new(russ)
        .args(["bench", "transport-send", "--transport", transport])
        .args([
            "--size",
            &size.to_string(),
            "--rate-hz",
            &rate_hz.to_string(),
        ])
        .args(["--count", &count.to_string(), "--endpoint", endpoint])
        .spawn()?)
}

/// One message, if one arrived: its send stamp. Waits at most about 100 ms (`event`) or not
/// at all (`poll`).
fn receive(
    receiver: &mut Receiver,
    wait: Wait,
    size: usize,
    buffer: &mut [u8],
) -> Result<Option<u64>, crate::CliError> {
    match receiver {
        Receiver::Iceoryx2(rx) => {
            let subscriber = rx.subscriber.as_ref().expect("open until the case ends");
            // Sleep on the event only when nothing is queued, as the services do: one wake-up
            // may stand for several samples.
            if let Some(frame) = subscriber.receive()? {
                return Ok(Some(frame.header().trace.capture_ns));
            }
            if wait == Wait::Event {
                subscriber.wait(Duration::from_millis(100));
            }
            Ok(subscriber
                .receive()?
                .map(|frame| frame.header().trace.capture_ns))
        }
        Receiver::Uds { stream, .. } => {
            let stream = stream.as_mut().expect("accepted");
            let message = &mut buffer[..size];
            let mut filled = 0;
            while filled < size {
                match stream.read(&mut message[filled..]) {
                    Ok(0) => return Ok(None),
                    Ok(n) => filled += n,
                    Err(e) if e.kind() == ErrorKind::WouldBlock && filled == 0 => {
                        return Ok(None);
                    }
                    Err(e)
                        if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {}
                    Err(e) => return Err(e.into()),
                }
            }
            Ok(Some(stamp_of(message)))
        }
        Receiver::Udp(socket) => match socket.recv(buffer) {
            Ok(n) if n == size => Ok(Some(stamp_of(buffer))),
            Ok(_) => Ok(None),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(None),
            Err(e) => Err(e.into()),
        },
    }
}

fn stamp_of(message: &[u8]) -> u64 {
    u64::from_le_bytes(message[..8].try_into().expect("at least 16 bytes"))
}

/// `russ bench transport-send`: sends `count` messages of `size` bytes at `rate_hz`.
pub fn send(args: &SendArgs) -> Result<(), crate::CliError> {
    let period_ns = 1_000_000_000 / u64::from(args.rate_hz.max(1));
    let mut payload = vec![0u8; args.size];
    // Gives the receiver time to wait before the first message.
    std::thread::sleep(Duration::from_millis(100));
    let mut next_ns = monotonic_ns();
    let mut pace = |seq: usize| {
        next_ns += period_ns;
        let now = monotonic_ns();
        if next_ns > now {
            std::thread::sleep(Duration::from_nanos(next_ns - now));
        }
        seq as u8
    };
    match args.transport {
        Transport::Iceoryx2 => {
            let domain = Domain::new(&args.endpoint)?;
            let ipc = Ipc::open(
                &format!("bench-transport-tx-{}", std::process::id()),
                &domain,
            )?;
            let publisher = ipc.publisher::<channels::Frames>(shape_of(args.size))?;
            for seq in 0..args.count {
                let fill = pace(seq);
                publisher.publish(|header, pixels| {
                    pixels.fill(fill);
                    header.trace.seq = seq as u64;
                    header.trace.capture_ns = monotonic_ns();
                })?;
            }
            // The last samples stay readable until the receiver is done with them.
            std::thread::sleep(Duration::from_secs(1));
        }
        Transport::Uds => {
            let mut stream = UnixStream::connect(&args.endpoint)?;
            for seq in 0..args.count {
                let fill = pace(seq);
                payload.fill(fill);
                payload[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
                stream.write_all(&payload)?;
            }
        }
        Transport::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0")?;
            socket.connect(&args.endpoint)?;
            for seq in 0..args.count {
                let fill = pace(seq);
                payload.fill(fill);
                payload[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
                // A datagram the receiver's buffer could not take is counted as not received.
                let _ = socket.send(&payload);
            }
        }
    }
    Ok(())
}

fn markdown(machine: &Machine, command: &str, cases: &[Case]) -> String {
    let mut md = format!(
        "# Transport benchmark\n\n`{command}`\n\n{}\nOne hop between two processes, from the sender's stamp (payload written) to the whole \
         payload in the receiver's hands; us. Ratio: p50 of the transport over iceoryx2's p50, same size, rate and wait.\n\n",
        machine.markdown()
    );
    let _ = writeln!(
        md,
        "| size | rate | wait | transport | p50 | p99 | p99.9 | max | received / sent | p50 / iceoryx2 |"
    );
    let _ = writeln!(md, "|---:|---:|---|---|---:|---:|---:|---:|---:|---:|");
    for case in cases {
        let base = cases.iter().find(|c| {
            c.transport == Transport::Iceoryx2
                && (c.size_bytes, c.rate_hz, c.wait) == (case.size_bytes, case.rate_hz, case.wait)
        });
        let ratio = base
            .filter(|b| b.p50_us > 0.0)
            .map_or_else(|| "-".into(), |b| format!("{:.1}x", case.p50_us / b.p50_us));
        let _ = writeln!(
            md,
            "| {} | {} Hz | {:?} | {:?} | {:.1} | {:.1} | {:.1} | {:.1} | {} / {} | {ratio} |",
            human_size(case.size_bytes),
            case.rate_hz,
            case.wait,
            case.transport,
            case.p50_us,
            case.p99_us,
            case.p999_us,
            case.max_us,
            case.received,
            case.sent
        );
    }
    md
}

fn human_size(bytes: usize) -> String {
    match bytes {
        b if b >= 1 << 20 && b.is_multiple_of(1 << 20) => format!("{} MiB", b >> 20),
        b if b >= 1024 && b.is_multiple_of(1024) => format!("{} KiB", b >> 10),
        b => format!("{b} B"),
    }
}
