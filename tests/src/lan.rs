//! A lab LAN in a test: hosts as network namespaces, each joined by its own veth pair to a
//! switch namespace where a userspace relay (`lan-relay`, [`relay`]) forwards LCM's multicast
//! between them, impairing what it forwards.
//!
//! Why a relay and not a kernel bridge: this kernel has neither the `netem` qdisc nor
//! nftables, and a bridge forwards frames before any userspace program could drop, delay or
//! duplicate them. So the switch is the relay: every datagram one host sends to the group is
//! received on that host's port and sent out of every other port, each copy with its own fate
//! (lost, duplicated, delayed with jitter, held back so later ones overtake it). The fate is a
//! hash of the seed, the sender, liblcm's message number and the destination port, so every
//! fragment of one message shares it and a run is reproducible up to timing. The relay counts,
//! per destination port and channel, what it received, sent, dropped (impairment or a cut
//! link) and duplicated, and prints the counts as JSON when its stdin closes.
//!
//! Each host has `lo` and one interface (`10.77.<i>.2/24`, the switch's end `10.77.<i>.1`),
//! a route for 224.0.0.0/4 on it and uses `ttl=1`, as on a lab's PCs. Namespaces are held by
//! `sleep` processes the [`Lan`] owns (made with `unshare`, reached with `nsenter`), so they
//! and their veths vanish with it: nothing is named globally, parallel tests cannot meet.
//! Needs root or an unprivileged user namespace (the test harness's own namespace gives it).

use std::io::{BufRead, BufReader, Write};
use std::net::Ipv4Addr;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use crate::harness::{build_bin, Children};

/// The multicast group every LAN test uses (liblcm's default group); ports differ per test.
pub const GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 76, 67);

/// What the switch does to each datagram it forwards, per destination.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Impairment {
    /// Probability a copy is not sent.
    pub loss: f64,
    /// Probability a copy is sent twice.
    pub duplicate: f64,
    /// Probability a copy is held back by `reorder_ms` (later datagrams overtake it).
    pub reorder: f64,
    /// Every copy's delay, milliseconds.
    pub delay_ms: f64,
    /// Plus a uniform delay in [0, jitter_ms).
    pub jitter_ms: f64,
    /// How long a reordered copy is held back, milliseconds.
    pub reorder_ms: f64,
    /// The fates' seed.
    pub seed: u64,
}

impl Impairment {
    /// The relay's command-line arguments for this impairment.
    pub fn args(&self) -> Vec<String> {
        [
            ("--loss", self.loss),
            ("--duplicate", self.duplicate),
            ("--reorder", self.reorder),
            ("--delay-ms", self.delay_ms),
            ("--jitter-ms", self.jitter_ms),
            ("--reorder-ms", self.reorder_ms),
        ]
        .into_iter()
        .flat_map(|(k, v)| [k.to_string(), v.to_string()])
        .chain(["--seed".to_string(), self.seed.to_string()])
        .collect()
    }
}

/// The relay's pure parts: what a datagram is, its fate, the counts.
pub mod relay {
    use std::collections::BTreeMap;
    use std::net::SocketAddrV4;

    use super::Impairment;

    /// liblcm's datagram of a whole message ("LC02") and of one fragment ("LC03").
    const SHORT: u32 = 0x4c43_3032;
    const FRAGMENT: u32 = 0x4c43_3033;

    /// What the relay reads of a datagram.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct Datagram {
        /// The sender's message number (shared by a message's fragments).
        pub seqno: u32,
        /// The channel, in a whole message or a message's first fragment.
        pub channel: Option<String>,
        /// A whole message, or a message's first fragment: the datagram a message is counted by.
        pub counts: bool,
        /// Where the message's bytes start in the datagram (after the channel), when it names
        /// its channel: all of them in a whole message, the first part in a fragment.
        pub payload: Option<usize>,
    }

    fn be32(b: &[u8], at: usize) -> Option<u32> {
        Some(u32::from_be_bytes(b.get(at..at + 4)?.try_into().ok()?))
    }

    /// The NUL-terminated channel at `at`, and where what follows it starts.
    fn channel_at(b: &[u8], at: usize) -> Option<(String, usize)> {
        let rest = b.get(at..)?;
        let end = rest.iter().position(|&c| c == 0)?;
        Some((String::from_utf8(rest[..end].to_vec()).ok()?, at + end + 1))
    }

    /// Reads an LCM datagram; `None` for anything else (forwarded all the same, uncounted).
    pub fn parse(b: &[u8]) -> Option<Datagram> {
        match be32(b, 0)? {
            SHORT => {
                let (channel, payload) = channel_at(b, 8)?;
                Some(Datagram {
                    seqno: be32(b, 4)?,
                    channel: Some(channel),
                    counts: true,
                    payload: Some(payload),
                })
            }
            FRAGMENT => {
                let number = u16::from_be_bytes(b.get(16..18)?.try_into().ok()?);
                let first = if number == 0 { channel_at(b, 20) } else { None };
                Some(Datagram {
                    seqno: be32(b, 4)?,
                    payload: first.as_ref().map(|f| f.1),
                    channel: first.map(|f| f.0),
                    counts: number == 0,
                })
            }
            _ => None,
        }
    }

    /// What happens to one copy of a message on its way to one port.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Fate {
        /// Copies sent: 0 (lost), 1, or 2 (duplicated).
        pub copies: u8,
        /// Milliseconds before the first copy is sent.
        pub delay_ms: f64,
        /// Held back so that later messages overtake it.
        pub reordered: bool,
    }

    fn splitmix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) from a hash.
    fn unit(h: u64) -> f64 {
        (h >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The fate of `from`'s message `seqno` on its way to port `to`: a function of the seed
    /// and these alone, so a message's fragments share it.
    pub fn fate(imp: &Impairment, from: SocketAddrV4, seqno: u32, to: usize) -> Fate {
        let key = splitmix(imp.seed)
            ^ splitmix(u64::from(u32::from(*from.ip())) << 16 | u64::from(from.port()))
            ^ splitmix((u64::from(seqno) << 8) | to as u64);
        let draw = |i: u64| unit(splitmix(key.wrapping_add(i)));
        let lost = draw(1) < imp.loss;
        let reordered = !lost && draw(3) < imp.reorder;
        Fate {
            copies: if lost {
                0
            } else if draw(2) < imp.duplicate {
                2
            } else {
                1
            },
            delay_ms: imp.delay_ms
                + draw(4) * imp.jitter_ms
                + if reordered { imp.reorder_ms } else { 0.0 },
            reordered,
        }
    }

    /// Per destination port and channel, what the relay did with the messages it received.
    #[derive(Debug, Clone, Default, PartialEq, Eq)]
    pub struct Tally {
        /// Messages received for this port (from any other port).
        pub received: u64,
        /// Copies sent out of the port (duplicates included).
        pub sent: u64,
        /// Messages dropped by the impairment.
        pub dropped: u64,
        /// Messages dropped because a link was cut.
        pub cut: u64,
        /// Messages sent twice.
        pub duplicated: u64,
        /// Messages held back behind later ones.
        pub reordered: u64,
        /// The `seq` of every message not sent (dropped or cut), per publisher as the session
        /// names it (`study::loss::publisher`), so a test can say which gaps a log must show.
        pub lost_seqs: BTreeMap<String, Vec<i64>>,
    }

    /// Port name → channel → tally.
    pub type Counts = BTreeMap<String, BTreeMap<String, Tally>>;

    /// The counts as JSON (`{"port": {"CHANNEL": {"received": …, …}}}`).
    pub fn to_json(c: &Counts) -> serde_json::Value {
        serde_json::Value::Object(
            c.iter()
                .map(|(port, channels)| {
                    let ch = channels
                        .iter()
                        .map(|(name, t)| {
                            (
                                name.clone(),
                                serde_json::json!({
                                    "received": t.received, "sent": t.sent,
                                    "dropped": t.dropped, "cut": t.cut,
                                    "duplicated": t.duplicated, "reordered": t.reordered,
                                    "lost_seqs": t.lost_seqs,
                                }),
                            )
                        })
                        .collect();
                    (port.clone(), serde_json::Value::Object(ch))
                })
                .collect(),
        )
    }

    /// [`to_json`] read back.
    pub fn from_json(v: &serde_json::Value) -> Option<Counts> {
        let mut c = Counts::new();
        for (port, channels) in v.as_object()? {
            let e = c.entry(port.clone()).or_default();
            for (name, t) in channels.as_object()? {
                let n = |k: &str| t.get(k).and_then(serde_json::Value::as_u64);
                e.insert(
                    name.clone(),
                    Tally {
                        received: n("received")?,
                        sent: n("sent")?,
                        dropped: n("dropped")?,
                        cut: n("cut")?,
                        duplicated: n("duplicated")?,
                        reordered: n("reordered")?,
                        lost_seqs: serde_json::from_value(t.get("lost_seqs")?.clone()).ok()?,
                    },
                );
            }
        }
        Some(c)
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        fn short(seqno: u32, channel: &str) -> Vec<u8> {
            let mut b = SHORT.to_be_bytes().to_vec();
            b.extend(seqno.to_be_bytes());
            b.extend(channel.as_bytes());
            b.push(0);
            b.extend(b"payload");
            b
        }

        #[test]
        fn a_whole_message_and_a_first_fragment_name_their_channel_later_fragments_do_not() {
            assert_eq!(
                parse(&short(7, "HAND_POSE")),
                Some(Datagram {
                    seqno: 7,
                    channel: Some("HAND_POSE".into()),
                    counts: true,
                    payload: Some(18),
                })
            );
            let mut f = FRAGMENT.to_be_bytes().to_vec();
            f.extend(9u32.to_be_bytes()); // message number
            f.extend(5000u32.to_be_bytes()); // message size
            f.extend(0u32.to_be_bytes()); // offset
            f.extend(0u16.to_be_bytes()); // fragment number
            f.extend(4u16.to_be_bytes()); // fragments
            f.extend(b"HEARTBEAT\0data");
            assert_eq!(parse(&f).unwrap().channel.as_deref(), Some("HEARTBEAT"));
            f[17] = 2;
            assert_eq!(
                parse(&f),
                Some(Datagram {
                    seqno: 9,
                    channel: None,
                    counts: false,
                    payload: None,
                })
            );
            assert_eq!(parse(b"not lcm"), None);
            assert_eq!(parse(&short(1, "X")[..6]), None);
        }

        #[test]
        fn fates_follow_the_probabilities_and_repeat_for_the_same_message() {
            let imp = Impairment {
                loss: 0.05,
                duplicate: 0.02,
                reorder: 0.01,
                delay_ms: 2.0,
                jitter_ms: 3.0,
                reorder_ms: 40.0,
                seed: 11,
            };
            let from: SocketAddrV4 = "10.77.1.2:40000".parse().unwrap();
            let n = 100_000u32;
            let fates: Vec<Fate> = (0..n).map(|s| fate(&imp, from, s, 2)).collect();
            let share = |p: &dyn Fn(&Fate) -> bool| {
                fates.iter().filter(|f| p(f)).count() as f64 / f64::from(n)
            };
            // Binomial standard errors are ≤ 0.0007 here: five of them either side.
            assert!((share(&|f| f.copies == 0) - 0.05).abs() < 0.0035);
            assert!((share(&|f| f.copies == 2) - 0.95 * 0.02).abs() < 0.0035);
            assert!((share(&|f| f.reordered) - 0.95 * 0.01).abs() < 0.0035);
            assert!(fates
                .iter()
                .all(|f| (2.0..45.0).contains(&f.delay_ms) && f.reordered == (f.delay_ms >= 40.0)));
            assert_eq!(fate(&imp, from, 17, 2), fates[17]);
            // Another destination, or another seed, draws anew.
            let other = (0..1000).filter(|&s| fate(&imp, from, s, 1) != fates[s as usize]);
            assert!(other.count() > 900);
            let reseeded = Impairment { seed: 12, ..imp };
            let other = (0..1000).filter(|&s| fate(&reseeded, from, s, 2) != fates[s as usize]);
            assert!(other.count() > 900);
        }

        #[test]
        fn counts_survive_their_json() {
            let mut c = Counts::new();
            c.entry("s3".into()).or_default().insert(
                "HAND_POSE".into(),
                Tally {
                    received: 9,
                    sent: 8,
                    dropped: 2,
                    cut: 0,
                    duplicated: 1,
                    reordered: 3,
                    lost_seqs: [("tracker".to_string(), vec![4, 9])].into(),
                },
            );
            assert_eq!(from_json(&to_json(&c)), Some(c));
        }
    }
}

/// One host of the LAN.
#[derive(Debug, Clone)]
pub struct Host {
    pub name: String,
    /// The process holding its network namespace.
    pid: u32,
    /// Its address on its link.
    pub addr: Ipv4Addr,
}

/// Hosts, their links, the switch and its relay; all gone when dropped.
pub struct Lan {
    pub hosts: Vec<Host>,
    /// The LCM URL every host uses (`ttl=1`).
    pub url: String,
    /// The processes holding the namespaces: they (and their veths) live as long as these.
    _holders: Children,
    relay: Option<(Child, ChildStdin, BufReader<ChildStdout>)>,
}

/// `sh -c line`, which must succeed.
fn sh(line: &str) {
    let out = Command::new("sh")
        .args(["-c", line])
        .stdin(Stdio::null())
        .output()
        .expect("run sh");
    assert!(
        out.status.success(),
        "{line}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `nsenter` into the network namespace held by `pid`.
fn enter(pid: u32) -> Command {
    let mut c = Command::new("nsenter");
    c.arg(format!("--net=/proc/{pid}/ns/net")).arg("--");
    c
}

impl Lan {
    /// Hosts named `names` (at most 9), on `port`, joined by a switch impairing as `imp` says.
    pub fn new(names: &[&str], port: u16, imp: &Impairment) -> Lan {
        assert!(names.len() <= 9, "at most 9 hosts");
        let mut holders = Children::new();
        // A namespace is made (and `lo` raised) before its holder says "ready": reading that
        // line is the synchronisation, no polling.
        let mut hold = |label: &str| -> u32 {
            let c = holders.spawn(
                label,
                Command::new("unshare")
                    .args(["--net", "--", "sh", "-c"])
                    .arg("ip link set lo up && echo ready && exec sleep 1000000")
                    .stdin(Stdio::null())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::inherit()),
            );
            let pid = c.id();
            let mut line = String::new();
            BufReader::new(c.stdout.take().expect("piped"))
                .read_line(&mut line)
                .expect("the holder's first line");
            assert_eq!(line.trim(), "ready", "namespace holder {label}");
            pid
        };
        let switch = hold("switch");
        let mut hosts = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let pid = hold(name);
            let n = i + 1;
            // Interface names are per namespace once moved; the pair is made here first, so
            // its names carry this process's pid to stay unique meanwhile.
            let (h, s) = (format!("h{n}x{}", std::process::id()), format!("s{n}"));
            let tmp_s = format!("s{n}x{}", std::process::id());
            sh(&format!(
                "ip link add {h} type veth peer name {tmp_s} && ip link set {h} netns {pid} && ip link set {tmp_s} netns {switch}"
            ));
            sh(&format!(
                "nsenter --net=/proc/{pid}/ns/net -- sh -c 'ip link set {h} name eth0 && ip addr add 10.77.{n}.2/24 dev eth0 && ip link set eth0 up && ip route add 224.0.0.0/4 dev eth0'"
            ));
            sh(&format!(
                "nsenter --net=/proc/{switch}/ns/net -- sh -c 'ip link set {tmp_s} name {s} && ip addr add 10.77.{n}.1/24 dev {s} && ip link set {s} up'"
            ));
            hosts.push(Host {
                name: (*name).to_string(),
                pid,
                addr: Ipv4Addr::new(10, 77, n as u8, 2),
            });
        }
        let mut relay = enter(switch);
        relay.arg(build_bin("lan-relay")).args([
            "--group",
            &GROUP.to_string(),
            "--port",
            &port.to_string(),
        ]);
        for n in 1..=names.len() {
            relay.args(["--link", &format!("s{n}=10.77.{n}.1")]);
        }
        let mut child = relay
            .args(imp.args())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start lan-relay");
        let stdin = child.stdin.take().expect("piped");
        let mut out = BufReader::new(child.stdout.take().expect("piped"));
        let mut line = String::new();
        out.read_line(&mut line).expect("the relay's first line");
        assert_eq!(line.trim(), "ready", "lan-relay did not start");
        Lan {
            hosts,
            url: format!("udpm://{GROUP}:{port}?ttl=1"),
            _holders: holders,
            relay: Some((child, stdin, out)),
        }
    }

    /// `program` run in host `i`'s namespace.
    pub fn command(&self, i: usize, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = enter(self.hosts[i].pid);
        c.arg(program);
        c
    }

    /// Cuts host `i`'s link at the switch (everything to and from it dropped, counted as
    /// `cut`) until [`Lan::mend`].
    pub fn cut(&mut self, i: usize) {
        self.tell(&format!("cut s{}", i + 1));
    }

    /// Takes host `i`'s own interface down (the PC loses the network: its sends fail, the
    /// kernel drops its routes through it) or brings it back up with its multicast route, as
    /// the PC's network configuration would.
    pub fn link(&self, i: usize, up: bool) {
        let line = if up {
            "ip link set eth0 up && ip route replace 224.0.0.0/4 dev eth0"
        } else {
            "ip link set eth0 down"
        };
        sh(&format!(
            "nsenter --net=/proc/{}/ns/net -- sh -c '{line}'",
            self.hosts[i].pid
        ));
    }

    /// Mends what [`Lan::cut`] cut.
    pub fn mend(&mut self, i: usize) {
        self.tell(&format!("mend s{}", i + 1));
    }

    /// Tells the relay `line` and waits for it to say it is done.
    fn tell(&mut self, line: &str) {
        let (_, stdin, out) = self.relay.as_mut().expect("the relay runs");
        writeln!(stdin, "{line}").expect("tell the relay");
        stdin.flush().expect("tell the relay");
        let mut answer = String::new();
        out.read_line(&mut answer).expect("the relay's answer");
        assert_eq!(answer.trim(), format!("{line}: done"), "lan-relay");
    }

    /// Stops the relay; what it counted, per host (by index) and channel.
    pub fn finish(&mut self) -> Vec<std::collections::BTreeMap<String, relay::Tally>> {
        let (mut child, stdin, mut out) = self.relay.take().expect("the relay runs");
        drop(stdin);
        let mut json = String::new();
        std::io::Read::read_to_string(&mut out, &mut json).expect("lan-relay's counts");
        let status = child.wait().expect("wait for lan-relay");
        assert!(status.success(), "lan-relay: {status}");
        let v: serde_json::Value =
            serde_json::from_str(&json).expect("lan-relay's counts are JSON");
        let mut counts = relay::from_json(&v).expect("lan-relay's counts");
        (1..=self.hosts.len())
            .map(|n| counts.remove(&format!("s{n}")).unwrap_or_default())
            .collect()
    }
}

impl Drop for Lan {
    fn drop(&mut self) {
        if let Some((mut child, _, _)) = self.relay.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
        // `_holders` drop after this (the relay first): the namespaces go with their sleepers.
    }
}
