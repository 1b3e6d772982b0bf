//! Loopback ports for peers the tests and the tools start themselves.
//!
//! A port the OS hands out for `bind(":0")` lies in the kernel's ephemeral range, the same range
//! every outgoing connection takes its local port from. Probed, released and bound again a
//! moment (or, across a test's several launches, minutes) later, such a port can meanwhile be
//! the local end of any connection on the machine, and the second bind fails with "address in
//! use" (seen once in CI: the twin died at start-up in the fourth of four launches on one port).
//! The ports here come from below that range, which no connection takes implicitly.

use std::net::TcpListener;
use std::sync::atomic::{AtomicU32, Ordering};

/// The lowest port handed out: clear of the well-known and most registered service ports.
const FIRST: u16 = 10_000;

/// The kernel's ephemeral range (`ip_local_port_range`); Linux's default when unreadable.
fn ephemeral_range() -> (u16, u16) {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|t| {
            let mut it = t.split_whitespace().map(|v| v.parse::<u16>().ok());
            Some((it.next()??, it.next()??))
        })
        .unwrap_or((32_768, 60_999))
}

/// A TCP port on 127.0.0.1 that was free a moment ago and that no outgoing connection will take
/// as its local port. Each call in a process gives another port; processes start at different
/// points (by pid) so that tests running beside each other rarely probe the same ports.
pub fn free_loopback_port() -> std::io::Result<u16> {
    static NEXT: AtomicU32 = AtomicU32::new(u32::MAX);
    let (low, high) = ephemeral_range();
    // Below the ephemeral range if there is room there, else above it.
    let (first, last) = if low > FIRST + 1_000 {
        (FIRST, low - 1)
    } else {
        (high.saturating_add(1), u16::MAX)
    };
    let span = u32::from(last - first) + 1;
    let _ = NEXT.compare_exchange(
        u32::MAX,
        std::process::id().wrapping_mul(7_919) % span,
        Ordering::SeqCst,
        Ordering::SeqCst,
    );
    probe(first, last, &NEXT)
}

/// The first port of `first..=last` that binds, trying from `next` on (which moves past it).
fn probe(first: u16, last: u16, next: &AtomicU32) -> std::io::Result<u16> {
    let span = u32::from(last - first) + 1;
    let mut last_error = None;
    for _ in 0..span.min(4_096) {
        let offset = next.fetch_add(1, Ordering::SeqCst) % span;
        let port = first + offset as u16;
        match TcpListener::bind(("127.0.0.1", port)) {
            Ok(_) => return Ok(port),
            Err(e) => last_error = Some(e),
        }
    }
    Err(last_error.unwrap_or_else(|| std::io::Error::other("no port to try")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ports_are_outside_the_ephemeral_range_free_and_distinct() {
        let (low, high) = ephemeral_range();
        let ports: Vec<u16> = (0..50)
            .map(|_| free_loopback_port().expect("port"))
            .collect();
        for &p in &ports {
            assert!(!(low..=high).contains(&p), "{p} is in {low}..={high}");
            TcpListener::bind(("127.0.0.1", p)).expect("still free");
        }
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ports.len(), "{ports:?}");
    }

    #[test]
    fn a_port_held_by_a_listener_is_not_handed_out() {
        let held =
            TcpListener::bind(("127.0.0.1", free_loopback_port().expect("port"))).expect("bind");
        let p = held.local_addr().expect("addr").port();
        let error = probe(p, p, &AtomicU32::new(0)).expect_err("the only port is held");
        assert_eq!(error.kind(), std::io::ErrorKind::AddrInUse);
        drop(held);
        assert_eq!(probe(p, p, &AtomicU32::new(0)).expect("free again"), p);
    }
}
