//! One publisher's messages on one channel, read by the `seq` and `utime` every catalogue
//! message carries: what never arrived, what arrived after later ones (a link that reorders),
//! what arrived twice (a link that duplicates), and a publisher that restarted. Written once
//! for the nodes' counters, the bus monitor and the session's loss ledger.
//!
//! A forward jump of `d` counts `d − 1` missing and remembers their numbers (the newest
//! [`REMEMBERED`]); one of them arriving later takes its gap back. A step back to a message
//! no newer than the newest (`utime` ≤ its `utime`) is that late one, or one from before the
//! stream's first message (sent before it, overtaken by it: late, and what lies between the
//! two was never counted missing), or else a duplicate; a step back to a *newer* message, or
//! a jump beyond [`MAX_SEQ_GAP`], is a restarted publisher counting from the start again (not
//! loss). Pure, no IO.

use std::collections::BTreeSet;

/// A sequence jump larger than this is taken as a restarted publisher, not as loss.
pub const MAX_SEQ_GAP: i64 = 1_000_000;

/// How many missing numbers a stream remembers, so that one arriving late is taken back off
/// its gaps (at 1 kHz, 4 s of loss).
pub const REMEMBERED: usize = 4096;

/// What one message was, against what came before it on its stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The stream's first message.
    First,
    /// The one after the newest.
    Next,
    /// After this many were skipped (counted missing).
    Skipping(u64),
    /// One counted missing, arriving after later ones: no longer missing.
    Late,
    /// Older than every message before it on the stream (sent before the first one heard,
    /// which overtook it): late, and nothing was counted missing for it.
    Earlier,
    /// A message already received (or too old to tell).
    Duplicate,
    /// The publisher counts from the start again.
    Restart,
}

impl Arrival {
    /// Newer than every message before it on the stream: what a receiver acts on. A late
    /// one, or one from before the first, is older than what it already acted on (the state
    /// it carries is superseded), and a duplicate was acted on once.
    pub fn is_newest(self) -> bool {
        matches!(
            self,
            Arrival::First | Arrival::Next | Arrival::Skipping(_) | Arrival::Restart
        )
    }

    /// How much this arrival changes the stream's missing count.
    pub fn gap_change(self) -> i64 {
        match self {
            Arrival::Skipping(n) => i64::try_from(n).unwrap_or(i64::MAX),
            Arrival::Late => -1,
            _ => 0,
        }
    }
}

/// One publisher's stream on one channel.
#[derive(Debug, Clone, Default)]
pub struct SeqStream {
    /// The newest message's `seq` and `utime`.
    newest: Option<(i64, i64)>,
    /// The oldest `seq` heard since the stream began (or restarted): below it nothing was
    /// counted missing.
    oldest: i64,
    /// Numbers between the oldest and the first message heard that have not arrived (the
    /// newest [`REMEMBERED`]): one arriving is [`Arrival::Earlier`] too, not a duplicate.
    unheard: BTreeSet<i64>,
    /// Numbers counted missing, the newest [`REMEMBERED`] of them.
    missing: BTreeSet<i64>,
    /// Messages missing now (skipped, less those that arrived late).
    pub gaps: u64,
    /// Messages that arrived after later ones.
    pub late: u64,
    /// Messages received twice.
    pub duplicates: u64,
}

impl SeqStream {
    /// The message `seq` sent at `utime` (the publisher's clock) has arrived.
    pub fn observe(&mut self, seq: i64, utime: i64) -> Arrival {
        let Some((newest, newest_utime)) = self.newest else {
            self.newest = Some((seq, utime));
            self.oldest = seq;
            return Arrival::First;
        };
        // Checked: sequence numbers are external input, their difference may not fit.
        match seq.checked_sub(newest) {
            Some(1) => {
                self.newest = Some((seq, utime));
                Arrival::Next
            }
            Some(d) if (2..=MAX_SEQ_GAP).contains(&d) => {
                let skipped = (d - 1) as u64;
                let from = (newest + 1).max(seq - REMEMBERED as i64);
                self.missing.extend(from..seq);
                while self.missing.len() > REMEMBERED {
                    self.missing.pop_first();
                }
                self.gaps += skipped;
                self.newest = Some((seq, utime));
                Arrival::Skipping(skipped)
            }
            Some(d) if d <= 0 && utime <= newest_utime => {
                if self.missing.remove(&seq) {
                    self.gaps = self.gaps.saturating_sub(1);
                    self.late += 1;
                    Arrival::Late
                } else if self.unheard.remove(&seq) {
                    self.late += 1;
                    Arrival::Earlier
                } else if seq < self.oldest
                    && self
                        .oldest
                        .checked_sub(seq)
                        .is_some_and(|d| d <= MAX_SEQ_GAP)
                {
                    let from = (seq + 1).max(self.oldest.saturating_sub(REMEMBERED as i64));
                    self.unheard.extend(from..self.oldest);
                    while self.unheard.len() > REMEMBERED {
                        self.unheard.pop_first();
                    }
                    self.oldest = seq;
                    self.late += 1;
                    Arrival::Earlier
                } else {
                    self.duplicates += 1;
                    Arrival::Duplicate
                }
            }
            _ => {
                self.missing.clear();
                self.unheard.clear();
                self.newest = Some((seq, utime));
                self.oldest = seq;
                Arrival::Restart
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Observes `(seq, utime)` pairs; the arrivals.
    fn run(s: &mut SeqStream, msgs: &[(i64, i64)]) -> Vec<Arrival> {
        msgs.iter().map(|&(q, t)| s.observe(q, t)).collect()
    }

    #[test]
    fn in_order_and_skipping() {
        let mut s = SeqStream::default();
        use Arrival::*;
        assert_eq!(
            run(&mut s, &[(1, 10), (2, 20), (5, 50), (6, 60)]),
            [First, Next, Skipping(2), Next]
        );
        assert_eq!((s.gaps, s.late, s.duplicates), (2, 0, 0));
    }

    #[test]
    fn a_late_message_takes_its_gap_back_once_and_a_repeat_is_a_duplicate() {
        let mut s = SeqStream::default();
        use Arrival::*;
        // 3 overtaken by 4 and 5; then 3 again, and 5 again.
        assert_eq!(
            run(
                &mut s,
                &[
                    (1, 10),
                    (2, 20),
                    (4, 40),
                    (5, 50),
                    (3, 30),
                    (3, 30),
                    (5, 50)
                ]
            ),
            [First, Next, Skipping(1), Next, Late, Duplicate, Duplicate]
        );
        assert_eq!((s.gaps, s.late, s.duplicates), (0, 1, 2));
        let changes: i64 = [Skipping(1), Late].iter().map(|a| a.gap_change()).sum();
        assert_eq!(changes, 0);
    }

    /// The first message heard overtook older ones (a reordering link as the stream is first
    /// heard): they are late, not duplicates, and nothing between them and it was missing;
    /// a repeat of one of them is a duplicate.
    #[test]
    fn messages_older_than_the_first_heard_are_late_not_duplicates() {
        let mut s = SeqStream::default();
        use Arrival::*;
        assert_eq!(
            run(
                &mut s,
                &[
                    (10, 100),
                    (11, 110),
                    (8, 80),
                    (9, 90),
                    (8, 80),
                    (5, 50),
                    (12, 120)
                ]
            ),
            [First, Next, Earlier, Earlier, Duplicate, Earlier, Next]
        );
        assert_eq!((s.gaps, s.late, s.duplicates), (0, 3, 1));
        // After a restart the stream begins again from its new first message.
        assert_eq!(s.observe(1, 1_000), Restart);
        assert_eq!(s.observe(0, 990), Earlier);
        assert_eq!(s.observe(0, 990), Duplicate);
        assert_eq!(s.gaps, 0);
    }

    #[test]
    fn a_restarted_publisher_is_not_loss_and_its_old_gaps_stay() {
        let mut s = SeqStream::default();
        use Arrival::*;
        // Message 2 lost; the publisher restarts (seq 1 again, later clock); its old 2 turns
        // up after: older than the newest, not remembered any more: a duplicate.
        assert_eq!(
            run(&mut s, &[(1, 10), (3, 30), (1, 100), (2, 110), (2, 20)]),
            [First, Skipping(1), Restart, Next, Duplicate]
        );
        assert_eq!(s.gaps, 1);
        assert_eq!(s.observe(2 + MAX_SEQ_GAP + 1, 120), Restart);
    }

    #[test]
    fn only_the_newest_missing_numbers_are_remembered() {
        let mut s = SeqStream::default();
        s.observe(0, 0);
        s.observe(10_000, 1);
        assert_eq!(s.gaps, 9_999);
        assert_eq!(s.observe(100, 0), Arrival::Duplicate, "forgotten");
        assert_eq!(s.observe(9_999, 0), Arrival::Late);
        assert_eq!(s.gaps, 9_998);
    }

    #[test]
    fn hostile_numbers_do_not_overflow() {
        let mut s = SeqStream::default();
        s.observe(i64::MIN, i64::MIN);
        assert_eq!(s.observe(i64::MAX, i64::MAX), Arrival::Restart);
        assert_eq!(s.observe(i64::MIN, i64::MAX), Arrival::Restart);
        assert_eq!(s.observe(i64::MAX - 1, 0), Arrival::Restart);
        assert_eq!(s.observe(i64::MAX, 0), Arrival::Next);
        // Older than the oldest by more than any gap: too old to tell.
        let far = i64::MAX - 1 - MAX_SEQ_GAP - 5;
        assert_eq!(s.observe(far, 0), Arrival::Duplicate);
        assert_eq!(s.observe(i64::MAX - 3, 0), Arrival::Earlier);
        assert_eq!(s.observe(i64::MAX - 2, 0), Arrival::Earlier);
        assert_eq!(s.gaps, 0);
        // At the bottom of the numbers.
        let mut s = SeqStream::default();
        s.observe(i64::MIN + 1, i64::MIN);
        assert_eq!(s.observe(i64::MIN, i64::MIN), Arrival::Earlier);
        assert_eq!(s.observe(i64::MIN, i64::MIN), Arrival::Duplicate);
    }
}
