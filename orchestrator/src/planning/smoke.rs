//! The smoke run: publish one message on every catalogue channel over LCM, receive them all
//! back through the same transport, and report what was seen.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcm::{DecodeError, Lcm, Message, RawMessage, Url};
use lcmtypes::channels::{self, CATALOGUE};
use lcmtypes::telestudy::{
    ArmCommandT, ArmStatusT, EstopT, GraspPlanT, HandPoseT, HeartbeatT, TrialControlT, WorldStateT,
};

/// What the smoke run needs.
#[derive(Debug, Clone)]
pub struct SmokeConfig {
    /// `None`: `LCM_DEFAULT_URL` or liblcm's default.
    pub url: Option<Url>,
    /// How long to wait for the messages to come back.
    pub timeout: Duration,
}

#[derive(Debug, thiserror::Error)]
pub enum SmokeError {
    #[error("LCM transport")]
    Lcm(#[from] lcm::Error),
    #[error("no message came back on {missing:?} within {timeout:?} (is multicast routed to this host? see README, Deployment)")]
    Missing {
        missing: Vec<&'static str>,
        timeout: Duration,
    },
}

/// One catalogue message as received.
#[derive(Debug, Clone, PartialEq)]
pub struct Seen {
    pub channel: String,
    pub type_name: &'static str,
    pub fingerprint: u64,
    pub bytes: usize,
    /// Decoded fields, or why it did not decode.
    pub summary: Result<String, DecodeError>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SmokeReport {
    pub url: String,
    pub published: usize,
    /// By channel, in catalogue order.
    pub seen: Vec<Seen>,
}

impl SmokeReport {
    pub fn decode_errors(&self) -> usize {
        self.seen.iter().filter(|s| s.summary.is_err()).count()
    }

    /// Plain-text rendering for the terminal.
    pub fn render(&self) -> String {
        let lines: Vec<tui::StatusLine> = self
            .seen
            .iter()
            .map(|s| tui::StatusLine {
                label: s.channel.clone(),
                value: format!(
                    "{:<26} {:#018x} {:>4} B  {}",
                    s.type_name,
                    s.fingerprint,
                    s.bytes,
                    match &s.summary {
                        Ok(t) => t.clone(),
                        Err(e) => format!("DECODE ERROR: {e}"),
                    }
                ),
            })
            .collect();
        format!(
            "LCM {}: published {} messages, received {} back, {} decode errors\n{}",
            self.url,
            self.published,
            self.seen.len(),
            self.decode_errors(),
            tui::render_plain(&lines)
        )
    }
}

fn fingerprint_of(type_name: &str) -> u64 {
    lcmtypes::TYPES
        .iter()
        .find(|(n, _)| *n == type_name)
        .map_or(0, |(_, f)| *f)
}

fn decode_summary(channel: &str, data: &[u8]) -> Result<String, DecodeError> {
    Ok(match channel {
        channels::HAND_POSE => {
            let m = HandPoseT::decode(data)?;
            format!(
                "seq={} tracking={} position={:?} fingers={:?}",
                m.seq, m.tracking, m.position, m.fingers
            )
        }
        channels::GRASP_PLAN => {
            let m = GraspPlanT::decode(data)?;
            format!(
                "hand_seq={} controller={} p_task={:?} status={}",
                m.hand_seq, m.controller, m.p_task, m.status_text
            )
        }
        channels::MICO_COMMAND => {
            let m = ArmCommandT::decode(data)?;
            format!(
                "position={:?} finger_turns={:?}",
                m.position, m.finger_turns
            )
        }
        channels::MICO_STATUS => {
            let m = ArmStatusT::decode(data)?;
            format!("state={} estop_latched={}", m.state, m.estop_latched)
        }
        channels::TRIAL_CONTROL => {
            let m = TrialControlT::decode(data)?;
            format!(
                "session={} trial={} task={} phase={}",
                m.session, m.trial, m.task, m.phase
            )
        }
        channels::ESTOP => {
            let m = EstopT::decode(data)?;
            format!("engage={} source={}", m.engage, m.source)
        }
        channels::HEARTBEAT => {
            let m = HeartbeatT::decode(data)?;
            format!("node={} state={}", m.node, m.state)
        }
        channels::WORLD_STATE => {
            let m = WorldStateT::decode(data)?;
            format!("object_state={} attempts={}", m.object_state, m.attempts)
        }
        _ => String::from("(not a catalogue channel)"),
    })
}

/// One plausible message per catalogue channel, encoded.
fn samples(utime: i64) -> Result<Vec<(&'static str, Vec<u8>)>, lcm::EncodeError> {
    let hand = HandPoseT {
        utime,
        seq: 0,
        tracking: true,
        confidence: 0.9,
        position: vec![0.05, 0.40, 0.12],
        orientation: vec![1.0, 0.0, 0.0, 0.0],
        fingers: vec![0.1, 0.2, 0.2, 0.3, 0.3],
        lost: HandPoseT::LOST_NONE,
    };
    let plan = GraspPlanT {
        utime,
        hand_seq: 0,
        hand_utime: utime,
        controller: GraspPlanT::CONTROLLER_KNITRO,
        num_tasks: 3,
        p_task: vec![0.8, 0.3, 0.78],
        num_combinations: 8,
        p_human: planner::descriptor(
            &[0.8, 0.3, 0.78]
                .iter()
                .filter_map(|p| planner::Probability::new(*p).ok())
                .collect::<Vec<_>>(),
        ),
        p_robot: vec![0.125; 8],
        status: GraspPlanT::STATUS_OK,
        status_text: "smoke".into(),
        ..Default::default()
    };
    let cmd = ArmCommandT {
        utime,
        position: vec![0.05, 0.40, 0.12],
        orientation: vec![1.0, 0.0, 0.0, 0.0],
        finger_turns: vec![3400.0; 3],
        max_linear_speed: 0.2,
        max_angular_speed: 0.6,
        ..Default::default()
    };
    let status = ArmStatusT {
        utime,
        state: ArmStatusT::STATE_IDLE,
        last_command_seq: -1,
        ..Default::default()
    };
    let trial = TrialControlT {
        utime,
        session: "smoke".into(),
        participant: "P00".into(),
        phase: TrialControlT::PHASE_TRAINING,
        arbitration_gain: 1.0,
        ..Default::default()
    };
    let estop = EstopT {
        utime,
        engage: false,
        source: "smoke".into(),
        reason: "reset request (no-op)".into(),
        ..Default::default()
    };
    let hb = HeartbeatT {
        utime,
        node: "smoke".into(),
        state: HeartbeatT::STATE_RUNNING,
        ..Default::default()
    };
    let world = WorldStateT {
        utime,
        object_state: WorldStateT::OBJECT_STANDING,
        ..Default::default()
    };
    Ok(vec![
        (channels::HAND_POSE, hand.encode()?),
        (channels::GRASP_PLAN, plan.encode()?),
        (channels::MICO_COMMAND, cmd.encode()?),
        (channels::MICO_STATUS, status.encode()?),
        (channels::TRIAL_CONTROL, trial.encode()?),
        (channels::ESTOP, estop.encode()?),
        (channels::HEARTBEAT, hb.encode()?),
        (channels::WORLD_STATE, world.encode()?),
    ])
}

/// Runs the smoke test. `utime` stamps the messages (the caller's clock).
pub fn run(cfg: &SmokeConfig, utime: i64) -> Result<SmokeReport, SmokeError> {
    let lcm = Lcm::new(cfg.url.as_ref().map(Url::as_str))?;
    let got: Arc<Mutex<BTreeMap<String, RawMessage>>> = Arc::default();
    let g = Arc::clone(&got);
    let regex = CATALOGUE
        .iter()
        .map(|(c, _)| *c)
        .collect::<Vec<_>>()
        .join("|");
    let _sub = lcm.subscribe_raw(&regex, move |m| {
        let mut g = g.lock().unwrap_or_else(|e| e.into_inner());
        g.entry(m.channel.clone()).or_insert(m);
    })?;
    let msgs = samples(utime).map_err(lcm::Error::Encode)?;
    for (channel, bytes) in &msgs {
        lcm.publish_raw(channel, bytes)?;
    }
    let deadline = Instant::now() + cfg.timeout;
    let count = || got.lock().unwrap_or_else(|e| e.into_inner()).len();
    while count() < msgs.len() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            let have = got.lock().unwrap_or_else(|e| e.into_inner());
            return Err(SmokeError::Missing {
                missing: CATALOGUE
                    .iter()
                    .map(|(c, _)| *c)
                    .filter(|c| !have.contains_key(*c))
                    .collect(),
                timeout: cfg.timeout,
            });
        }
        lcm.handle_timeout(left.min(Duration::from_millis(100)))?;
    }
    let have = got.lock().unwrap_or_else(|e| e.into_inner());
    let seen = CATALOGUE
        .iter()
        .filter_map(|(c, t)| {
            have.get(*c).map(|m| Seen {
                channel: m.channel.clone(),
                type_name: t,
                fingerprint: fingerprint_of(t),
                bytes: m.data.len(),
                summary: decode_summary(c, &m.data),
            })
        })
        .collect();
    Ok(SmokeReport {
        url: cfg
            .url
            .as_ref()
            .map(|u| u.to_string())
            .or_else(|| std::env::var("LCM_DEFAULT_URL").ok())
            .unwrap_or_else(|| "udpm://239.255.76.67:7667?ttl=0 (liblcm default)".into()),
        published: msgs.len(),
        seen,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memq_smoke_sees_the_whole_catalogue() {
        let cfg = SmokeConfig {
            url: Some(Url::parse("memq://").unwrap()),
            timeout: Duration::from_secs(5),
        };
        let r = run(&cfg, 1).unwrap();
        assert_eq!(r.published, 8);
        assert_eq!(r.seen.len(), 8);
        assert_eq!(r.decode_errors(), 0);
        assert!(r.render().contains("HAND_POSE"));
        assert!(r.seen[1]
            .summary
            .as_ref()
            .unwrap()
            .contains("p_task=[0.8, 0.3, 0.78]"));
    }
}
