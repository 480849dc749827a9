//! `lan-relay`: the switch of a test LAN ([`telestudy_tests::lan`]). Forwards every datagram
//! sent to the multicast group on one link out of every other link, each copy with its fate
//! (`lan::relay::fate`), and counts. It says `ready` once its sockets listen; on stdin it takes
//! `cut LINK` and `mend LINK`; when stdin closes it prints its counts as JSON and exits.
#![forbid(unsafe_code)]

use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::io::BufRead;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use socket2::{Domain, Protocol, Socket, Type};
use telestudy_tests::lan::relay::{self, Counts};
use telestudy_tests::lan::Impairment;

struct Link {
    name: String,
    socket: UdpSocket,
    cut: AtomicBool,
}

/// A copy waiting for its time (earliest first, then in the order scheduled).
struct Due {
    at: Instant,
    order: u64,
    to: usize,
    bytes: Arc<Vec<u8>>,
}

impl PartialEq for Due {
    fn eq(&self, o: &Self) -> bool {
        (self.at, self.order) == (o.at, o.order)
    }
}
impl Eq for Due {}
impl PartialOrd for Due {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Due {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (o.at, o.order).cmp(&(self.at, self.order))
    }
}

fn socket(group: Ipv4Addr, port: u16, name: &str, addr: Ipv4Addr) -> std::io::Result<UdpSocket> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    s.set_reuse_address(true)?;
    // Only what arrives on this link, sent out of this link, never looped back to the relay.
    s.bind_device(Some(name.as_bytes()))?;
    s.bind(&SocketAddr::from(SocketAddrV4::new(group, port)).into())?;
    s.join_multicast_v4(&group, &addr)?;
    s.set_multicast_if_v4(&addr)?;
    s.set_multicast_loop_v4(false)?;
    s.set_multicast_ttl_v4(1)?;
    s.set_recv_buffer_size(4 << 20)?;
    Ok(s.into())
}

fn main() -> Result<(), String> {
    let mut group = None;
    let mut port = None;
    let mut links = Vec::new();
    let mut imp = Impairment::default();
    let mut args = std::env::args().skip(1);
    while let Some(k) = args.next() {
        let v = args.next().ok_or_else(|| format!("{k} needs a value"))?;
        let num = |v: &str| v.parse::<f64>().map_err(|e| format!("{k} {v}: {e}"));
        match k.as_str() {
            "--group" => group = Some(v.parse::<Ipv4Addr>().map_err(|e| e.to_string())?),
            "--port" => port = Some(v.parse::<u16>().map_err(|e| e.to_string())?),
            "--link" => {
                let (name, addr) = v.split_once('=').ok_or("--link NAME=ADDRESS")?;
                links.push((
                    name.to_string(),
                    addr.parse::<Ipv4Addr>().map_err(|e| e.to_string())?,
                ));
            }
            "--loss" => imp.loss = num(&v)?,
            "--duplicate" => imp.duplicate = num(&v)?,
            "--reorder" => imp.reorder = num(&v)?,
            "--delay-ms" => imp.delay_ms = num(&v)?,
            "--jitter-ms" => imp.jitter_ms = num(&v)?,
            "--reorder-ms" => imp.reorder_ms = num(&v)?,
            "--seed" => imp.seed = v.parse().map_err(|e| format!("--seed: {e}"))?,
            _ => return Err(format!("unknown option {k}")),
        }
    }
    let (group, port) = (group.ok_or("--group")?, port.ok_or("--port")?);
    let links: Arc<Vec<Link>> = Arc::new(
        links
            .into_iter()
            .map(|(name, addr)| {
                let socket =
                    socket(group, port, &name, addr).map_err(|e| format!("{name}: {e}"))?;
                Ok(Link {
                    name,
                    socket,
                    cut: AtomicBool::new(false),
                })
            })
            .collect::<Result<_, String>>()?,
    );
    let counts: Arc<Mutex<Counts>> = Arc::default();
    let (tx, rx) = mpsc::channel::<Due>();
    let target = SocketAddr::from(SocketAddrV4::new(group, port));

    for from in 0..links.len() {
        let (links, counts, tx) = (Arc::clone(&links), Arc::clone(&counts), tx.clone());
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65_536];
            // The channel of fragmented messages, by sender and message number.
            let mut fragments: HashMap<(SocketAddrV4, u32), String> = HashMap::new();
            let mut order = from as u64;
            loop {
                let Ok((n, SocketAddr::V4(src))) = links[from].socket.recv_from(&mut buf) else {
                    continue;
                };
                let bytes = Arc::new(buf[..n].to_vec());
                let now = Instant::now();
                let d = relay::parse(&bytes);
                let channel = match &d {
                    Some(d) if d.counts && d.channel.is_some() => {
                        let c = d.channel.clone().unwrap_or_default();
                        if fragments.len() > 10_000 {
                            fragments.clear();
                        }
                        fragments.insert((src, d.seqno), c.clone());
                        c
                    }
                    Some(d) => fragments
                        .get(&(src, d.seqno))
                        .cloned()
                        .unwrap_or_else(|| "?".into()),
                    None => "(not LCM)".into(),
                };
                let from_cut = links[from].cut.load(Ordering::SeqCst);
                for to in (0..links.len()).filter(|&t| t != from) {
                    let cut = from_cut || links[to].cut.load(Ordering::SeqCst);
                    let fate = match &d {
                        Some(d) => relay::fate(&imp, src, d.seqno, to),
                        None => relay::Fate {
                            copies: 1,
                            delay_ms: 0.0,
                            reordered: false,
                        },
                    };
                    let lost = cut || fate.copies == 0;
                    if d.as_ref().is_none_or(|d| d.counts) {
                        let mut c = counts.lock().expect("counts");
                        let t = c
                            .entry(links[to].name.clone())
                            .or_default()
                            .entry(channel.clone())
                            .or_default();
                        t.received += 1;
                        if cut {
                            t.cut += 1;
                        } else {
                            t.sent += u64::from(fate.copies);
                            t.dropped += u64::from(fate.copies == 0);
                            t.duplicated += u64::from(fate.copies == 2);
                            t.reordered += u64::from(fate.reordered);
                        }
                        // Which message, by its publisher's numbers: the gap a log must show.
                        let payload = d.as_ref().and_then(|d| d.payload).map(|at| &bytes[at..]);
                        if let (true, Some(payload)) = (lost, payload) {
                            if let (Some(p), Some(seq)) = (
                                study::loss::publisher(&channel, payload),
                                rig::monitor::seq_of(payload),
                            ) {
                                t.lost_seqs.entry(p).or_default().push(seq);
                            }
                        }
                    }
                    if lost {
                        continue;
                    }
                    let at = now + Duration::from_secs_f64(fate.delay_ms / 1e3);
                    for _ in 0..fate.copies {
                        order += links.len() as u64;
                        let due = Due {
                            at,
                            order,
                            to,
                            bytes: Arc::clone(&bytes),
                        };
                        if tx.send(due).is_err() {
                            return;
                        }
                    }
                }
            }
        });
    }
    drop(tx);

    // The sender: copies leave in the order of their times.
    {
        let links = Arc::clone(&links);
        std::thread::spawn(move || {
            let mut heap = BinaryHeap::new();
            loop {
                while heap.peek().is_some_and(|d: &Due| d.at <= Instant::now()) {
                    let d = heap.pop().expect("peeked");
                    // A full socket buffer loses the copy, as a switch's queue would.
                    let _ = links[d.to].socket.send_to(&d.bytes, target);
                }
                let next = match heap.peek() {
                    Some(d) => rx.recv_timeout(d.at.saturating_duration_since(Instant::now())),
                    None => rx.recv().map_err(|_| mpsc::RecvTimeoutError::Disconnected),
                };
                match next {
                    Ok(d) => heap.push(d),
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => return,
                }
            }
        });
    }

    println!("ready");
    for line in std::io::stdin().lock().lines() {
        let line = line.map_err(|e| e.to_string())?;
        let (word, name) = line.trim().split_once(' ').unwrap_or((line.trim(), ""));
        let link = links
            .iter()
            .find(|l| l.name == name)
            .ok_or_else(|| format!("no link {name:?}"))?;
        match word {
            "cut" => link.cut.store(true, Ordering::SeqCst),
            "mend" => link.cut.store(false, Ordering::SeqCst),
            _ => return Err(format!("unknown command {line:?}")),
        }
        println!("{line}: done");
    }
    let c: BTreeMap<_, _> = counts.lock().expect("counts").clone();
    println!("{}", relay::to_json(&c));
    Ok(())
}
