//! A pure view of the bus: feed it every message with the time it was received, ask for a
//! [`Snapshot`] now and then. Per channel: rates and bytes/s over the window since the last
//! snapshot, last seen, totals, sequence gaps and decode errors (against the catalogue's type
//! for the channel); per node: its last heartbeat. No LCM here: `rig status`, the supervisor,
//! the session's message log and the terminal UI all feed it from their own transport.

use std::collections::BTreeMap;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::HeartbeatT;

use crate::node_core::SeqGaps;
use crate::wire::{Code, NodeState};

/// Where every catalogue message keeps its `seq`: after the 8-byte fingerprint and the
/// 8-byte `utime` (every type of the catalogue begins `int64_t utime; int64_t seq;`, a test
/// checks it for each).
pub const SEQ_BYTES: std::ops::Range<usize> = 16..24;

/// Where every catalogue message keeps its `utime` (see [`SEQ_BYTES`]).
pub const UTIME_BYTES: std::ops::Range<usize> = 8..16;

/// The publisher's sequence number of a catalogue message, read without decoding it.
pub fn seq_of(data: &[u8]) -> Option<i64> {
    data.get(SEQ_BYTES)
        .and_then(|b| b.try_into().ok())
        .map(i64::from_be_bytes)
}

/// The publisher's `utime` (its clock when it sent the message), read without decoding it.
pub fn utime_of(data: &[u8]) -> Option<i64> {
    data.get(UTIME_BYTES)
        .and_then(|b| b.try_into().ok())
        .map(i64::from_be_bytes)
}

/// The catalogue type of `channel`, if it is a catalogue channel.
pub fn catalogue_type(channel: &str) -> Option<&'static str> {
    channels::CATALOGUE
        .iter()
        .find(|(ch, _)| *ch == channel)
        .map(|(_, t)| *t)
}

/// What a message was, to the monitor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// It decoded as its channel's catalogue type.
    Decoded,
    /// A catalogue channel, but the bytes are not its type.
    DecodeError,
    /// Not a catalogue channel: counted, not judged.
    Foreign,
}

#[derive(Debug, Clone, Default, PartialEq)]
struct Channel {
    messages: u64,
    bytes: u64,
    decode_errors: u64,
    seq_gaps: i64,
    last_recv_utime: i64,
    window_messages: u64,
    window_bytes: u64,
}

/// A node's last heartbeat and when it arrived (receiver clock: a node may run a scaled one).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeBeat {
    pub heartbeat: HeartbeatT,
    pub recv_utime: i64,
    /// Its clock against the receiver's, from its heartbeats.
    pub clock: crate::clock::ClockOffset,
    /// How often it started again: a heartbeat numbered below the last and sent after it (a
    /// late one, overtaken on the way, was sent before it).
    pub restarts: u64,
}

impl NodeBeat {
    /// Its state, if the code is one the catalogue knows.
    pub fn state(&self) -> Option<NodeState> {
        NodeState::from_code(self.heartbeat.state).ok()
    }
}

/// The bus as seen from one receiver.
#[derive(Debug, Clone, Default)]
pub struct BusMonitor {
    channels: BTreeMap<String, Channel>,
    gaps: SeqGaps,
    nodes: BTreeMap<String, NodeBeat>,
    window_start: Option<i64>,
}

/// One channel in a [`Snapshot`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelRow {
    pub channel: String,
    /// Messages per second over the snapshot's window.
    pub rate_hz: f64,
    pub bytes_per_s: f64,
    /// Seconds since the last message (at the snapshot's time).
    pub last_seen_s: f64,
    pub messages: u64,
    pub bytes: u64,
    pub seq_gaps: i64,
    pub decode_errors: u64,
}

/// One node in a [`Snapshot`].
#[derive(Debug, Clone, PartialEq)]
pub struct NodeRow {
    pub node: String,
    pub state: Option<NodeState>,
    /// Seconds since its last heartbeat arrived.
    pub beat_age_s: f64,
    /// Milliseconds its clock is ahead of the receiver's (less the least delay seen).
    pub clock_ahead_ms: Option<f64>,
    pub heartbeat: HeartbeatT,
}

/// What the bus looked like over a window.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub at_utime: i64,
    pub window_s: f64,
    pub channels: Vec<ChannelRow>,
    pub nodes: Vec<NodeRow>,
}

impl BusMonitor {
    /// Counts one message received at `recv_utime` (receiver clock, µs).
    pub fn observe(&mut self, channel: &str, data: &[u8], recv_utime: i64) -> Verdict {
        self.window_start.get_or_insert(recv_utime);
        let c = self.channels.entry(channel.to_string()).or_default();
        c.messages += 1;
        c.window_messages += 1;
        c.bytes += data.len() as u64;
        c.window_bytes += data.len() as u64;
        c.last_recv_utime = recv_utime;
        let Some(ty) = catalogue_type(channel) else {
            return Verdict::Foreign;
        };
        let legacy = || {
            channels::LEGACY
                .iter()
                .filter(|(ch, _)| *ch == channel)
                .any(|(_, t)| matches!(lcmtypes::reencode(t, data), Some(Ok(_))))
        };
        if !matches!(lcmtypes::reencode(ty, data), Some(Ok(_))) && !legacy() {
            c.decode_errors += 1;
            return Verdict::DecodeError;
        }
        // Sequence numbers are per publisher, and every node publishes heartbeats.
        let mut key = channel.to_string();
        if channel == channels::HEARTBEAT {
            if let Ok(h) = HeartbeatT::decode(data) {
                key = format!("{channel}/{}", h.node);
                let last = self.nodes.get(&h.node);
                let mut clock = last.map(|b| b.clock).unwrap_or_default();
                clock.observe(h.utime, recv_utime);
                let again =
                    last.is_some_and(|b| h.seq < b.heartbeat.seq && h.utime > b.heartbeat.utime);
                let restarts = last.map_or(0, |b| b.restarts) + u64::from(again);
                self.nodes.insert(
                    h.node.clone(),
                    NodeBeat {
                        heartbeat: h,
                        recv_utime,
                        clock,
                        restarts,
                    },
                );
            }
        }
        if let (Some(seq), Some(utime)) = (seq_of(data), utime_of(data)) {
            c.seq_gaps = c
                .seq_gaps
                .saturating_add(self.gaps.observe(&key, seq, utime).gap_change());
        }
        Verdict::Decoded
    }

    /// The last heartbeat of `node`.
    pub fn node(&self, node: &str) -> Option<&NodeBeat> {
        self.nodes.get(node)
    }

    /// Every node heard from, by name.
    pub fn nodes(&self) -> &BTreeMap<String, NodeBeat> {
        &self.nodes
    }

    /// Totals per channel so far: (messages, sequence gaps, decode errors).
    pub fn totals(&self, channel: &str) -> Option<(u64, i64, u64)> {
        self.channels
            .get(channel)
            .map(|c| (c.messages, c.seq_gaps, c.decode_errors))
    }

    /// The bus at `now` (receiver clock); rates are over the window since the previous
    /// snapshot (or the first message), which then starts again.
    pub fn snapshot(&mut self, now: i64) -> Snapshot {
        let start = self.window_start.unwrap_or(now);
        let window_s = ((now - start) as f64 * 1e-6).max(1e-3);
        self.window_start = Some(now);
        let channels = self
            .channels
            .iter_mut()
            .map(|(name, c)| {
                let row = ChannelRow {
                    channel: name.clone(),
                    rate_hz: c.window_messages as f64 / window_s,
                    bytes_per_s: c.window_bytes as f64 / window_s,
                    last_seen_s: (now - c.last_recv_utime) as f64 * 1e-6,
                    messages: c.messages,
                    bytes: c.bytes,
                    seq_gaps: c.seq_gaps,
                    decode_errors: c.decode_errors,
                };
                c.window_messages = 0;
                c.window_bytes = 0;
                row
            })
            .collect();
        let nodes = self
            .nodes
            .iter()
            .map(|(name, b)| NodeRow {
                node: name.clone(),
                state: b.state(),
                beat_age_s: (now - b.recv_utime) as f64 * 1e-6,
                clock_ahead_ms: b.clock.ahead_us().map(|us| us as f64 / 1000.0),
                heartbeat: b.heartbeat.clone(),
            })
            .collect();
        Snapshot {
            at_utime: now,
            window_s,
            channels,
            nodes,
        }
    }
}

impl Snapshot {
    /// The table `rig status` prints.
    pub fn render(&self) -> String {
        let mut text = format!(
            "{:14} {:>8} {:>10} {:>10} {:>8} {:>6} {:>6}\n",
            "channel", "msg/s", "bytes/s", "last seen", "total", "gaps", "errors"
        );
        for c in &self.channels {
            text.push_str(&format!(
                "{:14} {:>8.1} {:>10.0} {:>8.2} s {:>8} {:>6} {:>6}\n",
                c.channel,
                c.rate_hz,
                c.bytes_per_s,
                c.last_seen_s,
                c.messages,
                c.seq_gaps,
                c.decode_errors
            ));
        }
        for n in &self.nodes {
            let h = &n.heartbeat;
            text.push_str(&format!(
                "node {:10} state {} in {} out {} decode_errors {} seq_gaps {} beat {:.1} s ago  clock {}  {}\n",
                n.node,
                h.state,
                h.messages_in,
                h.messages_out,
                h.decode_errors,
                h.seq_gaps,
                n.beat_age_s,
                n.clock_ahead_ms
                    .map_or("?".to_string(), |ms| format!("{ms:+.1} ms")),
                h.detail
            ));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::telestudy::{
        ArmCommandT, ArmStatusT, EstopT, GraspPlanT, HandPoseT, TrialControlT, WorldStateT,
    };

    const SEQ: i64 = 0x0102_0304_0506_0708;
    const UTIME: i64 = 0x1112_1314_1516_1718;

    /// Encodes a default message of type `T` with `seq` set, array lengths made consistent.
    fn encoded<T: Message>(mut m: T, set: impl FnOnce(&mut T)) -> Vec<u8> {
        set(&mut m);
        m.encode().expect("consistent default message")
    }

    #[test]
    fn every_catalogue_type_carries_its_utime_in_bytes_8_to_16_and_its_seq_in_16_to_24() {
        let all: Vec<(&str, Vec<u8>)> = vec![
            (
                channels::HAND_POSE,
                encoded(HandPoseT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::GRASP_PLAN,
                encoded(GraspPlanT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::MICO_COMMAND,
                encoded(ArmCommandT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::MICO_STATUS,
                encoded(ArmStatusT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::TRIAL_CONTROL,
                encoded(TrialControlT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::ESTOP,
                encoded(EstopT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::HEARTBEAT,
                encoded(HeartbeatT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
            (
                channels::WORLD_STATE,
                encoded(WorldStateT::default(), |m| {
                    m.seq = SEQ;
                    m.utime = UTIME;
                }),
            ),
        ];
        // One of each catalogue channel, no more, no fewer.
        let mut names: Vec<&str> = all.iter().map(|(c, _)| *c).collect();
        names.sort_unstable();
        let mut want: Vec<&str> = channels::CATALOGUE.iter().map(|(c, _)| *c).collect();
        want.sort_unstable();
        assert_eq!(names, want);
        for (channel, bytes) in &all {
            assert_eq!(seq_of(bytes), Some(SEQ), "{channel}");
            assert_eq!(utime_of(bytes), Some(UTIME), "{channel}");
            // And the catalogue type of the channel is the one encoded.
            assert!(
                matches!(
                    lcmtypes::reencode(catalogue_type(channel).unwrap(), bytes),
                    Some(Ok(_))
                ),
                "{channel}"
            );
        }
        assert_eq!(seq_of(&[0; 23]), None);
    }

    #[test]
    fn a_node_whose_heartbeats_count_again_later_restarted_and_a_late_one_did_not() {
        let mut m = BusMonitor::default();
        let beat = |seq: i64, utime: i64| {
            encoded(HeartbeatT::default(), |h| {
                h.node = "planner".into();
                h.seq = seq;
                h.utime = utime;
            })
        };
        for (seq, utime) in [(5, 50), (7, 70), (6, 60), (1, 100), (2, 110)] {
            m.observe(channels::HEARTBEAT, &beat(seq, utime), utime);
        }
        // 6 after 7 was sent before it (late); 1 after 6 was sent after it (a restart).
        assert_eq!(m.node("planner").unwrap().restarts, 1);
    }

    #[test]
    fn counts_rates_gaps_errors_and_heartbeats() {
        let mut m = BusMonitor::default();
        let pose = |seq| encoded(HandPoseT::default(), |p| p.seq = seq);
        for (i, seq) in [1, 2, 3, 6].into_iter().enumerate() {
            let v = m.observe(
                channels::HAND_POSE,
                &pose(seq),
                1_000_000 + i as i64 * 100_000,
            );
            assert_eq!(v, Verdict::Decoded);
        }
        assert_eq!(
            m.observe(channels::HAND_POSE, b"junk", 1_400_000),
            Verdict::DecodeError
        );
        // A replayed sample recorded before HAND_POSE had `lost` is its channel's type.
        let v1 = encoded(lcmtypes::telestudy::HandPoseV1T::default(), |p| p.seq = 7);
        assert_eq!(
            BusMonitor::default().observe(channels::HAND_POSE, &v1, 1_400_000),
            Verdict::Decoded
        );
        assert_eq!(m.observe("OTHER", b"x", 1_400_000), Verdict::Foreign);
        // Heartbeats: gaps per node, not per channel.
        for (node, seq) in [("a", 1), ("b", 1), ("a", 2), ("b", 2)] {
            let hb = encoded(HeartbeatT::default(), |h| {
                h.node = node.into();
                h.seq = seq;
            });
            m.observe(channels::HEARTBEAT, &hb, 1_500_000);
        }
        let s = m.snapshot(2_000_000);
        let hand = s
            .channels
            .iter()
            .find(|c| c.channel == channels::HAND_POSE)
            .unwrap();
        assert_eq!(
            (hand.messages, hand.seq_gaps, hand.decode_errors),
            (5, 2, 1)
        );
        assert!((hand.rate_hz - 5.0).abs() < 1e-9, "{}", hand.rate_hz);
        assert!((hand.last_seen_s - 0.6).abs() < 1e-9);
        let hb = s
            .channels
            .iter()
            .find(|c| c.channel == channels::HEARTBEAT)
            .unwrap();
        assert_eq!(hb.seq_gaps, 0);
        assert_eq!(s.nodes.len(), 2);
        assert!((s.nodes[0].beat_age_s - 0.5).abs() < 1e-9);
        assert!(s.render().contains("HAND_POSE"));
        // The window starts again: nothing since, no rate.
        let again = m.snapshot(3_000_000);
        assert_eq!(again.channels[0].rate_hz, 0.0);
        assert_eq!(m.totals(channels::HAND_POSE), Some((5, 2, 1)));
    }
}
