//! A TRIAL_CONTROL said again, byte for byte, every period until the next one is said: the
//! rig learns of a trial from that one datagram, so a lost one cost the whole trial (the
//! simulated operator never reached, the world never judged: a timeout with 0 attempts; issue
//! 21 item 5). A repeat carries the original's `seq` and `utime`, so every receiver reads it as
//! a duplicate ([`crate::seq`]) and acts on the message once; one that missed the original
//! acts on the repeat. In lockstep (`memq://`, which loses nothing) nothing is repeated, so
//! the recorded streams stay what they were.

use std::time::Duration;

use lcmtypes::channels;
use lcmtypes::telestudy::TrialControlT;

use crate::clock::micros;
use crate::outbox::Outbox;

/// The period the orchestrator and `rig trial` repeat at over a real bus.
pub const EVERY: Duration = Duration::from_millis(500);

#[derive(Debug, Clone, Default)]
pub struct Repeater {
    /// µs between repeats; `None`: never.
    every: Option<i64>,
    /// The last message said and when it is said again.
    last: Option<(TrialControlT, i64)>,
}

impl Repeater {
    pub fn new(every: Option<Duration>) -> Repeater {
        Repeater {
            every: every.map(micros).filter(|us| *us > 0),
            last: None,
        }
    }

    /// Publishes `m` on TRIAL_CONTROL, to be repeated from now on instead of the last one.
    pub fn say(&mut self, m: TrialControlT, now: i64, out: &mut Outbox) {
        out.publish(channels::TRIAL_CONTROL, &m);
        self.last = self.every.map(|every| (m, now.saturating_add(every)));
    }

    /// When the next repeat is due.
    pub fn next(&self) -> Option<i64> {
        self.last.as_ref().map(|(_, at)| *at)
    }

    /// Publishes the repeat if it is due.
    pub fn tick(&mut self, now: i64, out: &mut Outbox) {
        let (Some(every), Some((m, at))) = (self.every, self.last.as_mut()) else {
            return;
        };
        if now >= *at {
            out.publish(channels::TRIAL_CONTROL, m);
            *at = now.saturating_add(every);
        }
    }

    /// No more repeats (nothing is under way any more).
    pub fn stop(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcm::Message;

    #[test]
    fn the_last_message_is_repeated_byte_for_byte_until_the_next_or_the_stop() {
        let mut r = Repeater::new(Some(Duration::from_millis(500)));
        let mut out = Outbox::default();
        let m = |seq| TrialControlT {
            seq,
            utime: seq * 10,
            ..TrialControlT::default()
        };
        r.say(m(1), 0, &mut out);
        assert_eq!(r.next(), Some(500_000));
        r.tick(499_999, &mut out);
        r.tick(500_000, &mut out);
        r.tick(1_000_000, &mut out);
        r.say(m(2), 1_200_000, &mut out);
        r.tick(1_699_999, &mut out);
        r.tick(1_700_000, &mut out);
        let sent: Vec<Vec<u8>> = out.messages().iter().map(|(_, b)| b.clone()).collect();
        let enc = |s| m(s).encode().unwrap();
        assert_eq!(sent, [enc(1), enc(1), enc(1), enc(2), enc(2)]);
        r.stop();
        assert_eq!(r.next(), None);
        // Never, when told so (lockstep).
        let mut out = Outbox::default();
        let mut never = Repeater::new(None);
        never.say(m(3), 0, &mut out);
        never.tick(10_000_000, &mut out);
        assert_eq!(out.messages().len(), 1);
        assert_eq!(never.next(), None);
    }
}
