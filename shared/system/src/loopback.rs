//! Loopback UDP ports for the systems the tools generate and start themselves (`russ
//! experiment`, `russ bench`, the integration tests): each such system gets its own FRI
//! addresses, so several can run side by side on one host.

use std::sync::atomic::{AtomicU32, Ordering};

/// The ports [`free_udp_port`] hands out: below Linux's ephemeral range (32768-60999), where no
/// socket bound to port 0 ever lands, and clear of the fixed ports of `config/` (30200, 30201,
/// 45454, 8765).
pub const GENERATED_PORTS: std::ops::Range<u32> = 20_000..30_000;

/// A loopback UDP port that is free now (released again: the process it is meant for binds it
/// a moment later). Taken in turn from [`GENERATED_PORTS`], from a start drawn from the process
/// id. A port from the kernel's ephemeral range could be handed to any other socket's `bind(0)`
/// between its release here and its bind in that process ("Address already in use"); the
/// counter never hands out one port twice in one process, and the process id keeps two
/// processes that allocate at once apart.
pub fn free_udp_port() -> std::io::Result<u16> {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let count = GENERATED_PORTS.end - GENERATED_PORTS.start;
    let start = std::process::id() % count;
    loop {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        if n >= count {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AddrNotAvailable,
                format!("every loopback UDP port of {GENERATED_PORTS:?} was handed out or in use"),
            ));
        }
        let port = (GENERATED_PORTS.start + (start + n) % count) as u16;
        if std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok() {
            return Ok(port);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_come_from_below_the_ephemeral_range_and_never_twice() {
        let ports: Vec<u16> = (0..50).map(|_| free_udp_port().unwrap()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ports.len(), "{ports:?}");
        assert!(
            ports
                .iter()
                .all(|&p| GENERATED_PORTS.contains(&u32::from(p))),
            "{ports:?}"
        );
    }
}
