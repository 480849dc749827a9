//! The planner node as a process on real multicast: samples in, plans and commands out,
//! invalid input counted in its heartbeat.

use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{Lcm, Received};
use lcmtypes::channels::{GRASP_PLAN, HAND_POSE, HEARTBEAT, MICO_COMMAND, TRIAL_CONTROL};
use lcmtypes::telestudy::{ArmCommandT, GraspPlanT, HandPoseT, HeartbeatT, TrialControlT};
use telestudy_tests::harness::{telestudy_bin, Children};
use telestudy_tests::multicast_test;

fn pose(seq: i64, utime: i64) -> HandPoseT {
    HandPoseT {
        utime,
        seq,
        tracking: true,
        confidence: 0.9,
        position: vec![-0.06, 0.45, 0.06],
        orientation: vec![0.8253, 0.0, 0.5646, 0.0],
        fingers: vec![0.8; 5],
        lost: HandPoseT::LOST_NONE,
    }
}

fn now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as i64
}

#[test]
fn planner_node_answers_every_sample_and_counts_bad_ones() {
    multicast_test!(|net| {
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let plans: Arc<Mutex<Vec<GraspPlanT>>> = Arc::default();
        let cmds: Arc<Mutex<Vec<ArmCommandT>>> = Arc::default();
        let beats: Arc<Mutex<Vec<HeartbeatT>>> = Arc::default();
        let (p, c, b) = (Arc::clone(&plans), Arc::clone(&cmds), Arc::clone(&beats));
        let _s1 = lcm
            .subscribe(GRASP_PLAN, move |r: Received<GraspPlanT>| {
                p.lock().unwrap().push(r.message.unwrap())
            })
            .unwrap();
        let _s2 = lcm
            .subscribe(MICO_COMMAND, move |r: Received<ArmCommandT>| {
                c.lock().unwrap().push(r.message.unwrap())
            })
            .unwrap();
        let _s3 = lcm
            .subscribe(HEARTBEAT, move |r: Received<HeartbeatT>| {
                b.lock().unwrap().push(r.message.unwrap())
            })
            .unwrap();
        let mut kids = Children::new();
        kids.spawn(
            "planner",
            Command::new(telestudy_bin())
                .args([
                    "node",
                    "planner",
                    "--lcm-url",
                    &net.url,
                    "--heartbeat-ms",
                    "200",
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::inherit()),
        );
        let wait = |what: &str, done: &dyn Fn() -> bool| {
            for _ in 0..300 {
                if done() {
                    return;
                }
                lcm.handle_timeout(Duration::from_millis(100)).unwrap();
            }
            assert!(done(), "timed out waiting for {what}");
        };
        // The first heartbeat says the node is up and subscribed.
        wait("the first heartbeat", &|| !beats.lock().unwrap().is_empty());
        lcm.publish(
            TRIAL_CONTROL,
            &TrialControlT {
                controller: TrialControlT::CONTROLLER_KNITRO,
                arbitration_gain: 1.0,
                phase: TrialControlT::PHASE_START,
                ..Default::default()
            },
        )
        .unwrap();
        for seq in 1..=5 {
            lcm.publish(HAND_POSE, &pose(seq, now())).unwrap();
            wait("the plan", &|| plans.lock().unwrap().len() == seq as usize);
        }
        let mut bad = pose(6, now());
        bad.orientation = vec![2.0, 0.0, 0.0, 0.0];
        lcm.publish(HAND_POSE, &bad).unwrap();
        lcm.publish_raw(HAND_POSE, b"not a hand pose").unwrap();
        let mut lost = pose(7, now());
        lost.tracking = false;
        lcm.publish(HAND_POSE, &lost).unwrap();
        wait("the hold plan", &|| plans.lock().unwrap().len() == 6);
        wait("a heartbeat counting the refusals", &|| {
            beats
                .lock()
                .unwrap()
                .last()
                .is_some_and(|h| h.decode_errors == 1 && h.detail.contains("rejected=1"))
        });
        let plans = plans.lock().unwrap();
        let cmds = cmds.lock().unwrap();
        assert_eq!(
            plans.iter().map(|p| p.hand_seq).collect::<Vec<_>>(),
            [1, 2, 3, 4, 5, 7]
        );
        assert_eq!(plans[5].status, GraspPlanT::STATUS_HOLD);
        assert_eq!(cmds.len(), 5, "no motion while tracking is lost");
        for (p, c) in plans.iter().zip(cmds.iter()) {
            assert_eq!(c.plan_seq, p.seq);
            assert_eq!(p.controller, GraspPlanT::CONTROLLER_KNITRO);
            assert_eq!(p.p_human.len(), 8);
        }
        let hb = beats.lock().unwrap().last().cloned().unwrap();
        assert_eq!(hb.node, "planner");
        assert!(hb.messages_in >= 9 && hb.messages_out >= 11, "{hb:?}");
    });
}
