//! A run's HAND_POSE and GRASP_PLAN messages as rows of the store (`hand_pose_rows`,
//! `plan_rows`: the `hand_samples` and `plans` views), and back. The writer decodes each into
//! its row and re-encodes the row as SQLite will hand it back; only when that gives the
//! payload byte for byte is the message stored as its row alone (half a study's database
//! otherwise). Every reader of messages passes [`encode`] to the store to get the bytes back.

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{GraspPlanT, HandPoseT, HandPoseV1T};
use planner::{Controller, Probability};
use rig::wire::Code;
use store::{Decoded, HandRow, LoggedMessage, PlanRow};

/// The features, weights and tasks of the study's schema (a plan of another shape is kept
/// whole).
const FEATURES: usize = 9;
const TASKS: usize = 3;
const COMBINATIONS: usize = 1 << TASKS;

fn arr<const N: usize>(v: &[f64]) -> [Option<f64>; N] {
    std::array::from_fn(|i| v.get(i).copied())
}

/// The message's own utime and, during a run, its decoded row (and whether that row holds it
/// byte for byte).
pub fn decode(m: &mut LoggedMessage) {
    m.utime = m
        .payload
        .get(8..16)
        .and_then(|b| b.try_into().ok())
        .map(i64::from_be_bytes)
        .filter(|_| rig::monitor::catalogue_type(&m.channel).is_some());
    if m.run_id.is_none() {
        return;
    }
    m.decoded = if m.channel == channels::HAND_POSE {
        // Version 2, or version 1 (recorded before `lost`): the row says which (`lost` NULL).
        HandPoseT::decode(&m.payload)
            .map(|h| {
                let lost = Some(i64::from(h.lost));
                (h, lost)
            })
            .or_else(|_| HandPoseV1T::decode(&m.payload).map(|h| (HandPoseT::from(h), None)))
            .ok()
            .filter(|(h, _)| !h.confidence.is_nan())
            .map(|(h, lost)| {
                let fingers: Vec<f64> = h.fingers.iter().map(|f| f64::from(*f)).collect();
                Decoded::Hand(Box::new(HandRow {
                    utime: h.utime,
                    seq: h.seq,
                    tracking: h.tracking,
                    confidence: f64::from(h.confidence),
                    position: arr(&h.position),
                    orientation: arr(&h.orientation),
                    fingers: arr(&fingers),
                    lost,
                }))
            })
    } else if m.channel == channels::GRASP_PLAN {
        // SQLite stores a NaN as NULL, and these columns are NOT NULL: such a plan would fail
        // its whole batch. It is kept as its payload only.
        GraspPlanT::decode(&m.payload)
            .ok()
            .filter(|p| !p.objective.is_nan() && !p.gamma.is_nan())
            .map(|p| {
                Decoded::Plan(Box::new(PlanRow {
                    utime: p.utime,
                    seq: p.seq,
                    hand_seq: p.hand_seq,
                    controller: Controller::from_code(p.controller)
                        .ok()
                        .map(|c| c.name().to_string()),
                    status: p.status,
                    objective: p.objective,
                    iterations: p.iterations,
                    solve_us: p.solve_us,
                    gamma: p.gamma,
                    p_task: arr(&p.p_task),
                    robot: arr(&p.robot_features),
                    human: arr(&p.human_features),
                    p_robot: arr(&p.p_robot),
                    hand_utime: Some(p.hand_utime),
                    weights: arr(&p.weights),
                    status_text: Some(p.status_text),
                }))
            })
    } else {
        None
    };
    m.payload_in_row = m
        .decoded
        .as_ref()
        .and_then(encode)
        .is_some_and(|bytes| bytes == m.payload);
}

/// A value as SQLite hands it back: a NaN comes back NULL and −0.0 as 0.0 (a REAL column
/// stores an integral value as an integer), so a row holding either cannot re-encode.
fn stored(x: f64) -> Option<f64> {
    (!x.is_nan() && x.to_bits() != (-0.0f64).to_bits()).then_some(x)
}

fn all<const N: usize>(v: &[Option<f64>; N]) -> Option<Vec<f64>> {
    v.iter().map(|x| x.and_then(stored)).collect()
}

fn floats<const N: usize>(v: &[Option<f64>; N]) -> Option<Vec<f32>> {
    // The row's values came from f32 (exact in f64), so the cast back is exact.
    Some(all(v)?.into_iter().map(|x| x as f32).collect())
}

/// The message a row came from, byte for byte; `None` for a row that cannot give it (a value
/// SQLite does not keep exactly, a shape other than the study's, a row logged before schema 3).
pub fn encode(d: &Decoded) -> Option<Vec<u8>> {
    match d {
        Decoded::Hand(h) => {
            let v1 = HandPoseV1T {
                utime: h.utime,
                seq: h.seq,
                tracking: h.tracking,
                confidence: stored(h.confidence)? as f32,
                position: all(&h.position)?,
                orientation: all(&h.orientation)?,
                fingers: floats(&h.fingers)?,
            };
            match h.lost {
                None => v1.encode().ok(),
                Some(lost) => HandPoseT {
                    lost: i8::try_from(lost).ok()?,
                    ..HandPoseT::from(v1)
                }
                .encode()
                .ok(),
            }
        }
        Decoded::Plan(p) => {
            let p_task = all(&p.p_task)?;
            let tasks: Vec<Probability> = p_task
                .iter()
                .map(|x| Probability::new(*x).ok())
                .collect::<Option<_>>()?;
            let controller = Controller::parse(p.controller.as_deref()?)?;
            GraspPlanT {
                utime: p.utime,
                seq: p.seq,
                hand_seq: p.hand_seq,
                hand_utime: p.hand_utime?,
                controller: controller.code(),
                num_tasks: TASKS as i8,
                p_task,
                num_combinations: COMBINATIONS as i16,
                // The planner publishes eq. 1 of the tasks it planned for; a plan whose P^H is
                // anything else does not re-encode and keeps its payload.
                p_human: planner::descriptor(&tasks),
                p_robot: all(&p.p_robot)?,
                num_human_features: FEATURES as i16,
                human_features: all(&p.human)?,
                num_robot_features: FEATURES as i16,
                robot_features: all(&p.robot)?,
                num_weights: FEATURES as i16,
                weights: all(&p.weights)?,
                gamma: stored(p.gamma)?,
                objective: stored(p.objective)?,
                iterations: p.iterations,
                solve_us: p.solve_us,
                status: p.status,
                status_text: p.status_text.clone()?,
            }
            .encode()
            .ok()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hand() -> HandPoseT {
        HandPoseT {
            utime: 1_700_000_000_123_456,
            seq: 42,
            tracking: true,
            confidence: 0.87,
            position: vec![0.12, -0.3, 1.0 / 3.0],
            orientation: vec![0.5, 0.5, -0.5, 0.5],
            fingers: vec![0.0, 0.1, 0.7, 1.0, 0.333],
            lost: HandPoseT::LOST_NONE,
        }
    }

    fn plan() -> GraspPlanT {
        let p = [0.8, 0.15, 0.6];
        let tasks: Vec<Probability> = p.iter().map(|x| Probability::new(*x).unwrap()).collect();
        GraspPlanT {
            utime: 1_700_000_000_200_000,
            seq: 9,
            hand_seq: 42,
            hand_utime: 1_700_000_000_123_456,
            controller: Controller::Knitro.code(),
            num_tasks: 3,
            p_task: p.to_vec(),
            num_combinations: 8,
            p_human: planner::descriptor(&tasks),
            p_robot: (0..8).map(|k| f64::from(k) / 28.0).collect(),
            num_human_features: 9,
            human_features: (0..9).map(|k| 0.1 * f64::from(k) - 0.35).collect(),
            num_robot_features: 9,
            robot_features: (0..9).map(|k| 0.07 * f64::from(k) + 1e-9).collect(),
            num_weights: 9,
            weights: (0..9).map(|k| 1.0 - 0.09 * f64::from(k)).collect(),
            gamma: 0.731,
            objective: 1.25e-3,
            iterations: 17,
            solve_us: 412,
            status: GraspPlanT::STATUS_HOLD,
            status_text: "hold: stale input".into(),
        }
    }

    fn logged(channel: &str, payload: Vec<u8>, run_id: Option<i64>) -> LoggedMessage {
        let mut m = LoggedMessage {
            session_id: 1,
            run_id,
            recv_utime: 5,
            utime: None,
            channel: channel.into(),
            payload,
            decoded: None,
            payload_in_row: false,
        };
        decode(&mut m);
        m
    }

    #[test]
    fn the_study_s_messages_are_held_by_their_rows_byte_for_byte() {
        let h = logged(channels::HAND_POSE, hand().encode().unwrap(), Some(1));
        let p = logged(channels::GRASP_PLAN, plan().encode().unwrap(), Some(1));
        for m in [&h, &p] {
            assert!(m.payload_in_row, "{}", m.channel);
            assert_eq!(encode(m.decoded.as_ref().unwrap()).unwrap(), m.payload);
        }
        assert_eq!(h.utime, Some(hand().utime));
        // Between trials nothing is decoded: the payload is all there is.
        let between = logged(channels::HAND_POSE, hand().encode().unwrap(), None);
        assert!(between.decoded.is_none() && !between.payload_in_row);
    }

    /// A study recorded before HAND_POSE had `lost`: its samples are rows too, and come back
    /// as they were recorded (version 1), byte for byte; version 2 keeps its reason.
    #[test]
    fn a_version_1_hand_sample_comes_back_as_version_1() {
        let h = hand();
        let v1 = HandPoseV1T {
            utime: h.utime,
            seq: h.seq,
            tracking: false,
            confidence: h.confidence,
            position: h.position.clone(),
            orientation: h.orientation.clone(),
            fingers: h.fingers.clone(),
        };
        let bytes = v1.encode().unwrap();
        assert!(
            HandPoseT::decode(&bytes).is_err(),
            "the versions differ on the wire"
        );
        let m = logged(channels::HAND_POSE, bytes.clone(), Some(1));
        assert!(m.payload_in_row);
        let Some(Decoded::Hand(row)) = &m.decoded else {
            panic!("not rowed: {:?}", m.decoded)
        };
        assert_eq!(row.lost, None);
        assert_eq!(encode(m.decoded.as_ref().unwrap()).unwrap(), bytes);
        // Readers see it as version 2, its only reason "no hand".
        assert_eq!(
            lcmtypes::decode_hand_pose(&bytes).unwrap().lost,
            HandPoseT::LOST_NO_HAND
        );
        let mut v2 = hand();
        v2.tracking = false;
        v2.lost = HandPoseT::LOST_NO_DEPTH;
        let m = logged(channels::HAND_POSE, v2.encode().unwrap(), Some(1));
        assert!(m.payload_in_row);
        assert_eq!(
            encode(m.decoded.as_ref().unwrap()).unwrap(),
            v2.encode().unwrap()
        );
    }

    #[test]
    fn a_message_its_row_cannot_give_back_keeps_its_payload() {
        let keeps = |channel: &str, bytes: Vec<u8>| {
            let m = logged(channel, bytes, Some(1));
            assert!(m.decoded.is_some(), "still in the view");
            assert!(!m.payload_in_row, "{:?}", m.decoded);
        };
        let mut h = hand();
        h.position[1] = -0.0; // stored as 0.0
        keeps(channels::HAND_POSE, h.encode().unwrap());
        let mut h = hand();
        h.fingers[2] = f32::NAN; // stored as NULL
        keeps(channels::HAND_POSE, h.encode().unwrap());
        let mut p = plan();
        p.p_human[3] += 1e-12; // not eq. 1 of its tasks
        keeps(channels::GRASP_PLAN, p.encode().unwrap());
        let mut p = plan();
        p.controller = 9; // no such controller: the row says NULL
        keeps(channels::GRASP_PLAN, p.encode().unwrap());
        let mut p = plan();
        p.num_weights = 8;
        p.weights.pop();
        keeps(channels::GRASP_PLAN, p.encode().unwrap());
        let mut p = plan();
        p.num_tasks = 2;
        p.p_task.pop();
        p.num_combinations = 4;
        p.p_human.truncate(4);
        p.p_robot.truncate(4);
        keeps(channels::GRASP_PLAN, p.encode().unwrap());
    }

    #[test]
    fn a_nan_where_the_row_needs_a_number_leaves_the_message_whole_and_unrowed() {
        let mut p = plan();
        p.objective = f64::NAN;
        let m = logged(channels::GRASP_PLAN, p.encode().unwrap(), Some(1));
        assert!(m.decoded.is_none() && !m.payload_in_row);
        let mut h = hand();
        h.confidence = f32::NAN;
        let m = logged(channels::HAND_POSE, h.encode().unwrap(), Some(1));
        assert!(m.decoded.is_none() && !m.payload_in_row);
    }

    /// Through a real database: every message comes back byte for byte, whether its row holds
    /// it or it kept its payload, with values SQLite stores in its own ways (integral reals as
    /// integers, subnormals, infinities, −0.0).
    #[test]
    fn through_sqlite_every_message_comes_back_byte_for_byte() {
        use store::{Access, MessageScope, NewParticipant, NewStudy, PlannedBlock, PlannedTrial};
        use store::{Role, SessionMode, Store, StudyKind};
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("study.db"), Access::Create).unwrap();
        let proto = crate::protocol::Protocol::paper();
        store
            .init_study(&NewStudy {
                name: "rows".into(),
                kind: StudyKind::Demo,
                seed: 0,
                protocol_toml: proto.to_toml(),
                protocol_json: proto.to_json(),
                items: proto.likert_items(),
                created_utime: 0,
            })
            .unwrap();
        let who = store
            .add_participant(
                &NewParticipant {
                    code: "P".into(),
                    role: Role::Operator,
                    position: 0,
                    gain: None,
                    sim_seed: None,
                    enrolled_utime: 0,
                },
                &[PlannedBlock {
                    controller: Controller::Knitro,
                    trials: vec![PlannedTrial {
                        task: planner::Task::Use,
                        trial: 1,
                        training: false,
                    }],
                }],
            )
            .unwrap();
        let session = store
            .begin_session(who, SessionMode::Lockstep, "h", 1, 0)
            .unwrap();
        let trial = store.schedule(who).unwrap()[0].id;
        let key = (Controller::Knitro, planner::Task::Use, planner::Gain::ONE);
        let run = store.begin_run(session, trial, key, 1).unwrap();
        let odd = [
            2f64.powi(60),
            -3.0,
            0.0,
            -0.0,
            5e-324,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e300,
            0.1 + 0.2,
        ];
        let mut messages = Vec::new();
        for (i, x) in odd.iter().enumerate() {
            let mut h = hand();
            h.position[i % 3] = *x;
            h.fingers[i % 5] = *x as f32;
            let mut p = plan();
            p.robot_features[i] = *x;
            p.gamma = *x;
            messages.push(logged(channels::HAND_POSE, h.encode().unwrap(), Some(run)));
            messages.push(logged(channels::GRASP_PLAN, p.encode().unwrap(), Some(run)));
        }
        let held = messages.iter().filter(|m| m.payload_in_row).count();
        assert_eq!(held, messages.len() - 2, "all but the two with -0.0");
        store.insert_messages(&messages).unwrap();
        let back = store
            .messages_after(MessageScope::Run(run), 0, 100, encode)
            .unwrap();
        assert_eq!(back.len(), messages.len());
        for (m, b) in messages.iter().zip(&back) {
            assert_eq!(m.payload, b.payload, "{} {:?}", m.channel, m.decoded);
        }
    }
}
