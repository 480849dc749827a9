//! What the kernel dropped at this process's UDP multicast receive sockets.
//!
//! liblcm reads every datagram on a thread of its own, so a datagram is lost before liblcm sees
//! it only when the socket's receive buffer overflows. The kernel counts those per socket
//! (`sk_drops`: the `drops` column of `/proc/net/udp`, the same counter `SO_RXQ_OVFL` reports
//! with each datagram). liblcm does not ask for `SO_RXQ_OVFL`, so the count is read where the
//! kernel publishes it: the network namespace's `/proc/self/net/udp{,6}`, for the sockets
//! this process has open on the port.

use std::collections::HashSet;

/// Inodes of this process's open sockets.
pub fn own_socket_inodes() -> HashSet<u64> {
    let Ok(dir) = std::fs::read_dir("/proc/self/fd") else {
        return HashSet::new();
    };
    dir.filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|target| {
            let t = target.to_str()?;
            t.strip_prefix("socket:[")?.strip_suffix(']')?.parse().ok()
        })
        .collect()
}

/// One UDP socket of a `/proc/net/udp` table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UdpSocket {
    pub port: u16,
    pub inode: u64,
    /// Bytes waiting to be read.
    pub rx_queue: u64,
    /// Datagrams dropped at it (`sk_drops`).
    pub drops: u64,
}

/// The sockets of a `/proc/net/udp` table (lines that do not parse are skipped).
pub fn udp_table(table: &str) -> Vec<UdpSocket> {
    // sl local_address rem_address st tx:rx tr:when retrnsmt uid timeout inode ref pointer drops
    table
        .lines()
        .skip(1)
        .filter_map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            let port = u16::from_str_radix(f.get(1)?.rsplit_once(':')?.1, 16).ok()?;
            let rx_queue = u64::from_str_radix(f.get(4)?.split_once(':')?.1, 16).ok()?;
            Some(UdpSocket {
                port,
                inode: f.get(9)?.parse().ok()?,
                rx_queue,
                drops: f.get(12)?.parse().ok()?,
            })
        })
        .collect()
}

/// The UDP sockets bound to `port` in this process's network namespace (IPv4 and IPv6),
/// whichever process holds them.
pub fn udp_sockets(port: u16) -> Vec<UdpSocket> {
    ["/proc/self/net/udp", "/proc/self/net/udp6"]
        .iter()
        .filter_map(|t| std::fs::read_to_string(t).ok())
        .flat_map(|t| udp_table(&t))
        .filter(|s| s.port == port)
        .collect()
}

/// Datagrams the kernel dropped at this process's UDP sockets bound to `port`, or `None` when
/// it has none there (or `/proc` cannot tell).
pub fn udp_drops(port: u16) -> Option<u64> {
    let own = own_socket_inodes();
    let mine: Vec<UdpSocket> = udp_sockets(port)
        .into_iter()
        .filter(|s| own.contains(&s.inode))
        .collect();
    (!mine.is_empty()).then(|| mine.iter().fold(0u64, |a, s| a.saturating_add(s.drops)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = "   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops
 1068: 00000000:1DF3 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 4242 2 0000000000000000 17
 1069: 00000000:1DF3 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 999 2 0000000000000000 5
 1070: 0100007F:A000 00000000:0000 07 00000000:00000300 00:00000000 00000000     0        0 4243 2 0000000000000000 3
";

    #[test]
    fn the_table_is_read_and_garbage_skipped() {
        let t = udp_table(TABLE);
        assert_eq!(t.len(), 3);
        assert_eq!(
            t[0],
            UdpSocket {
                port: 7667,
                inode: 4242,
                rx_queue: 0,
                drops: 17
            }
        );
        assert_eq!((t[2].port, t[2].rx_queue), (0xA000, 0x300));
        assert!(udp_table("garbage\nnot a table at all\n").is_empty());
    }

    #[test]
    fn a_bound_socket_of_this_process_is_found() {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = s.local_addr().unwrap().port();
        assert_eq!(udp_drops(port), Some(0));
        drop(s);
        assert_eq!(udp_drops(port), None);
    }
}
