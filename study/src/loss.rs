//! What the message log could not hold, counted: a listener cannot log a datagram it never
//! received, but every catalogue message carries its publisher's `seq` and every heartbeat its
//! node's `messages_out`, so what was lost on the way is counted per publisher, never hidden.
//!
//! [`LossLedger`] sees every message the session received, in order, and keeps:
//! - per publisher and channel, the messages received and the gaps in their sequence numbers,
//!   as [`rig::seq`] reads them: a forward jump of more than one counts the skipped as
//!   missing, one of them arriving late (a reordering link) takes its gap back, a repeat is a
//!   duplicate, a step back to a newer message or a jump over `MAX_SEQ_GAP` is a restarted
//!   publisher, not loss;
//! - per node that sends heartbeats, what it said it published before its last heartbeat heard
//!   (`messages_out`) against what was received from it before that heartbeat; the difference
//!   is what it published that never arrived. When its first heartbeat (seq 1) was heard the
//!   count covers its whole life; when the log began after the node (a live rig already up)
//!   it covers the window from its first heartbeat heard, where messages the node sent just
//!   before that heartbeat in the same burst (not yet in its `messages_out`) can make the
//!   count one or two high; likewise a last heartbeat that is an ordinary beat sent after a
//!   status in its burst (not a farewell, which is sent alone) can make it one or two low.
//!
//! A publisher's loss is the larger of the two (each misses what the other sees: gaps after
//! the last heartbeat, or trailing messages no later one reveals); the session's `lost` is
//! their sum: exact where every node's whole life was heard up to its farewell (every
//! simulated session), within the bounds above otherwise. Pure: no IO, unit-tested.

use std::borrow::Cow;
use std::collections::BTreeMap;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{EstopT, HeartbeatT};
use rig::clock::ClockOffset;
use rig::role::Role;
use rig::seq::SeqStream;
use rig::wire::{Code, NodeState};
use store::{NodeLoss, PublisherLoss};

/// The node that publishes a message, as the rig's nodes do: heartbeats carry their node's
/// name, each data channel has one publishing node, and an ESTOP names its source (the
/// session engine's, "experimenter", is the orchestrator's). `None` for what is not a
/// catalogue message (liblcm's self-test, foreign channels) or does not decode.
pub fn publisher(channel: &str, data: &[u8]) -> Option<String> {
    source(channel, data).map(Cow::into_owned)
}

/// [`publisher`], without an allocation for the channels one role publishes.
fn source(channel: &str, data: &[u8]) -> Option<Cow<'static, str>> {
    let role = match channel {
        c if c == channels::HAND_POSE => Role::Tracker,
        c if c == channels::GRASP_PLAN || c == channels::MICO_COMMAND => Role::Planner,
        c if c == channels::MICO_STATUS => Role::Mico,
        c if c == channels::WORLD_STATE => Role::World,
        c if c == channels::TRIAL_CONTROL => Role::Orchestrator,
        c if c == channels::HEARTBEAT => {
            return HeartbeatT::decode(data).ok().map(|h| Cow::Owned(h.node))
        }
        c if c == channels::ESTOP => {
            let source = EstopT::decode(data).ok()?.source;
            return Some(if source == crate::engine::ESTOP_SOURCE {
                Cow::Borrowed(Role::Orchestrator.name())
            } else {
                Cow::Owned(source)
            });
        }
        _ => return None,
    };
    Some(Cow::Borrowed(role.name()))
}

/// The `seq` of a node's first heartbeat (`rig::node_core`'s counter starts at 1).
const FIRST_BEAT: i64 = 1;

#[derive(Debug, Clone, Default)]
struct Stream {
    received: u64,
    seq: SeqStream,
}

/// A node's heartbeats: the first heard and the last, each with what had been received from
/// the node before it.
#[derive(Debug, Clone)]
struct Beats {
    count: u64,
    first_out: i64,
    first_received: u64,
    last_out: i64,
    last_received: u64,
    farewell: bool,
    /// What earlier lives of the node (before a restart reset its counters) lost.
    lost_before: u64,
}

impl Beats {
    fn lost(&self) -> u64 {
        let published = self.last_out.saturating_sub(self.first_out);
        let received = (self.last_received - self.first_received) as i64;
        self.lost_before
            .saturating_add(published.saturating_sub(received).max(0) as u64)
    }
}

/// Every message a session received, counted for what was lost before it arrived.
#[derive(Debug, Clone, Default)]
pub struct LossLedger {
    /// Per publisher, per channel.
    streams: BTreeMap<String, BTreeMap<String, Stream>>,
    received_from: BTreeMap<String, u64>,
    nodes: BTreeMap<String, Beats>,
    /// Per node, its clock against the receiver's (kept across its restarts: same host).
    clocks: BTreeMap<String, NodeClock>,
}

/// A node's clock over a session: the estimate now, and the least and the most it was.
#[derive(Debug, Clone, Copy, Default)]
struct NodeClock {
    offset: ClockOffset,
    least: i64,
    most: i64,
}

impl NodeClock {
    fn observe(&mut self, sent: i64, received: i64) {
        self.offset.observe(sent, received);
        let now = self.offset.ahead_us().unwrap_or(0);
        let first = self.offset.samples() == 1;
        self.least = if first { now } else { self.least.min(now) };
        self.most = if first { now } else { self.most.max(now) };
    }
}

impl LossLedger {
    /// One message received at `recv_utime` (the receiver's clock), in the order received.
    pub fn observe(&mut self, channel: &str, data: &[u8], recv_utime: i64) {
        // A heartbeat names its publisher: decoded once, for both.
        let beat = if channel == channels::HEARTBEAT {
            match HeartbeatT::decode(data) {
                Ok(h) => Some(h),
                Err(_) => return,
            }
        } else {
            None
        };
        let from = match &beat {
            Some(h) => Cow::Borrowed(h.node.as_str()),
            None => match source(channel, data) {
                Some(f) => f,
                None => return,
            },
        };
        let before = self.received_from.get(from.as_ref()).copied().unwrap_or(0);
        if let Some(h) = &beat {
            self.beat(&from, h, before);
            match self.clocks.get_mut(from.as_ref()) {
                Some(c) => c.observe(h.utime, recv_utime),
                None => self
                    .clocks
                    .entry(from.to_string())
                    .or_default()
                    .observe(h.utime, recv_utime),
            }
        }
        let channels = match self.streams.get_mut(from.as_ref()) {
            Some(c) => c,
            None => self.streams.entry(from.to_string()).or_default(),
        };
        let s = match channels.get_mut(channel) {
            Some(s) => s,
            None => channels.entry(channel.to_string()).or_default(),
        };
        s.received += 1;
        if let (Some(seq), Some(utime)) = (rig::monitor::seq_of(data), rig::monitor::utime_of(data))
        {
            s.seq.observe(seq, utime);
        }
        match self.received_from.get_mut(from.as_ref()) {
            Some(n) => *n += 1,
            None => {
                self.received_from.insert(from.into_owned(), 1);
            }
        }
    }

    fn beat(&mut self, node: &str, h: &HeartbeatT, received_before: u64) {
        let farewell = NodeState::from_code(h.state) == Ok(NodeState::Stopping);
        match self.nodes.get_mut(node) {
            Some(b) if h.messages_out >= b.last_out => {
                b.count += 1;
                b.last_out = h.messages_out;
                b.last_received = received_before;
                b.farewell = farewell;
            }
            // A restarted node counts from zero again: its earlier life's loss is kept.
            Some(b) => {
                let lost_before = b.lost();
                let since = if h.seq == FIRST_BEAT {
                    b.last_received
                } else {
                    received_before
                };
                *b = Beats {
                    count: b.count + 1,
                    first_out: if h.seq == FIRST_BEAT {
                        0
                    } else {
                        h.messages_out
                    },
                    first_received: since,
                    last_out: h.messages_out,
                    last_received: received_before,
                    farewell,
                    lost_before,
                };
            }
            None => {
                // Its first heartbeat heard: the node's life so far is in the window
                // (everything received from it before, against `messages_out`), so what it
                // published before this heartbeat and in the same burst is not missed.
                let (first_out, first_received) = if h.seq == FIRST_BEAT {
                    (0, 0)
                } else {
                    (h.messages_out, received_before)
                };
                self.nodes.insert(
                    node.to_string(),
                    Beats {
                        count: 1,
                        first_out,
                        first_received,
                        last_out: h.messages_out,
                        last_received: received_before,
                        farewell,
                        lost_before: 0,
                    },
                );
            }
        }
    }

    /// Whether every node heard so far has said farewell (its last heartbeat is STOPPING),
    /// leaving out `except` (e.g. nodes that stay on the LAN after the session).
    pub fn all_farewells(&self, except: &[&str]) -> bool {
        self.nodes
            .iter()
            .filter(|(n, _)| !except.contains(&n.as_str()))
            .all(|(_, b)| b.farewell)
    }

    /// Whether `node`'s last heartbeat heard is its farewell.
    pub fn said_farewell(&self, node: &str) -> bool {
        self.nodes.get(node).is_some_and(|b| b.farewell)
    }

    /// Per publisher and channel.
    pub fn publishers(&self) -> Vec<PublisherLoss> {
        self.streams
            .iter()
            .flat_map(|(publisher, channels)| {
                channels.iter().map(move |(channel, s)| PublisherLoss {
                    publisher: publisher.clone(),
                    channel: channel.clone(),
                    received: s.received,
                    seq_gaps: s.seq.gaps,
                    late: s.seq.late,
                    duplicates: s.seq.duplicates,
                })
            })
            .collect()
    }

    /// Per node that sent heartbeats.
    pub fn nodes(&self) -> Vec<NodeLoss> {
        self.nodes
            .iter()
            .map(|(node, b)| {
                let clock = self.clocks.get(node);
                NodeLoss {
                    node: node.clone(),
                    heartbeats: b.count,
                    first_out: b.first_out,
                    messages_out: b.last_out,
                    received: b.last_received - b.first_received,
                    lost: b.lost(),
                    farewell: b.farewell,
                    clock_ahead_us: clock.and_then(|c| c.offset.ahead_us()),
                    clock_ahead_least_us: clock.map(|c| c.least),
                    clock_ahead_most_us: clock.map(|c| c.most),
                }
            })
            .collect()
    }

    /// Messages counted lost: per publisher the larger of its sequence gaps and its
    /// heartbeats' deficit, summed.
    pub fn lost(&self) -> u64 {
        self.streams
            .iter()
            .map(|(publisher, channels)| {
                let gaps = channels.values().map(|s| s.seq.gaps).sum::<u64>();
                gaps.max(self.nodes.get(publisher).map_or(0, Beats::lost))
            })
            .fold(0u64, u64::saturating_add)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::telestudy::GraspPlanT;

    fn plan(seq: i64) -> Vec<u8> {
        GraspPlanT {
            seq,
            ..GraspPlanT::default()
        }
        .encode()
        .unwrap()
    }

    fn beat(node: &str, seq: i64, out: i64, state: NodeState) -> Vec<u8> {
        HeartbeatT {
            seq,
            node: node.into(),
            messages_out: out,
            state: state.code(),
            ..HeartbeatT::default()
        }
        .encode()
        .unwrap()
    }

    /// The planner: a heartbeat, then `plans` (seqs), then its farewell counting `out`.
    fn planner(plans: &[i64], out: i64) -> LossLedger {
        let mut l = LossLedger::default();
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 1, 0, NodeState::Running),
            0,
        );
        for s in plans {
            l.observe(channels::GRASP_PLAN, &plan(*s), 0);
        }
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 2, out, NodeState::Stopping),
            0,
        );
        l
    }

    #[test]
    fn nothing_lost_is_nothing_counted() {
        let l = planner(&[1, 2, 3], 4);
        assert_eq!(l.lost(), 0);
        let n = &l.nodes()[0];
        assert_eq!(
            (n.received, n.messages_out, n.lost, n.farewell),
            (4, 4, 0, true)
        );
        assert!(l.all_farewells(&[]));
    }

    #[test]
    fn a_skipped_sequence_number_is_counted_by_both_measures() {
        let l = planner(&[1, 2, 4], 5);
        assert_eq!(l.lost(), 1);
        let p = l
            .publishers()
            .into_iter()
            .find(|p| p.channel == channels::GRASP_PLAN)
            .unwrap();
        assert_eq!((p.received, p.seq_gaps), (3, 1));
        assert_eq!(l.nodes()[0].lost, 1);
    }

    #[test]
    fn a_reordered_link_loses_nothing_and_a_duplicating_one_adds_nothing() {
        // 3 overtaken by 4 (late, not lost); 5 twice.
        let l = planner(&[1, 2, 4, 3, 5, 5], 6);
        assert_eq!(l.lost(), 0);
        let p = l
            .publishers()
            .into_iter()
            .find(|p| p.channel == channels::GRASP_PLAN)
            .unwrap();
        assert_eq!((p.received, p.seq_gaps, p.late, p.duplicates), (6, 0, 1, 1));
        // A loss among them is still one.
        assert_eq!(planner(&[1, 4, 3, 5, 5], 6).lost(), 1);
    }

    #[test]
    fn a_trailing_loss_only_the_heartbeat_sees_is_counted() {
        // Plans 4 and 5 never arrived; no later plan reveals the gap, the farewell does.
        let l = planner(&[1, 2, 3], 6);
        assert_eq!(l.publishers()[0].seq_gaps, 0);
        assert_eq!(l.lost(), 2);
    }

    #[test]
    fn a_gap_after_the_last_heartbeat_is_counted_by_sequence() {
        let mut l = planner(&[1, 2, 3], 4);
        l.observe(channels::GRASP_PLAN, &plan(7), 0);
        assert_eq!(l.lost(), 3);
    }

    #[test]
    fn restarts_and_hostile_sequence_numbers_are_not_loss() {
        let mut l = LossLedger::default();
        for s in [5, 6, 1, 2, i64::MAX, i64::MIN, 3] {
            l.observe(channels::GRASP_PLAN, &plan(s), 0);
        }
        assert_eq!(l.lost(), 0);
        // A node whose counters went back (restarted) starts a new window; the old one's
        // deficit stays counted.
        let mut l = planner(&[1, 2], 5);
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 1, 0, NodeState::Running),
            0,
        );
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 2, 1, NodeState::Running),
            0,
        );
        assert_eq!(l.nodes()[0].lost, 2);
        assert!(!l.all_farewells(&[]));
        assert!(l.all_farewells(&["planner"]));
    }

    #[test]
    fn what_a_node_sent_just_before_its_first_heartbeat_is_in_its_count() {
        // The first plan went out in the same burst as heartbeat 1, which does not count it.
        let mut l = LossLedger::default();
        l.observe(channels::GRASP_PLAN, &plan(1), 0);
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 1, 0, NodeState::Running),
            0,
        );
        l.observe(channels::GRASP_PLAN, &plan(2), 0);
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 2, 3, NodeState::Stopping),
            0,
        );
        assert_eq!(l.lost(), 0);
        let n = &l.nodes()[0];
        assert_eq!((n.first_out, n.received, n.messages_out), (0, 3, 3));
        // Heard from the middle of its life (a live rig already up): from that heartbeat on.
        let mut l = LossLedger::default();
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 7, 40, NodeState::Running),
            0,
        );
        l.observe(channels::GRASP_PLAN, &plan(30), 0);
        l.observe(
            channels::HEARTBEAT,
            &beat("planner", 8, 43, NodeState::Running),
            0,
        );
        assert_eq!((l.nodes()[0].received, l.lost()), (2, 1));
    }

    #[test]
    fn each_node_s_clock_is_estimated_from_its_heartbeats_across_its_restarts() {
        let mut l = LossLedger::default();
        let at = |seq: i64, utime: i64| {
            HeartbeatT {
                utime,
                seq,
                node: "tracker".into(),
                ..HeartbeatT::default()
            }
            .encode()
            .unwrap()
        };
        // 80 ms ahead, delays 2 and 0.5 ms; then restarted (seq 1 again), still ahead.
        l.observe(channels::HEARTBEAT, &at(1, 1_080_000), 1_002_000);
        l.observe(channels::HEARTBEAT, &at(2, 2_080_000), 2_000_500);
        l.observe(channels::HEARTBEAT, &at(1, 3_080_000), 3_001_000);
        let n = &l.nodes()[0];
        assert_eq!(n.clock_ahead_us, Some(79_500));
        assert_eq!(
            (n.clock_ahead_least_us, n.clock_ahead_most_us),
            (Some(78_000), Some(79_500))
        );
    }

    #[test]
    fn undecodable_and_foreign_messages_are_not_attributed() {
        let mut l = LossLedger::default();
        l.observe("LCM_SELF_TEST", b"self test", 0);
        l.observe(channels::HEARTBEAT, b"\x00\x01", 0);
        assert!(l.publishers().is_empty());
        assert_eq!(l.lost(), 0);
    }
}
