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
fn own_socket_inodes() -> HashSet<u64> {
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

/// From a `/proc/net/udp` table: the sum of `drops` over the rows bound to `port` whose inode
/// is in `inodes`, and how many such rows there were.
pub(crate) fn drops_in_table(table: &str, port: u16, inodes: &HashSet<u64>) -> (u64, usize) {
    let mut drops = 0u64;
    let mut sockets = 0;
    // sl local_address rem_address st tx:rx tr:when retrnsmt uid timeout inode ref pointer drops
    for line in table.lines().skip(1) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let (Some(local), Some(inode), Some(d)) = (f.get(1), f.get(9), f.get(12)) else {
            continue;
        };
        let bound = local
            .rsplit_once(':')
            .and_then(|(_, p)| u16::from_str_radix(p, 16).ok());
        let inode: Option<u64> = inode.parse().ok();
        if bound == Some(port) && inode.is_some_and(|i| inodes.contains(&i)) {
            if let Ok(d) = d.parse::<u64>() {
                drops = drops.saturating_add(d);
                sockets += 1;
            }
        }
    }
    (drops, sockets)
}

/// Datagrams the kernel dropped at this process's UDP sockets bound to `port` (IPv4 and
/// IPv6), or `None` when it has none there (or `/proc` cannot tell).
pub fn udp_drops(port: u16) -> Option<u64> {
    let inodes = own_socket_inodes();
    let mut total = 0u64;
    let mut found = 0;
    for table in ["/proc/self/net/udp", "/proc/self/net/udp6"] {
        if let Ok(t) = std::fs::read_to_string(table) {
            let (d, n) = drops_in_table(&t, port, &inodes);
            total = total.saturating_add(d);
            found += n;
        }
    }
    (found > 0).then_some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = "   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops
 1068: 00000000:1DF3 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 4242 2 0000000000000000 17
 1069: 00000000:1DF3 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 999 2 0000000000000000 5
 1070: 0100007F:A000 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 4243 2 0000000000000000 3
";

    #[test]
    fn counts_only_own_sockets_on_the_port() {
        let own: HashSet<u64> = [4242, 4243].into_iter().collect();
        assert_eq!(drops_in_table(TABLE, 7667, &own), (17, 1));
        assert_eq!(drops_in_table(TABLE, 0xA000, &own), (3, 1));
        assert_eq!(drops_in_table(TABLE, 1, &own), (0, 0));
        assert_eq!(
            drops_in_table("garbage\nnot a table at all\n", 7667, &own),
            (0, 0)
        );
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
