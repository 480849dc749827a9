//! The replay clock: a [`Player`] is a replay's position over messages at known times, pure
//! (the wall clock is passed in). It plays, pauses, steps a camera frame at a time (forward or
//! back), seeks and changes speed, and says which messages are due; it publishes nothing.

use std::ops::Range;
use std::time::{Duration, Instant};

use lcmtypes::channels;

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// This many times the recorded speed (1 = as recorded).
    Speed(f64),
    /// No waiting.
    Max,
}

/// The range the console's faster / slower keys move in (halving or doubling).
const SLOWEST: f64 = 1.0 / 16.0;
const FASTEST: f64 = 64.0;

impl Pace {
    pub fn faster(self) -> Pace {
        match self {
            Pace::Speed(x) => Pace::Speed((x * 2.0).min(FASTEST.max(x))),
            Pace::Max => Pace::Max,
        }
    }

    pub fn slower(self) -> Pace {
        match self {
            Pace::Speed(x) => Pace::Speed((x / 2.0).max(SLOWEST.min(x))),
            Pace::Max => Pace::Speed(FASTEST),
        }
    }

    /// "×1", "×0.25", "max".
    pub fn label(self) -> String {
        match self {
            Pace::Speed(x) => format!("×{x}"),
            Pace::Max => "max".into(),
        }
    }
}

/// What a running replay is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Pause when playing, play when paused (from the start again when at the end).
    Toggle,
    Play,
    Pause,
    /// Pause, and publish the next N camera frames (N < 0: go back and publish the one N
    /// frames before the last published).
    Step(i32),
    /// Move the position by this many seconds (publishing nothing skipped).
    Seek(f64),
    /// Move to this many seconds into the trial.
    SeekTo(f64),
    Faster,
    Slower,
    Pace(Pace),
    Quit,
}

impl Control {
    /// The line console's commands: `p` (pause / play), `play`, `pause`, `s [N]` (step N
    /// frames), `b [N]` (back N frames), `+S` / `-S` (seek S seconds), `g S` (go to S s),
    /// `faster`, `slower`, `speed X|max`, `q`.
    pub fn parse(line: &str) -> Result<Control, String> {
        let mut words = line.split_whitespace();
        let (Some(cmd), arg) = (words.next(), words.next()) else {
            return Err("an empty command".into());
        };
        if words.next().is_some() {
            return Err(format!("{line:?}: one command and at most one argument"));
        }
        let count = |arg: Option<&str>| -> Result<i32, String> {
            arg.map_or(Ok(1), |a| {
                a.parse::<i32>()
                    .ok()
                    .filter(|n| *n > 0)
                    .ok_or(format!("{a:?}: a number of frames, 1 or more"))
            })
        };
        let secs = |a: &str| -> Result<f64, String> {
            a.parse::<f64>()
                .ok()
                .filter(|s| s.is_finite())
                .ok_or(format!("{a:?}: seconds, as a number"))
        };
        Ok(match (cmd, arg) {
            ("p" | "toggle", None) => Control::Toggle,
            ("play", None) => Control::Play,
            ("pause", None) => Control::Pause,
            ("s" | "step", n) => Control::Step(count(n)?),
            ("b" | "back", n) => Control::Step(-count(n)?),
            ("g" | "goto", Some(s)) => Control::SeekTo(secs(s)?),
            ("faster", None) => Control::Faster,
            ("slower", None) => Control::Slower,
            ("speed", Some("max")) => Control::Pace(Pace::Max),
            ("speed", Some(x)) => match x.parse::<f64>() {
                Ok(x) if x.is_finite() && x > 0.0 => Control::Pace(Pace::Speed(x)),
                _ => return Err(format!("{x:?}: a speed above 0, or max")),
            },
            ("q" | "quit", None) => Control::Quit,
            (c, None) if c.starts_with(['+', '-']) => Control::Seek(secs(c)?),
            _ => {
                return Err(format!(
                    "{line:?}: the commands are p, play, pause, s [N], b [N], +S, -S, g S, \
                     faster, slower, speed X|max, q"
                ))
            }
        })
    }
}

/// Whether the replay is moving.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlayState {
    Playing,
    Paused,
    /// Past the last message (paused there).
    Ended,
}

impl PlayState {
    pub fn name(self) -> &'static str {
        match self {
            PlayState::Playing => "playing",
            PlayState::Paused => "paused",
            PlayState::Ended => "at the end",
        }
    }
}

/// Between passes of a loop, µs of trial time.
const PASS_GAP: i64 = 100_000;

/// A replay's clock and position over messages at known times.
#[derive(Debug, Clone)]
pub struct Player {
    /// µs since the run's first message, never decreasing.
    times: Vec<i64>,
    /// Where each camera frame starts (ascending, the first at 0).
    frames: Vec<usize>,
    /// The next message to publish.
    pos: usize,
    /// The trial time reached, µs (while playing: at `anchor`).
    clock: i64,
    /// While playing: the wall time at which the trial time was `clock`.
    anchor: Option<Instant>,
    /// Where a pass begins (`--start-offset`), µs.
    start: i64,
    ended: bool,
    pace: Pace,
    repeat: bool,
    passes: u32,
}

impl Player {
    /// Paused at the start. `times` are the messages' times (µs since the run's first
    /// message; a step back of the wall clock is held at the time before it); `frames` the
    /// indices where camera frames start.
    pub fn new(times: Vec<i64>, frames: Vec<usize>, pace: Pace, repeat: bool) -> Player {
        let mut t = times;
        // Times before the run's first message (a clock stepping back) are held at 0.
        if let Some(first) = t.first_mut() {
            *first = (*first).max(0);
        }
        for i in 1..t.len() {
            t[i] = t[i].max(t[i - 1]);
        }
        let mut frames: Vec<usize> = frames.into_iter().filter(|f| *f < t.len()).collect();
        frames.sort_unstable();
        frames.dedup();
        if !t.is_empty() && frames.first() != Some(&0) {
            frames.insert(0, 0);
        }
        Player {
            times: t,
            frames,
            pos: 0,
            clock: 0,
            anchor: None,
            start: 0,
            ended: false,
            pace,
            repeat,
            passes: 1,
        }
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The next message to publish (`len()` past the last).
    pub fn pos(&self) -> usize {
        self.pos
    }

    pub fn pace(&self) -> Pace {
        self.pace
    }

    /// Passes begun (with `--loop`, more than one).
    pub fn passes(&self) -> u32 {
        self.passes
    }

    pub fn state(&self) -> PlayState {
        match (self.anchor, self.ended) {
            (Some(_), _) => PlayState::Playing,
            (None, true) => PlayState::Ended,
            (None, false) => PlayState::Paused,
        }
    }

    /// The time of the last message, µs.
    pub fn duration(&self) -> i64 {
        self.times.last().copied().unwrap_or(0)
    }

    /// The trial time reached at `now`, µs.
    pub fn clock(&self, now: Instant) -> i64 {
        let Some(t0) = self.anchor else {
            return self.clock;
        };
        let played = match self.pace {
            Pace::Max => return self.duration().max(self.clock),
            Pace::Speed(x) => now.saturating_duration_since(t0).as_secs_f64() * 1e6 * x,
        };
        self.clock.saturating_add(played as i64)
    }

    /// The frame last published (1-based; 0 before the first) and how many there are.
    pub fn frame(&self) -> (usize, usize) {
        (
            self.frames.partition_point(|f| *f < self.pos),
            self.frames.len(),
        )
    }

    fn rebase(&mut self, now: Instant) {
        if self.anchor.is_some() {
            self.clock = self.clock(now);
            self.anchor = Some(now);
        }
    }

    /// Every pass begins `t` µs into the trial (paused there); past the end there is nothing
    /// to play.
    pub fn begin_at(&mut self, t: i64) {
        self.start = t.max(0);
        self.anchor = None;
        self.rewind();
    }

    /// To the start of a pass; false when it has nothing to play.
    fn rewind(&mut self) -> bool {
        self.pos = self.times.partition_point(|x| *x < self.start);
        self.clock = self.start.min(self.duration());
        self.ended = self.pos >= self.len();
        !self.ended
    }

    /// Plays on (at the end: from the start of a pass again).
    pub fn play(&mut self, now: Instant) {
        if self.anchor.is_some() || (self.pos >= self.len() && !self.rewind()) {
            return;
        }
        self.ended = false;
        self.anchor = Some(now);
    }

    pub fn pause(&mut self, now: Instant) {
        if self.anchor.is_some() {
            self.clock = self.clock(now).min(self.duration());
            self.anchor = None;
        }
    }

    /// The messages due at `now`, which are then behind the position. At the end it stops
    /// (or, with `repeat`, starts again: the next call gives the first messages again).
    pub fn due(&mut self, now: Instant) -> Range<usize> {
        if self.anchor.is_none() {
            return self.pos..self.pos;
        }
        let c = self.clock(now);
        let start = self.pos;
        let end = start + self.times[start..].partition_point(|t| *t <= c);
        self.pos = end;
        if end >= self.len() {
            if self.repeat && self.rewind() {
                // The next pass a moment after this one (never back to back, whatever its
                // length: a pass of one instant would otherwise flood the bus).
                self.passes += 1;
                self.clock -= PASS_GAP;
                self.anchor = Some(now);
            } else {
                self.clock = self.duration();
                self.anchor = None;
                self.ended = true;
            }
        }
        start..end
    }

    /// How long until the next message is due (while playing).
    pub fn wake(&self, now: Instant) -> Option<Duration> {
        self.anchor?;
        let next = *self.times.get(self.pos)?;
        Some(match self.pace {
            Pace::Max => Duration::ZERO,
            Pace::Speed(x) => {
                Duration::try_from_secs_f64(((next - self.clock(now)).max(0) as f64) * 1e-6 / x)
                    .unwrap_or(Duration::MAX)
            }
        })
    }

    /// Carries out `c` (but `Quit`, which is the caller's); the messages it publishes (a step).
    pub fn control(&mut self, c: Control, now: Instant) -> Range<usize> {
        match c {
            Control::Toggle if self.anchor.is_some() => self.pause(now),
            Control::Toggle | Control::Play => self.play(now),
            Control::Pause => self.pause(now),
            Control::Step(n) => return self.step(n, now),
            Control::Seek(s) => self.seek_to(self.clock(now).saturating_add((s * 1e6) as i64), now),
            Control::SeekTo(s) => self.seek_to((s * 1e6) as i64, now),
            Control::Faster => {
                self.rebase(now);
                self.pace = self.pace.faster();
            }
            Control::Slower => {
                self.rebase(now);
                self.pace = self.pace.slower();
            }
            Control::Pace(p) => {
                self.rebase(now);
                self.pace = p;
            }
            Control::Quit => {}
        }
        self.pos..self.pos
    }

    fn seek_to(&mut self, t: i64, now: Instant) {
        let t = t.clamp(0, self.duration());
        self.pos = self.times.partition_point(|x| *x < t);
        self.clock = t;
        self.ended = false;
        if self.anchor.is_some() {
            self.anchor = Some(now);
        }
    }

    /// The frame that starts at or after `i` ends here.
    fn frame_end(&self, i: usize) -> usize {
        let next = self.frames.partition_point(|f| *f <= i);
        self.frames.get(next).copied().unwrap_or(self.len())
    }

    fn step(&mut self, n: i32, now: Instant) -> Range<usize> {
        self.pause(now);
        let start = if n >= 0 {
            self.pos
        } else {
            // Back from the frame last published (the one holding pos - 1).
            let (shown, _) = self.frame();
            let back = usize::try_from(n.unsigned_abs()).unwrap_or(usize::MAX);
            match shown.checked_sub(1) {
                None => return self.pos..self.pos,
                Some(i) => self.frames[i.saturating_sub(back)],
            }
        };
        // Forward N frames; back, the one frame gone back to.
        let frames = if n > 0 { n.unsigned_abs() } else { 1 };
        let mut end = start;
        for _ in 0..frames {
            if end >= self.len() {
                break;
            }
            end = self.frame_end(end);
        }
        if end > start {
            self.pos = end;
            self.clock = self.times[end - 1];
            self.ended = false;
        }
        start..end
    }
}

/// Where camera frames start: at each HAND_POSE (what the tracker sends per camera frame; the
/// plan, the command and the statuses that follow belong to it); what comes before the first
/// one (the trial's TRIAL_CONTROL) belongs to the first frame. Without one among the messages
/// replayed, every message is a frame.
pub fn frame_starts<'a>(channels: impl Iterator<Item = &'a str>) -> Vec<usize> {
    let names: Vec<&str> = channels.collect();
    let poses: Vec<usize> = (0..names.len())
        .filter(|i| names[*i] == channels::HAND_POSE)
        .collect();
    if poses.is_empty() {
        return (0..names.len()).collect();
    }
    std::iter::once(0)
        .chain(poses.into_iter().skip(1))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten messages 100 ms apart; frames of three (0, 3, 6, 9).
    fn player(pace: Pace, repeat: bool) -> Player {
        let times = (0..10).map(|i| i * 100_000).collect();
        Player::new(times, vec![0, 3, 6, 9], pace, repeat)
    }

    fn ms(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn plays_with_the_recorded_timing_at_its_speed() {
        let t0 = Instant::now();
        let mut p = player(Pace::Speed(1.0), false);
        assert_eq!(p.due(t0), 0..0, "paused at the start");
        p.play(t0);
        assert_eq!(p.due(t0), 0..1);
        assert_eq!(p.wake(t0), Some(Duration::from_millis(100)));
        assert_eq!(p.due(ms(t0, 250)), 1..3);
        p.control(Control::Pace(Pace::Speed(2.0)), ms(t0, 250));
        // 250 ms in; at twice the speed, 400 ms of trial in the next 75 ms.
        assert_eq!(p.due(ms(t0, 325)), 3..5);
        assert_eq!(p.due(ms(t0, 10_000)), 5..10);
        assert_eq!(p.state(), PlayState::Ended);
        assert_eq!(p.due(ms(t0, 20_000)), 10..10);
    }

    #[test]
    fn paused_nothing_is_due_and_resuming_keeps_the_gaps() {
        let t0 = Instant::now();
        let mut p = player(Pace::Speed(1.0), false);
        p.play(t0);
        assert_eq!(p.due(ms(t0, 150)), 0..2);
        p.control(Control::Toggle, ms(t0, 150));
        assert_eq!(p.state(), PlayState::Paused);
        assert_eq!(p.due(ms(t0, 5_000)), 2..2);
        p.control(Control::Toggle, ms(t0, 5_000));
        // 150 ms of trial were played; message 2 (at 200 ms) is 50 ms away.
        assert_eq!(p.wake(ms(t0, 5_000)), Some(Duration::from_millis(50)));
        assert_eq!(p.due(ms(t0, 5_049)), 2..2);
        assert_eq!(p.due(ms(t0, 5_050)), 2..3);
    }

    #[test]
    fn steps_publish_whole_frames_forward_and_back() {
        let t0 = Instant::now();
        let mut p = player(Pace::Speed(1.0), false);
        assert_eq!(p.frame(), (0, 4));
        assert_eq!(p.control(Control::Step(1), t0), 0..3);
        assert_eq!(p.frame(), (1, 4));
        assert_eq!(p.control(Control::Step(2), t0), 3..9);
        assert_eq!(p.frame(), (3, 4));
        assert_eq!(p.clock(t0), 800_000, "at the frame's last message");
        // Back one: the frame before the one shown, published again.
        assert_eq!(p.control(Control::Step(-1), t0), 3..6);
        assert_eq!(p.frame(), (2, 4));
        assert_eq!(
            p.control(Control::Step(-5), t0),
            0..3,
            "not before the first"
        );
        assert_eq!(p.control(Control::Step(9), t0), 3..10, "not past the last");
        assert_eq!(p.control(Control::Step(1), t0), 10..10);
        // Stepping pauses a playing replay.
        p.control(Control::SeekTo(0.0), t0);
        p.play(t0);
        assert_eq!(p.control(Control::Step(1), t0), 0..3);
        assert_eq!(p.state(), PlayState::Paused);
    }

    #[test]
    fn seeking_moves_without_publishing_and_stays_in_the_trial() {
        let t0 = Instant::now();
        let mut p = player(Pace::Speed(1.0), false);
        assert_eq!(p.control(Control::Seek(0.45), t0), 5..5);
        assert_eq!(p.frame(), (2, 4));
        p.play(t0);
        assert_eq!(p.due(ms(t0, 60)), 5..6);
        p.control(Control::Seek(-10.0), ms(t0, 60));
        assert_eq!((p.pos(), p.clock(ms(t0, 60))), (0, 0));
        assert_eq!(p.due(ms(t0, 60)), 0..1);
        p.control(Control::SeekTo(99.0), ms(t0, 60));
        assert_eq!(p.clock(ms(t0, 60)), 900_000);
        assert_eq!(p.due(ms(t0, 60)), 9..10);
        assert_eq!(p.state(), PlayState::Ended);
        // Play at the end starts again.
        p.control(Control::Toggle, ms(t0, 70));
        assert_eq!(p.due(ms(t0, 70)), 0..1);
    }

    #[test]
    fn max_plays_everything_at_once_and_a_loop_starts_again() {
        let t0 = Instant::now();
        let mut p = player(Pace::Max, true);
        p.play(t0);
        assert_eq!(p.wake(t0), Some(Duration::ZERO));
        assert_eq!(p.due(t0), 0..10);
        assert_eq!((p.passes(), p.state()), (2, PlayState::Playing));
        assert_eq!(p.due(t0), 0..10);
        assert_eq!(p.passes(), 3);
        assert_eq!(Pace::Max.slower(), Pace::Speed(FASTEST));
        assert_eq!(Pace::Speed(1.0).faster(), Pace::Speed(2.0));
        assert_eq!(Pace::Speed(SLOWEST).slower(), Pace::Speed(SLOWEST));
        assert_eq!(Pace::Speed(100.0).faster(), Pace::Speed(100.0));
    }

    #[test]
    fn every_pass_of_a_loop_begins_at_the_start_offset_a_moment_after_the_last() {
        let t0 = Instant::now();
        let mut p = player(Pace::Speed(1.0), true);
        p.begin_at(450_000);
        assert_eq!((p.pos(), p.clock(t0)), (5, 450_000));
        p.play(t0);
        assert_eq!(p.due(ms(t0, 50)), 5..6);
        assert_eq!(p.due(ms(t0, 450)), 6..10);
        assert_eq!(p.passes(), 2);
        // The next pass: 100 ms of trial time later, from message 5 again.
        assert_eq!(p.due(ms(t0, 549)), 5..5);
        assert_eq!(p.due(ms(t0, 600)), 5..6);
        // Past the end there is nothing to play, looped or not.
        let mut p = player(Pace::Speed(1.0), true);
        p.begin_at(2_000_000);
        assert_eq!(p.state(), PlayState::Ended);
        p.play(t0);
        assert_eq!((p.due(t0), p.state()), (10..10, PlayState::Ended));
        // A pass of one instant loops a moment apart, not back to back.
        let mut p = Player::new(vec![0], vec![0], Pace::Speed(1.0), true);
        p.play(t0);
        assert_eq!(p.due(t0), 0..1);
        assert_eq!(p.due(t0), 0..0);
        assert_eq!(p.wake(t0), Some(Duration::from_millis(100)));
    }

    #[test]
    fn extreme_seeks_and_speeds_stay_in_range() {
        let t0 = Instant::now();
        let mut p = player(Pace::Speed(1e-300), false);
        p.play(t0);
        assert_eq!(p.due(t0), 0..1);
        assert_eq!(p.wake(t0), Some(Duration::MAX));
        p.control(Control::Seek(1e300), t0);
        assert_eq!(p.clock(t0), 900_000);
        p.control(Control::Seek(-1e300), t0);
        assert_eq!(p.clock(t0), 0);
        // Times before the run's first message are held at its start.
        let mut p = Player::new(vec![-500, -100, 300], vec![], Pace::Speed(1.0), false);
        p.control(Control::SeekTo(0.0), t0);
        assert_eq!((p.pos(), p.duration()), (0, 300));
    }

    #[test]
    fn an_empty_replay_ends_at_once_and_a_clock_stepping_back_is_held() {
        let t0 = Instant::now();
        let mut p = Player::new(Vec::new(), Vec::new(), Pace::Speed(1.0), true);
        p.play(t0);
        assert_eq!(p.due(t0), 0..0);
        assert_eq!(p.state(), PlayState::Ended);
        assert_eq!(p.control(Control::Step(1), t0), 0..0);
        assert_eq!(p.control(Control::Step(-1), t0), 0..0);
        let mut p = Player::new(vec![0, 300, 200, 400], vec![], Pace::Speed(1.0), false);
        assert_eq!(p.frame(), (0, 1));
        p.play(t0);
        assert_eq!(p.due(t0 + Duration::from_micros(300)), 0..3);
    }

    #[test]
    fn frames_start_at_each_hand_pose() {
        let chans = [
            "TRIAL_CONTROL",
            "HAND_POSE",
            "GRASP_PLAN",
            "HAND_POSE",
            "MICO_STATUS",
        ];
        // The TRIAL_CONTROL before the first HAND_POSE is part of the first frame.
        assert_eq!(frame_starts(chans.into_iter()), vec![0, 3]);
        assert_eq!(
            frame_starts(["HAND_POSE", "X", "HAND_POSE"].into_iter()),
            vec![0, 2]
        );
        assert_eq!(frame_starts(["A", "B"].into_iter()), vec![0, 1]);
    }

    #[test]
    fn line_commands_parse_and_bad_ones_say_why() {
        assert_eq!(Control::parse("p"), Ok(Control::Toggle));
        assert_eq!(Control::parse(" s "), Ok(Control::Step(1)));
        assert_eq!(Control::parse("s 3"), Ok(Control::Step(3)));
        assert_eq!(Control::parse("b 2"), Ok(Control::Step(-2)));
        assert_eq!(Control::parse("+2.5"), Ok(Control::Seek(2.5)));
        assert_eq!(Control::parse("-10"), Ok(Control::Seek(-10.0)));
        assert_eq!(Control::parse("g 4"), Ok(Control::SeekTo(4.0)));
        assert_eq!(Control::parse("speed max"), Ok(Control::Pace(Pace::Max)));
        assert_eq!(
            Control::parse("speed 0.5"),
            Ok(Control::Pace(Pace::Speed(0.5)))
        );
        assert_eq!(Control::parse("q"), Ok(Control::Quit));
        for bad in [
            "", "s 0", "s x", "speed 0", "speed -1", "+x", "g", "jump", "s 1 2", "+inf",
        ] {
            assert!(Control::parse(bad).is_err(), "{bad:?}");
        }
    }
}
