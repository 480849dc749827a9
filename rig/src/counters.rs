//! What every node counts and reports in its heartbeat, and sequence-gap detection: UDP loss
//! is visible, never silent.

use std::collections::HashMap;

use lcmtypes::telestudy::HeartbeatT;

/// A sequence jump larger than this is taken as a restarted publisher, not as loss.
pub const MAX_SEQ_GAP: i64 = 1_000_000;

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

/// Per channel, the last sequence number seen.
#[derive(Debug, Default, Clone)]
pub struct SeqGaps {
    last: HashMap<String, i64>,
}

impl SeqGaps {
    /// Messages missing between the last `seq` on `channel` and this one (0 for the first, a
    /// repeat, a step back or a restart).
    pub fn observe(&mut self, channel: &str, seq: i64) -> i64 {
        // Checked: sequence numbers are external input, their difference may not fit.
        let gap = match self.last.get(channel) {
            Some(&last) => seq
                .checked_sub(last)
                .filter(|d| (1..=MAX_SEQ_GAP).contains(d))
                .map_or(0, |d| d - 1),
            None => 0,
        };
        self.last.insert(channel.to_string(), seq);
        gap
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
            HeartbeatT::STATE_DEGRADED
        } else {
            HeartbeatT::STATE_RUNNING
        },
        messages_in: c.messages_in,
        messages_out: c.messages_out,
        decode_errors: c.decode_errors,
        seq_gaps: c.seq_gaps,
        detail,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_missing_messages_not_restarts() {
        let mut g = SeqGaps::default();
        assert_eq!(g.observe("A", 1), 0);
        assert_eq!(g.observe("A", 2), 0);
        assert_eq!(g.observe("A", 5), 2);
        assert_eq!(g.observe("B", 9), 0, "channels are separate");
        assert_eq!(g.observe("A", 1), 0, "a restarted publisher");
        assert_eq!(g.observe("A", 1 + MAX_SEQ_GAP + 1), 0);
        assert_eq!(g.observe("C", i64::MIN), 0);
        assert_eq!(
            g.observe("C", i64::MAX),
            0,
            "no overflow on hostile numbers"
        );
    }
}
