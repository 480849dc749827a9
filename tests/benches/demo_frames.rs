//! Per-frame cost of the planner on a real demo's stream: one simulated operator's whole
//! study (`telestudy demo --operators 1`), every analysed trial's HAND_POSE samples replayed
//! through `plan_tracked` as the planner node calls it (a fresh memory per trial, a hold as
//! Mimic), per controller, with the protocol's search (`local`) and with `global`. Each frame
//! is timed as the median of `bench::REPEATS` from the same memory. Also says how many
//! replayed plans have the recorded plan's objective (the replay is the node's computation).
//! Numbers only, nothing asserted:
//! `cargo build --release -p orchestrator --bin telestudy && cargo bench -p telestudy-tests --bench demo_frames`.

use std::process::{Command, Stdio};
use std::time::Instant;

use planner::{Controller, Gain, Hand, HandSample, Memory, PlanRequest, Search};
use telestudy_tests::bench::{pct, plan_frame};
use telestudy_tests::harness::telestudy_bin;

/// `plans.status` of a hold (tracking lost or input stale): the node plans it as Mimic.
const STATUS_HOLD: i64 = 3;

struct Frame {
    trial: i64,
    controller: Controller,
    hold: bool,
    objective: f64,
    sample: HandSample,
}

fn f(row: &serde_json::Value, key: &str) -> f64 {
    row[key].as_f64().unwrap_or(f64::NAN)
}

fn frames(db: &std::path::Path) -> Vec<Frame> {
    let query = "SELECT p.trial_id, p.run, p.controller, p.status, p.objective, h.x, h.y, h.z, \
                 h.qw, h.qx, h.qy, h.qz, h.thumb, h.index_finger, h.middle, h.ring, h.little \
                 FROM plans p JOIN hand_samples h \
                 ON h.trial_id = p.trial_id AND h.run = p.run AND h.seq = p.hand_seq \
                 JOIN trial_results t ON t.trial_id = p.trial_id \
                 WHERE t.training = 0 ORDER BY p.trial_id, p.run, p.seq";
    let out = Command::new(telestudy_bin())
        .args(["sql", "--json", "--db"])
        .arg(db)
        .arg(query)
        .stderr(Stdio::inherit())
        .output()
        .expect("telestudy sql");
    assert!(out.status.success(), "telestudy sql failed");
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).expect("JSON rows");
    rows.iter()
        .filter_map(|r| {
            let sample = HandSample::new(
                [f(r, "x"), f(r, "y"), f(r, "z")],
                [f(r, "qw"), f(r, "qx"), f(r, "qy"), f(r, "qz")],
                ["thumb", "index_finger", "middle", "ring", "little"].map(|k| f(r, k)),
            )
            .ok()?;
            Some(Frame {
                // Trial and run together: a run is one pass of the trial.
                trial: r["trial_id"].as_i64()? * 1000 + r["run"].as_i64()?,
                controller: Controller::parse(r["controller"].as_str()?)?,
                hold: r["status"].as_i64()? == STATUS_HOLD,
                objective: f(r, "objective"),
                sample,
            })
        })
        .collect()
}

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    let db = dir.path().join("demo.db");
    let t0 = Instant::now();
    let demo = Command::new(telestudy_bin())
        .args(["demo", "--operators", "1", "--bystanders", "0", "--db"])
        .arg(&db)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .status()
        .expect("telestudy demo");
    assert!(demo.success(), "telestudy demo failed");
    let frames = frames(&db);
    println!(
        "one simulated operator's study (seed 1) in {:.1} s: {} planned frames of its analysed trials",
        t0.elapsed().as_secs_f64(),
        frames.len()
    );
    for search in [Search::Local, Search::Global] {
        let planner = orchestrator::planning::models::load_planner(Hand::Mico3, None, None)
            .expect("shipped models")
            .with_search(search);
        println!("search {}:", search.name());
        for controller in [Controller::Mimic, Controller::Intent, Controller::Knitro] {
            let (mut times, mut same, mut n) = (Vec::new(), 0usize, 0usize);
            let mut memory = Memory::default();
            let mut trial = None;
            for fr in frames.iter().filter(|f| f.controller == controller) {
                if trial != Some(fr.trial) {
                    memory = Memory::default();
                    trial = Some(fr.trial);
                }
                let req = PlanRequest {
                    controller: if fr.hold {
                        Controller::Mimic
                    } else {
                        controller
                    },
                    sample: fr.sample,
                    intent: None,
                    gain: Gain::ONE,
                };
                let (plan, t) = plan_frame(&planner, &req, &mut memory);
                times.push(t);
                n += 1;
                // The recorded objective went through the message as a float.
                same += usize::from((plan.objective as f32 - fr.objective as f32).abs() <= 1e-6);
            }
            println!(
                "  {:7} {:6} frames  p50 {:5.0} us  p99 {:5.0} us  max {:6.0} us  mean {:5.0} us  recorded objective reproduced on {:.1} %",
                controller.name(),
                n,
                pct(&mut times, 50.0),
                pct(&mut times, 99.0),
                pct(&mut times, 100.0),
                times.iter().sum::<f64>() / n.max(1) as f64,
                100.0 * same as f64 / n.max(1) as f64
            );
        }
    }
}
