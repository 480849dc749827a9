//! What every node has in common, written once: its name, what it counts, sequence-gap
//! detection per channel (UDP loss is visible, never silent), its heartbeat schedule, and the
//! heartbeat itself ([`NodeCore`]).

use std::collections::HashMap;
use std::time::Duration;

use lcmtypes::channels;
use lcmtypes::telestudy::HeartbeatT;

use crate::clock::micros;
use crate::outbox::Outbox;
use crate::wire::{Code, NodeState};

pub use crate::seq::Arrival;
use crate::seq::SeqStream;
pub use crate::seq::MAX_SEQ_GAP;

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counters {
    pub messages_in: i64,
    pub messages_out: i64,
    pub decode_errors: i64,
    /// Decoded but refused (invalid values, commands while latched).
    pub rejected: i64,
    pub seq_gaps: i64,
    pub publish_errors: i64,
}

impl Counters {
    /// Counts one message the node asked to publish: sent, or failed.
    pub fn published(&mut self, ok: bool) {
        if ok {
            self.messages_out += 1;
        } else {
            self.publish_errors += 1;
        }
    }
}

/// A node's heartbeat schedule, and the counters it last reported (DEGRADED means trouble
/// since then, not ever).
#[derive(Debug, Clone, Default)]
struct Beat {
    seq: i64,
    next: i64,
    period: i64,
    reported: Counters,
}

impl Beat {
    /// The first heartbeat is due at `now`, then every `period` µs.
    fn new(now: i64, period: i64) -> Beat {
        Beat {
            seq: 0,
            next: now,
            period: period.max(1),
            reported: Counters::default(),
        }
    }

    fn next(&self) -> i64 {
        self.next
    }

    fn is_due(&self, now: i64) -> bool {
        now >= self.next
    }

    /// The last heartbeat, in state STOPPING.
    fn farewell(&mut self, node: &str, now: i64, c: &Counters) -> HeartbeatT {
        let mut hb = self.beat(node, now, c, "stopping".into());
        hb.state = NodeState::Stopping.code();
        hb
    }

    /// The heartbeat for `now`; the next one is due a period later.
    fn beat(&mut self, node: &str, now: i64, c: &Counters, detail: String) -> HeartbeatT {
        self.seq += 1;
        let prev = std::mem::replace(&mut self.reported, *c);
        self.next = now.saturating_add(self.period);
        heartbeat(node, now, self.seq, c, &prev, detail)
    }
}

/// Per channel, its publisher's stream ([`crate::seq`]).
#[derive(Debug, Default, Clone)]
pub struct SeqGaps {
    streams: HashMap<String, SeqStream>,
}

impl SeqGaps {
    /// What this message (`seq`, sent at `utime`) is on `channel`'s stream; its
    /// [`Arrival::gap_change`] is how it changes the messages missing there.
    pub fn observe(&mut self, channel: &str, seq: i64, utime: i64) -> Arrival {
        let stream = match self.streams.get_mut(channel) {
            Some(s) => s,
            None => self.streams.entry(channel.to_string()).or_default(),
        };
        stream.observe(seq, utime)
    }
}

/// A heartbeat from counters: DEGRADED when something was refused, undecodable or unsent
/// since `previous` (the counters at the last heartbeat).
pub fn heartbeat(
    node: &str,
    now: i64,
    seq: i64,
    c: &Counters,
    previous: &Counters,
    detail: String,
) -> HeartbeatT {
    let trouble = c.rejected > previous.rejected
        || c.decode_errors > previous.decode_errors
        || c.publish_errors > previous.publish_errors;
    HeartbeatT {
        utime: now,
        seq,
        node: node.to_string(),
        state: if trouble {
            NodeState::Degraded
        } else {
            NodeState::Running
        }
        .code(),
        messages_in: c.messages_in,
        messages_out: c.messages_out,
        decode_errors: c.decode_errors,
        seq_gaps: c.seq_gaps,
        detail,
    }
}

/// The part of every node that is the same in all of them: its name (the one in its
/// heartbeats, which the supervisor and the orchestrator match), its counters, the sequence
/// gaps it has seen per channel, and its heartbeat schedule.
#[derive(Debug, Clone)]
pub struct NodeCore {
    name: &'static str,
    pub counters: Counters,
    gaps: SeqGaps,
    beat: Beat,
}

impl NodeCore {
    /// The first heartbeat is due at `now`, then every `period`.
    pub fn new(name: &'static str, now: i64, period: Duration) -> NodeCore {
        NodeCore {
            name,
            counters: Counters::default(),
            gaps: SeqGaps::default(),
            beat: Beat::new(now, micros(period)),
        }
    }

    pub fn name(&self) -> &'static str {
        self.name
    }

    /// A message arrived (decoded or not).
    pub fn received(&mut self) {
        self.counters.messages_in += 1;
    }

    pub fn decode_error(&mut self) {
        self.counters.decode_errors += 1;
    }

    /// A message decoded but was refused (invalid values, an unknown code).
    pub fn rejected(&mut self) {
        self.counters.rejected += 1;
    }

    /// Counts the messages missing before `seq` (sent at `utime`) on `channel`, or one of
    /// them arriving late; what the message was (act on it only if [`Arrival::is_newest`]: a
    /// [`Arrival::Duplicate`] is a repeat, e.g. of TRIAL_CONTROL, which the orchestrator sends
    /// again until the next, and a late one is superseded).
    pub fn observe_seq(&mut self, channel: &str, seq: i64, utime: i64) -> Arrival {
        let arrival = self.gaps.observe(channel, seq, utime);
        self.counters.seq_gaps = self.counters.seq_gaps.saturating_add(arrival.gap_change());
        arrival
    }

    /// Counts one message the node asked to publish: sent, or failed.
    pub fn published(&mut self, ok: bool) {
        self.counters.published(ok);
    }

    /// Heartbeats from now on at `now`, then every `period` (the counters are kept).
    pub fn reschedule(&mut self, now: i64, period: Duration) {
        self.beat = Beat {
            reported: self.beat.reported,
            ..Beat::new(now, micros(period))
        };
    }

    /// When the next heartbeat is due.
    pub fn next_beat(&self) -> i64 {
        self.beat.next()
    }

    pub fn beat_due(&self, now: i64) -> bool {
        self.beat.is_due(now)
    }

    /// The heartbeat for `now` (the next one is due a period later), `detail` its free text.
    pub fn heartbeat(&mut self, now: i64, detail: String) -> HeartbeatT {
        self.beat.beat(self.name, now, &self.counters, detail)
    }

    /// Publishes the heartbeat if it is due; `detail` is only computed then.
    pub fn beat_if_due(
        &mut self,
        now: i64,
        out: &mut Outbox,
        detail: impl FnOnce(&Counters) -> String,
    ) {
        if self.beat.is_due(now) {
            let d = detail(&self.counters);
            let hb = self.heartbeat(now, d);
            out.publish(channels::HEARTBEAT, &hb);
        }
    }

    /// The last word: a heartbeat in state STOPPING.
    pub fn farewell(&mut self, now: i64, out: &mut Outbox) {
        let hb = self.beat.farewell(self.name, now, &self.counters);
        out.publish(channels::HEARTBEAT, &hb);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_missing_messages_per_channel_not_restarts() {
        let mut g = SeqGaps::default();
        let mut gap = |c: &str, seq: i64, utime: i64| g.observe(c, seq, utime).gap_change();
        assert_eq!(gap("A", 1, 10), 0);
        assert_eq!(gap("A", 2, 20), 0);
        assert_eq!(gap("A", 5, 50), 2);
        assert_eq!(gap("B", 9, 15), 0, "channels are separate");
        assert_eq!(gap("A", 3, 30), -1, "a late one is no longer missing");
        assert_eq!(gap("A", 1, 60), 0, "a restarted publisher");
        assert_eq!(gap("A", 1 + MAX_SEQ_GAP + 1, 70), 0);
        assert_eq!(gap("C", i64::MIN, 0), 0);
        assert_eq!(gap("C", i64::MAX, 0), 0, "no overflow on hostile numbers");
        assert_eq!(g.observe("C", i64::MAX, 0), Arrival::Duplicate);
    }
}
